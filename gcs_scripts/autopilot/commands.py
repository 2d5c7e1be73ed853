"""`python -m gcs_scripts mission|offboard`: the paper's line and circle flown by a real autopilot.

    python -m gcs_scripts mission line|circle|FILE --autopilot ADDRESS [--truth ADDRESS] [--wind] [--out DIR]
    python -m gcs_scripts offboard line|circle --autopilot ADDRESS [--truth ADDRESS] [--wind] [--out DIR]

mission: upload (take-off, the path's waypoints with speeds, land; or a .plan / QGC WPL file),
arm, AUTO, follow MISSION_CURRENT / MISSION_ITEM_REACHED with a progress bar until landed and
disarmed. offboard: take off to the start, hold there, then stream SET_POSITION_TARGET_LOCAL_NED
(position, velocity, acceleration) at 50 Hz of the autopilot's clock, PX4 OFFBOARD / ArduPilot
GUIDED, then land. With --truth (our SITL's ground-station link) the tracking errors against the
reference are judged on the true state and written with figures; --wind turns the SITL's wind
on when the path begins (the paper's gust timed from there) and off at its end.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from vehicle import Params

from .. import metrics, plots, report, runs
from ..arguments import number
from ..client import LockstepClient
from ..openloop import scenarios
from ..openloop.schedule import fly_schedule_offline
from ..shared_sitl import settle
from . import link, mission, modes, paths, plan_files, truth

SETPOINT_HZ = 50.0
PRESTREAM_S = 1.0
"""Setpoints streamed before the switch to OFFBOARD (PX4 refuses the mode without a stream)."""


@dataclass
class Track:
    """A flown history as plots.py draws it: t_s (K,), pos_enu_m (K, 3)."""

    t_s: np.ndarray
    pos_enu_m: np.ndarray


def _autopilot_address(text: str) -> str:
    """An argparse type: an address link.connection_string accepts."""
    try:
        return link.connection_string(text) and text
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_parsers(sub, address_type) -> None:
    """The two subcommands on `sub` (argparse subparsers)."""
    for name, what, choices in (("mission", "fly line, circle or a .plan / QGC WPL file as an autopilot mission",
                                 "line, circle or a FILE"),
                                ("offboard", "stream line or circle to an autopilot (PX4 offboard, ArduPilot guided)",
                                 None)):
        p = sub.add_parser(name, help=what)
        if choices:
            p.add_argument("path", metavar="line|circle|FILE", help=choices)
        else:
            p.add_argument("path", choices=tuple(scenarios.REFERENCES))
        p.add_argument("--autopilot", required=True, type=_autopilot_address, metavar="ADDRESS",
                       help="the autopilot's ground-station port: udp:HOST:PORT (send first, e.g. PX4's 18570), "
                            "udpin:HOST:PORT (listen, e.g. 14550), tcp:HOST:PORT (ArduPilot's 5760)")
        p.add_argument("--truth", type=address_type, metavar="ADDRESS",
                       help="our SITL's ground-station link (udpout:127.0.0.1:14560): the true state, the errors")
        p.add_argument("--wind", action="store_true", help="the paper's wind on the path (needs --truth)")
        p.add_argument("--out", type=Path, default=Path("out/autopilot"), metavar="DIR",
                       help="output folder (default out/autopilot)")
        p.add_argument("--timeout", type=number(0.0, 86400.0, lo_open=True), default=300.0, metavar="S",
                       help="wall-clock bound of the whole run, every wait in it included (the autopilot's "
                            "HEARTBEAT, home, upload, arming, the flight), in (0, 86400] s (default 300)")
        p.set_defaults(run=run_mission if name == "mission" else run_offboard)


class Progress:
    """A one-line progress bar on a stream: `label [#####.....] n/total`; a repeat writes nothing."""

    def __init__(self, label: str, stream=None, width: int = 30):
        self.label, self.stream, self.width, self.line = label, stream or sys.stderr, width, ""

    def __call__(self, n: int, total: int) -> None:
        filled = round(self.width * n / max(total, 1))
        line = f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {n}/{total}"
        if line == self.line:
            return
        self.line = line
        self.stream.write("\r" + self.line + ("\n" if n >= total else ""))
        self.stream.flush()


def home_position(ap: link.Autopilot, timeout_s: float = 60.0) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of the autopilot's home: MAV_CMD_REQUEST_MESSAGE HOME_POSITION,
    asked again every few seconds until the autopilot has one (ArduPilot: once GPS is good)."""
    deadline = time.monotonic() + timeout_s
    while True:
        with contextlib.suppress(link.Refused, link.NoAnswer):
            ap.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION, what="HOME_POSITION")
        with contextlib.suppress(link.NoAnswer):
            m = ap.wait(lambda m: m.get_type() == "HOME_POSITION", 3.0, "HOME_POSITION")
            return m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3
        if time.monotonic() > deadline:
            raise link.NoAnswer(f"no HOME_POSITION from {ap.address} within {timeout_s:g} s{ap.last_words()}")


