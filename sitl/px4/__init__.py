"""The PX4 profile of the SITL: `python -m sitl --px4 [--instance N]` (README.md).

Our vehicle as the simulator of a PX4 SITL: TCP server on 4560+N, X frame with PX4's rotor
numbering, ground contact on, the vehicle on the ground at home, frame dt 4 ms, sensors from the
true state (sitl.sensors), PX4's lock-step rule (lockstep.py, link.py). The SITL's ground-station UDP
link and telemetry keep serving the true state.
"""
from __future__ import annotations

import argparse
import logging
import socket
import sys

from sitl.core import VehicleCore
from sitl.options import Options
from sitl.sensors import SensorParams
from vehicle import ParamError
from wire import params as wire_params

from .gcs import ObserverLink
from .link import DEFAULT_WAIT_S, Px4Link
from .profile import px4_vehicle

log = logging.getLogger("sitl.px4")

BASE_PORT = 4560


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("PX4 profile (with --px4)")
    g.add_argument("--px4-host", default="127.0.0.1", metavar="HOST",
                   help="address the PX4 TCP server binds (default 127.0.0.1)")
    g.add_argument("--px4-port", type=int, default=None, metavar="PORT",
                   help=f"TCP port (default {BASE_PORT} + instance; 0 picks a free one)")
    g.add_argument("--px4-wait-ms", type=float, default=DEFAULT_WAIT_S * 1e3, metavar="MS",
                   help="longest wait for PX4's controls of a frame in lock-step (default %(default).0f)")
    g.add_argument("--sensor-seed", type=int, default=0, metavar="N", help="seed of the sensor noise (default 0)")


def _bind(host: str, port: int, kind: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, kind)
    if kind == socket.SOCK_STREAM:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except Exception:
        sock.close()
        raise
    return sock


def run(core: VehicleCore, opts: Options) -> int:
    args = opts.args
    if not 0 < args.px4_wait_ms <= 900:
        print(f"quadsitl: error: --px4-wait-ms {args.px4_wait_ms}: must lie in (0, 900]", file=sys.stderr)
        return 2
    if not 0 <= args.sensor_seed < 2 ** 63:
        print(f"quadsitl: error: --sensor-seed {args.sensor_seed}: must be >= 0", file=sys.stderr)
        return 2
    tcp_port = BASE_PORT + opts.instance if args.px4_port is None else args.px4_port
    udp_port = opts.port + opts.instance if opts.port else 0
    try:
        core.requested = px4_vehicle(core.requested)
    except ParamError as e:
        print(f"quadsitl: error: --px4: {e}", file=sys.stderr)
        return 2
    try:
        server = _bind(args.px4_host, tcp_port, socket.SOCK_STREAM)
    except (OSError, OverflowError) as e:
        print(f"quadsitl: error: --px4: tcp:{args.px4_host}:{tcp_port}: cannot bind: {e}", file=sys.stderr)
        return 2
    try:
        udp = _bind(opts.host, udp_port, socket.SOCK_DGRAM)
    except (OSError, OverflowError) as e:
        server.close()
        print(f"quadsitl: error: udp:{opts.host}:{udp_port}: cannot bind: {e}", file=sys.stderr)
        return 2
    server.listen(4)
    core.telemetry.params(wire_params.values(core.requested))
    gcs = ObserverLink(core, udp, opts.signing_key, opts.tlog)
    link = Px4Link(core, server, SensorParams(seed=args.sensor_seed), wait_s=args.px4_wait_ms / 1e3,
                   speed=opts.realtime or 1.0, gcs=gcs, tlog=opts.tlog)
    print(f"quadsitl: PX4 link on tcp:{args.px4_host}:{server.getsockname()[1]}, ground stations on "
          f"udp:{opts.host}:{udp.getsockname()[1]}, sysid {opts.sysid}", flush=True)
    try:
        link.serve_forever()
    finally:
        link.close()
        server.close()
        udp.close()
        log.info("PX4 link: %s", ", ".join(f"{k} {v}" for k, v in link.stats.items()))
    return 0
