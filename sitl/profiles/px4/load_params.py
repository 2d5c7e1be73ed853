"""Load a QGroundControl parameter file into a running PX4, or print it as PX4_PARAM_* variables.

    python -m sitl.profiles.px4.load_params [--file F] [--url udpout:127.0.0.1:18570]
        PARAM_SET each parameter over PX4's ground-station link (instance N listens on UDP
        18570+N) and wait for PX4's PARAM_VALUE echo; exit 1 if any is not confirmed.
    python -m sitl.profiles.px4.load_params --env [--file F]
        print `export PX4_PARAM_NAME=value` lines: PX4's startup script sets every such variable
        as a parameter after the airframe's defaults (eval "$(...)" before starting PX4).

PX4 encodes INT32 parameters byte-wise: the int's four bytes travel in the float field.
"""
from __future__ import annotations

import math
import struct
import sys

from pymavlink import mavutil
from wire.cli import Parser, fail

from .params_file import PARAMS_FILE
from .qgc_params import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, parse_params


def env_lines(values: dict[str, float | int]) -> list[str]:
    return [f"export PX4_PARAM_{name}={value:.7g}" if isinstance(value, float) else f"export PX4_PARAM_{name}={value}"
            for name, value in values.items()]


def wire_value(value: float | int) -> tuple[float, int]:
    """(float field, MAV_PARAM_TYPE) of a value for PARAM_SET, byte-wise for INT32."""
    if isinstance(value, int):
        return struct.unpack("<f", struct.pack("<i", value))[0], MAV_PARAM_TYPE_INT32
    return float(value), MAV_PARAM_TYPE_REAL32


def _confirmed(msg, value: float | int) -> bool:
    if msg.param_type == MAV_PARAM_TYPE_INT32:
        return isinstance(value, int) and struct.unpack("<i", struct.pack("<f", msg.param_value))[0] == value
    return math.isclose(msg.param_value, float(value), rel_tol=1e-6, abs_tol=1e-9)


def upload(url: str, values: dict[str, float | int], timeout_s: float = 2.0, tries: int = 3) -> list[str]:
    """Set every parameter; the names PX4 did not confirm."""
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    if conn.wait_heartbeat(timeout=10) is None:
        raise TimeoutError(f"no HEARTBEAT from PX4 on {url}")
    failed = []
    for name, value in values.items():
        field, kind = wire_value(value)
        for _ in range(tries):
            conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), field, kind)
            msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=timeout_s,
                                  condition=f"PARAM_VALUE.param_id == '{name}'")
            if msg is not None and _confirmed(msg, value):
                break
        else:
            failed.append(name)
    conn.close()
    return failed


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="python -m sitl.profiles.px4.load_params", name="quadsitl.px4_load_params",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--file", default=str(PARAMS_FILE), help="QGC .params file (default: %(default)s)")
    parser.add_argument("--url", default="udpout:127.0.0.1:18570", help="pymavlink URL of PX4's GCS link")
    parser.add_argument("--env", action="store_true", help="print export lines instead of uploading")
    args = parser.parse_args(argv)
    try:
        with open(args.file) as f:
            values = parse_params(f.read())
    except (OSError, ValueError) as e:
        return fail("quadsitl.px4_load_params", f"{args.file}: {e}")
    if args.env:
        print("\n".join(env_lines(values)))
        return 0
    try:
        failed = upload(args.url, values)
    except TimeoutError as e:
        return fail("quadsitl.px4_load_params", str(e), status=1)
    print(f"set {len(values) - len(failed)} of {len(values)} parameters" + (f"; not confirmed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
