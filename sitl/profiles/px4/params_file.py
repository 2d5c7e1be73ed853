"""The PX4 parameter file shipped for this vehicle, `quadsitl_x.params` beside this module.

`python -m sitl.profiles.px4.params_file` rewrites it from `tuning.px4_params` (the paper's vehicle);
`--params FILE.toml --out FILE.params` writes one for another vehicle. A test checks that the
shipped file is what the derivation gives.
"""
from __future__ import annotations

import sys
from pathlib import Path

from vehicle import ParamError, Params, load_params
from wire.cli import Parser, fail

from .qgc_params import format_params
from .tuning import px4_params

PARAMS_FILE = Path(__file__).with_name("quadsitl_x.params")

HEADER = """PX4 parameters for the quadsitl vehicle (X frame), derived by sitl/profiles/px4/tuning.py.
Load over PX4's ground-station link: python -m sitl.profiles.px4.load_params
or as environment variables at PX4's boot: eval "$(python -m sitl.profiles.px4.load_params --env)"
"""


def params_text(p: Params) -> str:
    return format_params(px4_params(p), HEADER)


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="python -m sitl.profiles.px4.params_file", name="quadsitl.px4_params_file",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--params", help="vehicle TOML file (default: the paper's vehicle)")
    parser.add_argument("--out", default=str(PARAMS_FILE), help="output file (default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        p = load_params(args.params) if args.params else Params()
    except ParamError as e:
        return fail("quadsitl.px4_params_file", str(e))
    Path(args.out).write_text(params_text(p))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