def _prepare(ap: link.Autopilot) -> None:
    """Streams a flight needs, in the autopilot's time: the landed state, the estimate's position
    (10 Hz), the clock (ATTITUDE 50 Hz)."""
    ap.message_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0)
    ap.message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0)
    ap.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, SETPOINT_HZ)


class _Wind:
    """The SITL's wind on the path (--wind): the paper's gust shifted to start with the path."""

    def __init__(self, address: str | None, on: bool):
        self.client = LockstepClient(address, timeout_s=0.5, retries=6) if on else None

    def start(self, sim_now_s: float) -> None:
        if self.client:
            w = Params().wind
            self.client.connect()
            self.client.set_param("WIND_GUST_T1", sim_now_s + w.gust_t1_s)  # T1 first: T0 < T1 always
            self.client.set_param("WIND_GUST_T0", sim_now_s + w.gust_t0_s)
            self.client.set_param("WIND_ENABLE", 1.0)

    def stop(self) -> None:
        """The SITL's wind parameters back as they were, saying so (gcs_scripts.shared_sitl)."""
        if self.client:
            settle(self.client, keep=False)


def _flight(args):
    """(autopilot, truth or None, wind) entered on a stack; refuses --wind without --truth."""
    if args.wind and not args.truth:
        raise ValueError("--wind needs --truth: the wind is our SITL's, set over its link")
    stack = contextlib.ExitStack()
    ap = stack.enter_context(link.Autopilot(args.autopilot, bound_s=args.timeout))
    name = ap.connect()
    print(f"autopilot: {name}, system {ap.system}, at {args.autopilot}", file=sys.stderr)
    tr = stack.enter_context(truth.Truth(args.truth)) if args.truth else None
    wind = _Wind(args.truth, args.wind)
    stack.callback(wind.stop)
    return stack, ap, tr, wind


def _items(args, home, planned):
    """The mission to fly, without ArduPilot's home item (seq 0, added at upload): the reference's,
    or the file's (`planned`, read before connecting)."""
    if args.path in scenarios.REFERENCES:
        return paths.mission_items(args.path, home)
    return planned


def _follow(ap: link.Autopilot, n_items: int, progress, timeout_s: float, events: dict) -> None:
    """Report MISSION_CURRENT / MISSION_ITEM_REACHED until landed and disarmed; the wall time each
    item was reached goes to events[seq]."""
    def seen(m):
        if m.get_type() == "MISSION_ITEM_REACHED" and m.seq not in events:
            events[m.seq] = time.monotonic()
            progress(min(m.seq + 1, n_items), n_items)
        return (m.get_type() == "HEARTBEAT" and not ap.armed and events
                and ap.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND)
    ap.wait(seen, timeout_s, "the end of the mission (landed, disarmed)")
    progress(n_items, n_items)


def reached_s(events: dict[int, float], seq: int) -> float:
    """The wall time item `seq` was reached: the first MISSION_ITEM_REACHED of `seq` or later
    (ArduCopter reports a waypoint followed by a DO command with the DO command's seq)."""
    return min((t for s, t in events.items() if s >= seq), default=np.inf)


