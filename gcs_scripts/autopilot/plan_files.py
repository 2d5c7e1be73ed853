"""Mission files of the ecosystem: QGroundControl's `.plan` (JSON, version 2 of its mission; NaN
params are null there, as QGroundControl writes them) and
the `QGC WPL 110` text of MAVProxy and Mission Planner (tab-separated; line 0 is home).

Both read to and write from (home, items): home = (lat deg, lon deg, alt m AMSL), items a list of
mission.Item without the home entry.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from .mission import GLOBAL_FRAMES, Item

WPL_HEADER = "QGC WPL 110"


def write_plan(path: Path, home, items: list[Item]) -> None:
    """A QGroundControl .plan; the items as SimpleItem with params [p1..p4, x, y, z]."""
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"version": 2, "firmwareType": mavlink.MAV_AUTOPILOT_GENERIC,
                        "vehicleType": mavlink.MAV_TYPE_QUADROTOR, "cruiseSpeed": 1, "hoverSpeed": 1,
                        "plannedHomePosition": list(home),
                        "items": [{"type": "SimpleItem", "doJumpId": n + 1, "command": it.command,
                                   "frame": it.frame, "autoContinue": it.autocontinue,
                                   "params": [None if math.isnan(v) else v
                                              for v in (*it.params, it.x, it.y, it.z)]} for n, it in enumerate(items)]}}
    Path(path).write_text(json.dumps(plan, indent=2) + "\n")


def read_plan(path: Path):
    """(home, items) of a .plan; ValueError naming what is wrong (a ComplexItem: survey etc.)."""
    text = _text(path)
    try:
        plan = json.loads(text, parse_constant=_no_constant)
    except RecursionError:
        raise ValueError(f"{path}: not a QGroundControl plan (nested too deeply)") from None
    except ValueError as e:
        raise ValueError(f"{path}: not a QGroundControl plan ({e})") from None
    try:
        mission = _field(plan, "mission", dict, "the file")
        raw_items = _field(mission, "items", list, "mission")
        items = []
        for n, it in enumerate(raw_items):
            where = f"item {n}"
            if not isinstance(it, dict):
                raise ValueError(f"{where} is not an object")
            if it.get("type") != "SimpleItem":
                raise ValueError(f"{where} is a {str(it.get('type'))[:40]}: only SimpleItem is read")
            params = _field(it, "params", list, where)
            if len(params) != 7:
                raise ValueError(f"{where}: params must hold 7 values (param1..4, x, y, z), not {len(params)}")
            p = [math.nan if v is None and k < 4 else _number(v, f"{where} params[{k}]") for k, v in enumerate(params)]
            auto = _field(it, "autoContinue", bool, where)
            items.append(item(_integer(it.get("command"), f"{where} command", 0xFFFF),
                              _integer(it.get("frame"), f"{where} frame", 0xFF), p[:4], *p[4:7], auto, where))
        return _home(_field(mission, "plannedHomePosition", list, "mission"), "plannedHomePosition"), items
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


MAX_FILE_BYTES = 16 << 20
"""Mission files larger than this are refused (a mission of 65,535 items is about 10 MB)."""
LOCAL_MAX_M = (2 ** 31 - 1) / 1e4
"""|x|, |y| of a local frame at most, m: MISSION_ITEM_INT carries them as int32 of 1e-4 m."""


def item(command: int, frame: int, params, x: float, y: float, z: float, autocontinue: bool, where: str) -> Item:
    """A checked mission.Item: params NaN (unset) or finite, x, y, z finite; latitude in [-90, 90]
    and longitude in [-180, 180] deg in a global frame, |x|, |y| <= LOCAL_MAX_M in a local one."""
    if not all(math.isnan(v) or math.isfinite(v) for v in params):
        raise ValueError(f"{where}: param1..4 must be finite or unset")
    if not all(math.isfinite(v) for v in (x, y, z)):
        raise ValueError(f"{where}: x, y, z must be finite")
    if frame in GLOBAL_FRAMES:
        if not (-90 <= x <= 90 and -180 <= y <= 180):
            raise ValueError(f"{where}: latitude {x} or longitude {y} out of range")
    elif max(abs(x), abs(y)) > LOCAL_MAX_M:
        raise ValueError(f"{where}: x {x}, y {y} beyond +-{LOCAL_MAX_M:.0f} m")
    return Item(command, frame, tuple(params), x, y, z, autocontinue)


def _text(path: Path) -> str:
    """The file as UTF-8 text; ValueError when unreadable, too large or not text."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise ValueError(f"{path}: cannot read: {e.strerror or e}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ValueError(f"{path}: larger than {MAX_FILE_BYTES >> 20} MiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text") from None


def _no_constant(name: str):
    raise ValueError(f"{name} is not JSON")


def _field(obj, name: str, kind: type, where: str):
    if not isinstance(obj, dict) or name not in obj:
        raise ValueError(f"{where}: no {name!r}")
    value = obj[name]
    if not isinstance(value, kind):
        raise ValueError(f"{where}: {name!r} must be a {'JSON ' + {list: 'list', dict: 'object', bool: 'boolean'}[kind]}")
    return value


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{what}: {str(value)[:40]} is not a finite number")
    return float(value)


def _integer(value, what: str, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value != int(value) or not 0 <= value <= hi:
        raise ValueError(f"{what}: {str(value)[:40]} is not an integer in [0, {hi}]")
    return int(value)


def _home(values: list, what: str) -> tuple[float, float, float]:
    if len(values) != 3:
        raise ValueError(f"{what}: 3 values (lat, lon, alt) expected, not {len(values)}")
    lat, lon, alt = (_number(v, what) for v in values)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"{what}: latitude {lat} or longitude {lon} out of range")
    return lat, lon, alt


def write_wpl(path: Path, home, items: list[Item]) -> None:
    """QGC WPL 110: INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X Y Z AUTOCONTINUE, home first."""
    rows = [(0, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, *home, 1)]
    rows += [(n, 0, it.frame, it.command, *it.params, it.x, it.y, it.z, int(it.autocontinue))
             for n, it in enumerate(items, 1)]
    Path(path).write_text(WPL_HEADER + "\n" + "".join("\t".join(f"{v:.8f}" if isinstance(v, float) else str(v)
                                                                for v in r) + "\n" for r in rows))


def read_wpl(path: Path):
    """(home, items) of a QGC WPL 110 file; ValueError naming the bad line."""
    lines = _text(path).splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        raise ValueError(f"{path}: the first line is not {WPL_HEADER!r}")
    rows = []
    for n, line in enumerate(lines[1:], 2):
        if line.strip():
            f = line.split()
            where = f"{path} line {n}"
            if len(f) != 12:
                raise ValueError(f"{where}: 12 fields expected, got {len(f)}")
            try:
                command, frame, values = int(f[3]), int(f[2]), [float(v) for v in f[4:11]]
            except ValueError:
                raise ValueError(f"{where}: not numbers: {line[:80]!r}") from None
            if not (0 <= command <= 0xFFFF and 0 <= frame <= 0xFF):
                raise ValueError(f"{where}: command {command} or frame {frame} out of range")
            rows.append(item(command, frame, values[:4], *values[4:7], f[11] != "0", where))
    if not rows:
        raise ValueError(f"{path}: no home line")
    return (rows[0].x, rows[0].y, rows[0].z), rows[1:]


def read(path: Path):
    """(home, items) of a .plan or a WPL file, told apart by the content; every value checked
    (item()), so that a bad file is a ValueError before anything is sent."""
    text = _text(path)
    return read_wpl(path) if text.startswith(WPL_HEADER) else read_plan(path)
