"""The ArduPilot profile of the SITL: `python -m sitl --ardupilot [--instance N]` (docs/ardupilot.md).

Our vehicle as the physics of an ArduPilot SITL through its JSON backend: UDP on 9002 + 10 N
(ArduPilot's rule), one answer per servo packet in lock-step (lockstep.py, link.py), X or plus
frame with ArduPilot's motor order (motors.py), ground contact on, the vehicle at rest on the
ground at home, dt from the packets' frame_rate. ArduPilot derives its own sensors from the state.
The SITL's ground-station UDP link (--listen, 14560+N) and telemetry keep serving the true state;
ArduPilot's own MAVLink (TCP 5760 + 10 N) is its own business.
"""
from __future__ import annotations

import argparse
import functools
import logging
import socket
from dataclasses import dataclass

from sitl import datagrams
from sitl.core import VehicleCore
from sitl.options import OptionError, Options, check_host
from vehicle import ParamError, Params
from vehicle.params import validate

from ..common.observer import ObserverLink
from ..common.sockets import bind
from .link import ArduPilotLink
from .motors import PWM_INDEX
from .profile import DEFAULT_RATE_HZ, ardupilot_vehicle

NAME = "ardupilot"
HELP = "ArduPilot drives the vehicle: the physics of its SITL JSON backend on UDP 9002+10N"
SELECTOR = "--ardupilot"
BASE_PORT = 9002
PORT_PER_INSTANCE = 10
MAX_INSTANCE = 255
"""ArduPilot's -I is one byte: -I 400 is instance 144, whose port it takes."""
OWN_SENSOR_FAULTS = {
    "gyro": ("SIM_GYR1_BIAS_X/Y/Z", "SIM_GYR1_RND", "SIM_GYR_FAIL_MSK"),
    "accel": ("SIM_ACC1_BIAS_X/Y/Z", "SIM_ACC1_RND", "SIM_ACCEL1_FAIL"),
    "mag": ("SIM_MAG1_FAIL", "SIM_MAG1_OFS_X/Y/Z"),
    "baro": ("SIM_BARO_DISABLE", "SIM_BARO_DRIFT", "SIM_BARO_GLITCH", "SIM_BARO_FREEZE"),
    "gps": ("SIM_GPS1_ENABLE", "SIM_GPS1_GLTCH_X/Y/Z", "SIM_GPS1_NUMSATS"),
}
"""ArduPilot simulates its own sensors from the state we send: their faults are its SIM_
parameters (set on its own MAVLink link), and ours are refused naming them (sitl/faults.py)."""
log = logging.getLogger("sitl.profiles.ardupilot")


def add_arguments(group) -> None:
    group.add_argument("--ardupilot-host", default="127.0.0.1", metavar="HOST",
                       help="address the JSON backend's UDP socket binds (default 127.0.0.1)")
    group.add_argument("--ardupilot-port", type=int, default=None, metavar="PORT",
                       help=f"UDP port (default {BASE_PORT} + {PORT_PER_INSTANCE} x instance; 0 picks a free one)")
    group.add_argument("--ardupilot-frame", choices=sorted(PWM_INDEX), default="x",
                       help="x (FRAME_TYPE 1) or plus (FRAME_TYPE 6, PLUSREV) (default x)")


@dataclass(frozen=True)
class Plan:
    options: Options
    params: Params
    """The profile's vehicle at ArduPilot's default rate, until the first packet gives its own,
    checked before any socket opens (the link asks the core for it: VehicleCore.require)."""
    host: str
    port: int
    frame: str


def prepare(opts: Options) -> Plan:
    args: argparse.Namespace = opts.args
    if args.ardupilot_port is None and opts.instance > MAX_INSTANCE:
        raise OptionError(f"--ardupilot on instance {opts.instance}: ArduPilot's -I takes 0..{MAX_INSTANCE} (it wraps "
                          f"larger ones onto other instances' ports); give this vehicle --ardupilot-port")
    port = BASE_PORT + PORT_PER_INSTANCE * opts.instance if args.ardupilot_port is None else args.ardupilot_port
    if not 0 <= port <= 65535:
        raise OptionError(f"--ardupilot-port {port}: must be 0..65535")
    try:
        params = ardupilot_vehicle(opts.params, args.ardupilot_frame, DEFAULT_RATE_HZ)
        validate(params)
    except ParamError as e:
        raise OptionError(f"--ardupilot: {e}") from None
    return Plan(opts, params, check_host(args.ardupilot_host, f"--ardupilot-host {args.ardupilot_host!r}"), port,
                args.ardupilot_frame)


def open_link(core: VehicleCore, plan: Plan) -> ArduPilotLink:
    """The member's link, its sockets bound and the vehicle reset, not yet served: `run` serves it
    alone, a fleet in its own loop (sitl.fleet: its `readers`, `duties_if_due`, `close`). OptionError
    (one line) if a port cannot be had (nothing is left open then)."""
    opts = plan.options
    sock = bind(plan.host, plan.port, socket.SOCK_DGRAM, "--ardupilot")
    try:
        udp = bind(opts.host, opts.port, socket.SOCK_DGRAM, "--listen")
    except OptionError:
        sock.close()
        raise
    core.require(functools.partial(ardupilot_vehicle, frame=plan.frame, rate_hz=DEFAULT_RATE_HZ))
    core.reset()
    gcs = ObserverLink(core, udp, opts.signing_key, opts.tlog, driver="ArduPilot")
    link = ArduPilotLink(core, sock, plan.frame, gcs=gcs, spin_s=opts.spin_s)
    print(f"quadsitl: ArduPilot JSON backend on udp:{plan.host}:{sock.getsockname()[1]}, ground stations on "
          f"udp:{opts.host}:{udp.getsockname()[1]}, sysid {opts.sysid}", flush=True)
    return link


def run(core: VehicleCore, plan: Plan) -> int:
    link = open_link(core, plan)
    datagrams.settle_collector()
    try:
        link.serve_forever()
    finally:
        link.close()
        log.info("ArduPilot link: %s", ", ".join(f"{k} {v}" for k, v in sorted(link.stats.items())) or "no packet")
    return 0