def run_mission(args) -> int:
    """Fly the mission; a bad mission file is one line and exit status 2, before any connection."""
    planned = None
    if args.path not in scenarios.REFERENCES:
        try:
            planned = plan_files.read(Path(args.path))[1]
        except ValueError as e:
            print(f"gcs_scripts: error: {e}", file=sys.stderr)
            return 2
    stack, ap, tr, wind = _flight(args)
    with stack:
        _prepare(ap)
        home = home_position(ap)
        items = _items(args, home, planned)
        home_item = [mission.Item(mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL, (0, 0, 0, 0), *home)]
        offset = 1 if ap.autopilot == modes.ARDUPILOT else 0
        upload = home_item * offset + items
        nav = [k + offset for k, it in enumerate(items) if it.command == mavlink.MAV_CMD_NAV_WAYPOINT]
        mission.upload(ap, upload, Progress("upload"))
        ap.set_mode("takeoff")
        ap.arm_when_ready()
        ap.set_mode("mission")
        ap.command(mavlink.MAV_CMD_MISSION_START, 0, 0)
        events: dict[int, float] = {}
        wall0, sim0_ms = time.monotonic(), ap.time_boot_ms
        if args.wind:
            def wind_on_path(m):
                """The wind on once the path's first waypoint is reached."""
                if m.get_type() == "MISSION_ITEM_REACHED" and m.seq >= nav[0] and not wind.client.changed_params:
                    wind.start(tr.latest_sim_s())
            ap.listeners.append(wind_on_path)
        _follow(ap, len(upload), Progress("mission"), args.timeout, events)
        wall_s, autopilot_s = time.monotonic() - wall0, (ap.time_boot_ms - sim0_ms) * 1e-3
        print(f"mission flown, landed and disarmed in {wall_s:.1f} s of wall time "
              f"({autopilot_s:.1f} s of the autopilot's time)", file=sys.stderr)
    if tr is None or args.path not in scenarios.REFERENCES:
        return 0
    _, sim_s, pos = tr.samples(reached_s(events, nav[0]), reached_s(events, nav[-1]))
    e = truth.cross_track_m(pos, paths.path_polyline_enu(args.path))
    result = {"scenario": args.path, "kind": "mission", "wind": args.wind, "autopilot": modes.NAMES[ap.autopilot],
              "cross_track": truth.summary(e), "samples": len(e), "wall_s": wall_s, "autopilot_s": autopilot_s}
    return _report(args, result, Track(sim_s - sim_s[0], pos), None)


