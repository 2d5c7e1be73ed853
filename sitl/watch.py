"""`python -m sitl.watch`: watch the vehicles publishing on Zenoh (README.md).

    python -m sitl.watch                       a live table, one row per vehicle, refreshed in place
    python -m sitl.watch --json                every state sample as one JSON line, for piping
    python -m sitl.watch --json --topic '*'    every sample of every topic
    python -m sitl.watch --get --topic params  one query: every vehicle's parameters, then exit

By default it joins the Zenoh network the way a default SITL offers it (it connects to
sitl.zenoh_session.LOCAL_ENDPOINT, no multicast); the connect options are the SITL's.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time

import zenoh

from .zenoh_session import add_session_arguments, open_session, session_config
from .zenoh_publisher import DEFAULT_PREFIX, TOPICS

QUERY_TIMEOUT_S = 5.0
QUERYABLE_TOPICS = ("state", "params", "*")
_CLEAR = "\x1b[H\x1b[2J"
_HEADER = (f"{'vehicle':<10} {'t [s]':>9}  {'x':>8} {'y':>8} {'z [m ENU]':>10}  "
           f"{'roll':>6} {'pitch':>6} {'yaw [deg ENU]':>13}  {'rotors [rad/s]':>23}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sitl.watch", description=__doc__.split("\n")[0])
    add_session_arguments(parser)
    parser.add_argument("--zenoh-prefix", default=DEFAULT_PREFIX, metavar="PREFIX",
                        help=f"the SITLs' key prefix (default {DEFAULT_PREFIX})")
    parser.add_argument("--vehicle", default="*", metavar="ID", help="watch this vehicle only (default: all)")
    parser.add_argument("--json", action="store_true", help="print raw samples, one JSON object a line")
    parser.add_argument("--topic", default="state", choices=(*TOPICS, "*"),
                        help="with --json: the topic to print (default state; '*' for all)")
    parser.add_argument("--count", type=int, metavar="N", help="with --json: exit after N samples")
    parser.add_argument("--get", action="store_true",
                        help="query the latest sample of --topic (state or params) once, print the replies, exit")
    parser.add_argument("--refresh-hz", type=float, default=10.0, help="table refresh rate (default 10)")
    args = parser.parse_args(argv)
    if args.get and args.topic not in QUERYABLE_TOPICS:
        parser.error(f"--get answers --topic {' or '.join(QUERYABLE_TOPICS)} only")
    try:
        session = open_session(session_config(args, serves=False))
    except ValueError as e:
        parser.exit(2, f"{parser.prog}: error: {e}\n")
    try:
        if args.get:
            print_replies(session, f"{args.zenoh_prefix}/{args.vehicle}/{args.topic}")
        elif args.json:
            print_samples(session, f"{args.zenoh_prefix}/{args.vehicle}/{args.topic}", args.count)
        else:
            show_table(session, f"{args.zenoh_prefix}/{args.vehicle}", 1.0 / args.refresh_hz)
    except (KeyboardInterrupt, BrokenPipeError):
        pass
    finally:
        session.close()
    return 0


def print_samples(session: zenoh.Session, key: str, count: int | None) -> None:
    """Each sample's payload on its own line, in arrival order; after `count` of them, return."""
    subscriber = session.declare_subscriber(key)
    printed = 0
    while count is None or printed < count:
        sample = subscriber.recv()
        sys.stdout.write(sample.payload.to_string() + "\n")
        sys.stdout.flush()
        printed += 1


def print_replies(session: zenoh.Session, key: str) -> None:
    """The answers of the queryables matching key (the SITLs': state and params), one a line."""
    for reply in session.get(key, timeout=QUERY_TIMEOUT_S):
        if reply.ok is not None:
            sys.stdout.write(reply.ok.payload.to_string() + "\n")


def show_table(session: zenoh.Session, vehicles_key: str, period_s: float) -> None:
    """The latest state and motors of every vehicle, redrawn every period_s until interrupted."""
    latest: dict[str, dict[str, dict]] = {}
    lock = threading.Lock()

    def keep(sample: zenoh.Sample) -> None:
        data = json.loads(sample.payload.to_string())
        topic = str(sample.key_expr).rsplit("/", 1)[1]
        with lock:
            latest.setdefault(data["vehicle_id"], {})[topic] = data

    for reply in session.get(f"{vehicles_key}/state", timeout=QUERY_TIMEOUT_S):  # vehicles standing still
        if reply.ok is not None:
            keep(reply.ok)
    for topic in ("state", "motors"):
        session.declare_subscriber(f"{vehicles_key}/{topic}", keep)  # runs until the session closes
    clear = _CLEAR if sys.stdout.isatty() else ""
    while True:
        with lock:
            rows = [table_row(vid, topics) for vid, topics in sorted(latest.items())]
        sys.stdout.write(clear + "\n".join([_HEADER, *rows]) + "\n")
        sys.stdout.flush()
        time.sleep(period_s)


def table_row(vehicle_id: str, topics: dict[str, dict]) -> str:
    """One vehicle's line: sim time, ENU position, Euler angles in degrees, rotor speeds."""
    state, motors = topics.get("state"), topics.get("motors")
    if state is None:
        return f"{vehicle_id:<10} (waiting for state)"
    x, y, z = state["pos_enu_m"]
    roll, pitch, yaw = (math.degrees(a) for a in state["euler_rad_enu"])
    rotors = " ".join(f"{w:5.0f}" for w in motors["rotor_radps"]) if motors else "-"
    return (f"{vehicle_id:<10} {state['t_s']:9.3f}  {x:8.2f} {y:8.2f} {z:10.2f}  "
            f"{roll:6.1f} {pitch:6.1f} {yaw:13.1f}  {rotors:>23}")


if __name__ == "__main__":
    sys.exit(main())
