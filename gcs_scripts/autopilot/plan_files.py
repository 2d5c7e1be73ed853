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

from .mission import Item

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
    try:
        mission = json.loads(Path(path).read_text())["mission"]
        items = []
        for n, it in enumerate(mission["items"]):
            if it.get("type") != "SimpleItem":
                raise ValueError(f"item {n} is a {it.get('type')}: only SimpleItem is read")
            p = [math.nan if v is None else float(v) for v in it["params"]]
            items.append(Item(int(it["command"]), int(it["frame"]), tuple(p[:4]), *p[4:7], bool(it["autoContinue"])))
        return tuple(float(v) for v in mission["plannedHomePosition"]), items
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a QGroundControl plan ({type(e).__name__}: {e})") from None
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def write_wpl(path: Path, home, items: list[Item]) -> None:
    """QGC WPL 110: INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X Y Z AUTOCONTINUE, home first."""
    rows = [(0, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, *home, 1)]
    rows += [(n, 0, it.frame, it.command, *it.params, it.x, it.y, it.z, int(it.autocontinue))
             for n, it in enumerate(items, 1)]
    Path(path).write_text(WPL_HEADER + "\n" + "".join("\t".join(f"{v:.8f}" if isinstance(v, float) else str(v)
                                                                for v in r) + "\n" for r in rows))


def read_wpl(path: Path):
    """(home, items) of a QGC WPL 110 file; ValueError naming the bad line."""
    lines = Path(path).read_text().splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        raise ValueError(f"{path}: the first line is not {WPL_HEADER!r}")
    rows = []
    for n, line in enumerate(lines[1:], 2):
        if line.strip():
            f = line.split()
            if len(f) != 12:
                raise ValueError(f"{path} line {n}: 12 fields expected, got {len(f)}")
            try:
                rows.append(Item(int(f[3]), int(f[2]), tuple(map(float, f[4:8])), *map(float, f[8:11]), f[11] != "0"))
            except ValueError:
                raise ValueError(f"{path} line {n}: not numbers: {line!r}") from None
    if not rows:
        raise ValueError(f"{path}: no home line")
    return (rows[0].x, rows[0].y, rows[0].z), rows[1:]


def read(path: Path):
    """(home, items) of a .plan or a WPL file, told apart by the content."""
    text = Path(path).read_text()
    return read_wpl(path) if text.startswith(WPL_HEADER) else read_plan(path)
