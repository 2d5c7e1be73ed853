"""`--zenoh` for the scenario commands: the started SITL publishes on Zenoh, and the scenario's
reference path goes out on `<prefix>/<id>/reference` (docs/zenoh.md section 8), so that a
viewer (`python -m sitl.view`) draws it beside the flight.

The sample, JSON, schema version 1: scenario name, `t_s` (s of sim time) and `points_enu_m`
(ENU, metres, relative to home), one point every REFERENCE_STEP_S of the plan's p_ref(t_k) and
its last one. It is put when the flight starts, put again when the first subscriber appears
(one that joined while this session was still finding its peers), and answered to every query
until the command ends. `<id>` is the SITL's MAVLink system id (its default `--vehicle-id`).

Where they meet (docs/view.md): with the default --zenoh-endpoint, the SITL started here listens on
a free loopback port (it never collides with a SITL already running on 7447) and connects to a
running view's VIEW_ENDPOINT and to 7447, so that a view running before the command shows the
flight from its first frame, and a watch or view on 7447 finds it; it then publishes as vehicle
`<command>-<pid>` (circle-4711), so that it never shares keys with a SITL already running there
(vehicle 1 of the README's first minute). With --zenoh-endpoint given, it listens there, connects
nowhere and publishes as its system id. `--zenoh-connect ENDPOINT` (repeatable) names the places it
connects to instead. The reference's session connects to the SITL's endpoint and the same places.

Imports nothing of sitl/: the Zenoh session is opened here with eclipse-zenoh directly.
"""
from __future__ import annotations

import contextlib
import json
import os

from wire.zenoh import DEFAULT_PREFIX, REFERENCE_TOPIC, SCHEMA_VERSION, VIEW_ENDPOINT, local_endpoint
from wire.zenoh import key as zenoh_key

from .client import SitlError, SitlProcess
from .openloop import scenarios

DEFAULT_ENDPOINT = local_endpoint()
"""The SITL's default Zenoh endpoint (a default `python -m sitl` listens there)."""
REFERENCE_STEP_S = 0.05
"""Spacing of the published points: 20 per second of the plan (a circle of 16 s: 321 points)."""


def add_arguments(parser) -> None:
    """--zenoh, --zenoh-endpoint and --zenoh-prefix on a scenario's parser."""
    parser.add_argument("--zenoh", action="store_true",
                        help="the SITL started here publishes on Zenoh (a running view shows it from its first "
                             "frame), and the scenario's reference path is published on PREFIX/<sysid>/reference")
    parser.add_argument("--zenoh-endpoint", default=None, metavar="ENDPOINT",
                        help=f"with --zenoh: where the started SITL listens (default: a free loopback port, "
                             f"connecting to a view's {VIEW_ENDPOINT} and to {DEFAULT_ENDPOINT}), or with --connect "
                             f"where the running SITL's Zenoh is (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                        help=f"with --zenoh: the started SITL and the reference connect here, where a view or "
                             f"watch listens (repeatable; default {VIEW_ENDPOINT} and {DEFAULT_ENDPOINT} without "
                             f"--zenoh-endpoint, nowhere with it)")
    parser.add_argument("--zenoh-prefix", default=DEFAULT_PREFIX, metavar="PREFIX",
                        help=f"with --zenoh: the key prefix (default {DEFAULT_PREFIX})")


def vehicle_id(args, system_id: int) -> str:
    """The Zenoh vehicle id of the scenario's vehicle (module docstring): a running SITL's system id
    with --connect or a started one's with --zenoh-endpoint, else `<command>-<pid>`."""
    if args.connect or getattr(args, "zenoh_endpoint", None):
        return str(system_id)
    return f"{args.command}-{os.getpid()}"


