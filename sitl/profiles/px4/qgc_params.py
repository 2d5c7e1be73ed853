"""QGroundControl's parameter file format, as QGC saves and loads it.

Comment lines start with '#'; each other line is tab-separated:
vehicle id, component id, name, value, MAVLink parameter type (9 REAL32, 6 INT32).
"""
from __future__ import annotations

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


def format_params(values: dict[str, float | int], header: str, sysid: int = 1, compid: int = 1) -> str:
    """The file text: `header` lines as comments, then one line per parameter in the given order.
    Floats keep 7 significant digits (about float32's precision)."""
    lines = [f"# {h}".rstrip() for h in header.splitlines()]
    lines.append("# Vehicle-Id\tComponent-Id\tName\tValue\tType")
    for name, value in values.items():
        if isinstance(value, int):
            lines.append(f"{sysid}\t{compid}\t{name}\t{value}\t{MAV_PARAM_TYPE_INT32}")
        else:
            lines.append(f"{sysid}\t{compid}\t{name}\t{value:.7g}\t{MAV_PARAM_TYPE_REAL32}")
    return "\n".join(lines) + "\n"


def parse_params(text: str) -> dict[str, float | int]:
    """Name -> value (int for INT32 lines); raises ValueError naming the bad line."""
    values: dict[str, float | int] = {}
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split("\t")
        if len(fields) != 5:
            raise ValueError(f"line {number}: expected 5 tab-separated fields, got {len(fields)}")
        _, _, name, value, kind = fields
        try:
            values[name] = int(value) if int(kind) == MAV_PARAM_TYPE_INT32 else float(value)
        except ValueError:
            raise ValueError(f"line {number}: bad value {value!r} or type {kind!r} for {name}") from None
    return values