def run_offboard(args) -> int:
    ref = scenarios.REFERENCES[args.path]
    stack, ap, tr, wind = _flight(args)
    with stack:
        _prepare(ap)
        start = paths.setpoint(args.path, 0.0)[0]
        home = home_position(ap)
        ap.set_mode("takeoff")
        ap.arm_when_ready()
        ap.takeoff(-start[2], home[2])
        ap.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and abs(m.z - start[2]) < 0.1, 60.0,
                "LOCAL_POSITION_NED at the take-off altitude")
        pairs = []

        def stream(t_from_s: float, t_to_s: float, t0_ms: int) -> None:
            """Setpoints of p_ref(t), t = autopilot time - t0, one per ATTITUDE (50 Hz), t_from..t_to,
            at the heading yaw_rad."""
            while True:
                m = ap.wait(lambda m: m.get_type() == "ATTITUDE", 5.0, "ATTITUDE (the autopilot's clock)")
                t = (m.time_boot_ms - t0_ms) * 1e-3
                if tr:
                    pairs.append(tr.latest_sim_s() - m.time_boot_ms * 1e-3)
                p, v, a = paths.setpoint(args.path, t)
                ap.conn.mav.set_position_target_local_ned_send(
                    m.time_boot_ms, ap.system, ap.component, mavlink.MAV_FRAME_LOCAL_NED, paths.USE_POS_VEL_ACC_YAW,
                    *p, *v, *a, yaw_rad, 0.0)
                if t >= t_to_s:
                    return

        first = ap.wait(lambda m: m.get_type() == "ATTITUDE", 5.0, "ATTITUDE")
        t0_ms, yaw_rad = first.time_boot_ms, first.yaw
        t_hold = t0_ms + int((PRESTREAM_S + paths.START_HOLD_S) * 1e3)
        stream(-paths.START_HOLD_S - PRESTREAM_S, -paths.START_HOLD_S, t_hold)  # PX4 needs a stream before OFFBOARD
        ap.set_mode("offboard")
        stream(-paths.START_HOLD_S, 0.0, t_hold)  # the hold at the start, in OFFBOARD / GUIDED
        if tr:
            wind.start(tr.latest_sim_s())
        wall0 = time.monotonic()
        stream(0.0, ref.duration_s, t_hold)
        wall_s = time.monotonic() - wall0
        wind.stop()
        ap.land()
        ap.wait_landed(args.timeout)
        print(f"the {ref.duration_s:g} s trajectory streamed in {wall_s:.1f} s of wall time; landed and disarmed",
              file=sys.stderr)
    if tr is None:
        return 0
    shift = float(np.median(pairs)) + t_hold * 1e-3  # truth sim time of the trajectory's t = 0
    _, sim_s, pos = tr.samples()
    inside = (sim_s >= shift) & (sim_s <= shift + ref.duration_s)
    t, pos = sim_s[inside] - shift, pos[inside]
    p_ref = ref.derivatives(t)[0]
    result = {"scenario": args.path, "kind": "offboard", "wind": args.wind, "autopilot": modes.NAMES[ap.autopilot],
              "time_parametrised": truth.summary(np.linalg.norm(pos - p_ref, axis=1)),
              "cross_track": truth.summary(truth.cross_track_m(pos, paths.path_polyline_enu(args.path))),
              "samples": len(t), "wall_s": wall_s}
    return _report(args, result, Track(t, pos), p_ref)


def _report(args, result: dict, flown: Track, p_ref) -> int:
    """The result next to the paper's and our open-loop figures; JSON and figures under --out."""
    name, case = args.path, runs.case_name(args.wind)
    plan = scenarios.build(name, wind=args.wind)
    open_loop = fly_schedule_offline(plan)
    result["open_loop"] = metrics.tracking_metrics(open_loop.pos_enu_m, plan.reference_enu_m)
    result["paper_open_loop"] = report.PAPER[name][case]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"{name}_{result['kind']}_{case}"
    Path(f"{stem}.json").write_text(json.dumps(result, indent=2) + "\n")
    label = f"{result['autopilot']} {result['kind']}"
    tracks = {label: flown, "open loop (ours)": Track(open_loop.t_s, open_loop.pos_enu_m)}
    figs = [plots.path_3d(Path(f"{stem}_path3d.png"), f"{name}, {case}", paths.path_polyline_enu(name), tracks)]
    if p_ref is not None:
        figs.append(plots.positions(Path(f"{stem}_xyz.png"), f"{name}, {case}", p_ref, {label: flown}))
        figs.append(plots.errors(Path(f"{stem}_error.png"), f"{name}, {case}", p_ref, {label: flown}))
    for key in ("time_parametrised", "cross_track"):
        if key in result:
            r = result[key]
            print(f"{name} {result['kind']} ({case.replace('_', ' ')}), {key.replace('_', '-')} on the truth: "
                  f"RMS {r['rms_m']:.3f} m, max {r['max_m']:.3f} m, final {r['final_m']:.3f} m")
    for key, what in (("open_loop", "our open loop"), ("paper_open_loop", "the paper's open loop")):
        r = result[key]
        print(f"  {what}: RMS {r['rms_m']:.3f} m, max {r['max_m']:.3f} m, final {r['final_m']:.3f} m")
    print(f"files: {stem}.json, " + ", ".join(str(f) for f in figs))
    return 0