class ZenohSitlProcess(SitlProcess):
    """SitlProcess with Zenoh on under `prefix`: listening on `endpoint`, or with None on a free
    loopback port, connected to a view's VIEW_ENDPOINT and to DEFAULT_ENDPOINT (module docstring)."""

    def __init__(self, extra_args=(), endpoint: str | None = None, prefix: str = DEFAULT_PREFIX,
                 connect: list[str] | None = None, vehicle: str | None = None):
        connect = meeting_points(endpoint, connect or [])
        session = ["--zenoh-listen", endpoint or "tcp/127.0.0.1:0", *(f"--zenoh-connect={e}" for e in connect)]
        named = ["--vehicle-id", vehicle] if vehicle else []
        super().__init__((*session, "--zenoh-prefix", prefix, *named, *extra_args))
        self._args.remove("--no-zenoh")
        self.endpoint = endpoint

    def __enter__(self):
        try:
            return super().__enter__()
        except SitlError as e:
            if "in use" not in str(e):
                raise
            raise SitlError(f"--zenoh-endpoint {self.endpoint}: the SITL started here cannot listen there, it is "
                            "in use (another SITL?): give another --zenoh-endpoint, leave it out (a free port), or "
                            "fly the running SITL with --connect") from None


def sitl_starter(args):
    """What starts the SITL of a scenario command: SitlProcess, or ZenohSitlProcess with --zenoh."""
    if not getattr(args, "zenoh", False):
        return SitlProcess
    return lambda extra_args=(): ZenohSitlProcess(extra_args, args.zenoh_endpoint, args.zenoh_prefix,
                                                  args.zenoh_connect, None if args.zenoh_endpoint else
                                                  vehicle_id(args, 0))


def meeting_points(endpoint: str | None, connect: list[str]) -> list[str]:
    """Where the started SITL connects (module docstring): `connect` if given, else nowhere with an
    endpoint of its own, else a view's VIEW_ENDPOINT and DEFAULT_ENDPOINT."""
    return connect or ([] if endpoint else [VIEW_ENDPOINT, DEFAULT_ENDPOINT])


def reference_sample(vehicle_id: str, scenario: str, dt_s: float, reference_enu_m) -> bytes:
    """The reference sample of a plan's p_ref(t_k) (an (K + 1, 3) array in m, ENU, t_k = k dt_s)."""
    stride = max(1, round(REFERENCE_STEP_S / dt_s))
    indices = list(range(0, len(reference_enu_m), stride))
    if indices[-1] != len(reference_enu_m) - 1:
        indices.append(len(reference_enu_m) - 1)
    return json.dumps({"schema_version": SCHEMA_VERSION, "vehicle_id": vehicle_id, "scenario": scenario,
                       "t_s": [round(k * dt_s, 9) for k in indices],
                       "points_enu_m": [[float(v) for v in reference_enu_m[k]] for k in indices]},
                      separators=(",", ":")).encode()


@contextlib.contextmanager
def published(args, vehicle_id: str):
    """With --zenoh and a scenario with a reference (line, circle): a Zenoh session (peer,
    connected to --zenoh-endpoint, listening on a free loopback port so that the SITL's other
    peers reach it) that puts the reference of the plan the command flies (--frames included)
    at once and when a first subscriber matches, and answers queries of it until the block ends."""
    if not getattr(args, "zenoh", False) or args.command not in scenarios.REFERENCES:
        yield
        return
    import zenoh

    plan = scenarios.build(args.command, wind=args.wind, seed=args.seed)
    if args.frames is not None:
        plan = plan.shortened(args.frames)

    config = zenoh.Config()
    for key, value in (("mode", "peer"), ("scouting/multicast/enabled", False),
                       ("connect/endpoints", list(dict.fromkeys([
                           args.zenoh_endpoint or DEFAULT_ENDPOINT, *meeting_points(args.zenoh_endpoint,
                                                                                    args.zenoh_connect)]))),
                       ("listen/endpoints", ["tcp/127.0.0.1:0"]),
                       ("scouting/delay", 50)):
        config.insert_json5(key, json.dumps(value))
    key = zenoh_key(args.zenoh_prefix, vehicle_id, REFERENCE_TOPIC)
    payload = reference_sample(vehicle_id, plan.name, plan.params.integration.dt_s, plan.reference_enu_m)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as e:
        raise ValueError(f"--zenoh-endpoint {args.zenoh_endpoint or DEFAULT_ENDPOINT}: cannot open the Zenoh "
                         f"session: {e}") from None
    try:
        session.declare_queryable(key, lambda query: query.reply(key, payload, encoding="application/json"))
        publisher = session.declare_publisher(key, encoding="application/json")
        publisher.declare_matching_listener(lambda status: status.matching and publisher.put(payload))
        publisher.put(payload)
        yield
    finally:
        session.close()
