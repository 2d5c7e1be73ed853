"""The default profile: the lock-step link over MAVLink 2 / UDP (sitl.server.UdpLink) on --listen,
udp:127.0.0.1:14560+N (docs/sitl.md), and a ground-station stream towards udp:127.0.0.1:14550+N (14550 from N = 10 on)
(--gcs-stream; off with --no-gcs-stream), where QGroundControl listens by default, so that it finds
the vehicle without being told an address, as it finds PX4's and ArduPilot's SITLs."""
from __future__ import annotations

import logging
import socket

from sitl import datagrams
from sitl.core import VehicleCore
from sitl.lockstep import DRIVER_LAPSE_S
from sitl.options import DEFAULT_HOST, DEFAULT_PORT, OptionError, Options, check_host, seconds
from sitl.server import UdpLink

from .common.sockets import bind

NAME = "udp"
HELP = "a driver steps the vehicle with HIL_ACTUATOR_CONTROLS over MAVLink 2 / UDP on --listen"
SELECTOR = None
GCS_STREAM_PORT = 14550
"""Where QGroundControl (and MAVProxy's --out) listen by default: instance N streams to 14550+N
below 10 and to 14550 from 10 on (14550+N would be instance N-10's own lock-step port)."""
log = logging.getLogger("sitl")


def add_arguments(group) -> None:
    """The ground-station stream; --listen, --realtime, --spin-us, ... are everyone's."""
    group.add_argument("--gcs-stream", default=None, metavar="udp:HOST:PORT",
                       help=f"send heartbeats and the ground-station stream there unasked, as to any peer (default "
                            f"udp:{DEFAULT_HOST}:{GCS_STREAM_PORT}+N for --instance N below 10, else "
                            f"{GCS_STREAM_PORT}, where QGroundControl listens)")
    group.add_argument("--no-gcs-stream", action="store_true", default=False,
                       help="send nothing unasked: only peers that speak first get answers")
    group.add_argument("--driver-lapse-s", default=str(DRIVER_LAPSE_S), metavar="S",
                       help="the driver's role lapses after S seconds without a step or reset: another peer may "
                            f"then reset or step (default {DRIVER_LAPSE_S:g}; until then they are refused)")


def _gcs_stream(opts: Options) -> tuple[str, int] | None:
    args = opts.args
    if args.no_gcs_stream:
        if args.gcs_stream is not None:
            raise OptionError("--gcs-stream and --no-gcs-stream: give one of them")
        return None
    if args.gcs_stream is None:
        port = GCS_STREAM_PORT + opts.instance
        return DEFAULT_HOST, port if port < DEFAULT_PORT else GCS_STREAM_PORT
    scheme, _, rest = args.gcs_stream.partition(":")
    host, sep, port = rest.rpartition(":")
    if scheme != "udp" or not sep or not port.isdigit() or not 0 < int(port) <= 65535:
        raise OptionError(f"--gcs-stream {args.gcs_stream!r}: expected udp:HOST:PORT, PORT 1..65535")
    return check_host(host, f"--gcs-stream {args.gcs_stream!r}"), int(port)


def prepare(opts: Options) -> Options:
    """Checks the ground-station stream's address and the driver's lapse; the common options are the
    rest of its plan."""
    opts.gcs_stream = _gcs_stream(opts)
    opts.driver_lapse_s = seconds(opts.args.driver_lapse_s, "--driver-lapse-s", 0.0, 3600.0)
    return opts


def run(core: VehicleCore, opts: Options) -> int:
    sock = bind(opts.host, opts.port, socket.SOCK_DGRAM, "--listen")
    host, port = sock.getsockname()[:2]
    print(f"quadsitl: listening on udp:{host}:{port} sysid {opts.sysid}", flush=True)
    link = UdpLink(core, sock, opts.signing_key, opts.tlog, opts.realtime, spin_s=opts.spin_s,
                   announce_to=opts.gcs_stream, driver_lapse_s=opts.driver_lapse_s)
    datagrams.settle_collector()
    try:
        link.serve_forever()
    finally:
        sock.close()
        log.info("steps %(steps)d, resends %(resends)d, rejected %(rejected)d", link.stats)
    return 0
