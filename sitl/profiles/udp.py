"""The default profile: the lock-step link over MAVLink 2 / UDP (sitl.server.UdpLink) on --listen,
udp:127.0.0.1:14560+N (docs/sitl.md)."""
from __future__ import annotations

import gc
import logging
import socket

from sitl.core import VehicleCore
from sitl.options import Options
from sitl.server import UdpLink

from .common.sockets import bind

NAME = "udp"
HELP = "a driver steps the vehicle with HIL_ACTUATOR_CONTROLS over MAVLink 2 / UDP on --listen"
SELECTOR = None
log = logging.getLogger("sitl")


def add_arguments(group) -> None:
    """None of its own: --listen, --realtime, --spin-us, ... are everyone's."""


def prepare(opts: Options) -> Options:
    """Nothing more to check: the common options are its plan."""
    return opts


def run(core: VehicleCore, opts: Options) -> int:
    sock = bind(opts.host, opts.port, socket.SOCK_DGRAM, "--listen")
    host, port = sock.getsockname()[:2]
    print(f"quadsitl: listening on udp:{host}:{port} sysid {opts.sysid}", flush=True)
    link = UdpLink(core, sock, opts.signing_key, opts.tlog, opts.realtime, spin_s=opts.spin_s)
    gc.freeze()   # start-up objects (numpy, pymavlink's tables) out of the collector's scans
    try:
        link.serve_forever()
    finally:
        sock.close()
        log.info("steps %(steps)d, resends %(resends)d, rejected %(rejected)d", link.stats)
    return 0
