"""The ArduCopter parameter file shipped for this vehicle, `quadsitl_x.parm` beside this module
(ArduPilot's .parm format: NAME VALUE per line, '#' comments).

`python -m sitl.profiles.ardupilot.params_file` rewrites it from `tuning.ardupilot_params` (the
paper's vehicle, X frame); `--frame plus`, `--params FILE.toml`, `--out FILE.parm` write another.
A test checks that the shipped file is what the derivation gives.
"""
from __future__ import annotations

import sys
from pathlib import Path

from vehicle import ParamError, Params, load_params
from wire.cli import Parser, fail

from .tuning import ardupilot_params

PARM_FILE = Path(__file__).with_name("quadsitl_x.parm")
HEADER = """ArduCopter parameters for the quadsitl vehicle ({frame} frame), derived by sitl/profiles/ardupilot/tuning.py.
Use after ArduPilot's copter.parm: arducopter --model JSON:127.0.0.1 --defaults copter.parm,THIS_FILE ...
"""


def format_parm(values: dict[str, float | int], header: str) -> str:
    """NAME VALUE lines (floats with 7 significant digits, as ArduPilot's float parameters hold)."""
    lines = [f"# {line}" for line in header.splitlines()]
    lines += [f"{name:<16} {value if isinstance(value, int) else format(value, '.7g')}" for name, value in values.items()]
    return "\n".join(lines) + "\n"


def parse_parm(text: str) -> dict[str, float]:
    """NAME -> value of a .parm text (comments and blank lines skipped; ',' or spaces between)."""
    out = {}
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, value = line.replace(",", " ").split()[:2]
            out[name] = float(value)
    return out


def parm_text(p: Params, frame: str = "x") -> str:
    return format_parm(ardupilot_params(p, frame), HEADER.format(frame=frame.upper() if frame == "x" else frame))


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="python -m sitl.profiles.ardupilot.params_file", name="quadsitl.ardupilot_params_file",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--params", help="vehicle TOML file (default: the paper's vehicle)")
    parser.add_argument("--frame", choices=("x", "plus"), default="x", help="frame (default x)")
    parser.add_argument("--out", default=str(PARM_FILE), help="output file (default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        p = load_params(args.params) if args.params else Params()
    except ParamError as e:
        return fail("quadsitl.ardupilot_params_file", str(e))
    Path(args.out).write_text(parm_text(p, args.frame))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
