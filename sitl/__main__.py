"""`python -m sitl` / `quadsitl`: the lock-step SITL over MAVLink 2 / UDP (README.md).

With --px4 the vehicle core is handed to the PX4 profile instead: `sitl.px4.run(core, options)`
(a module provided separately; see `run_px4`).
"""
from __future__ import annotations

import gc
import importlib
import importlib.util
import logging
import signal
import socket
import sys

from . import telemetry as telemetry_mod
from .core import VehicleCore
from .options import OptionError, Options, build_parser, parse
from .server import Stop, UdpLink

log = logging.getLogger("sitl")


def _px4_module():
    """(sitl.px4 if it exists and offers run(core, opts), else None; why not, for the error line).
    A PX4 module that fails to import leaves the UDP SITL working."""
    try:
        if importlib.util.find_spec("sitl.px4") is None:
            return None, "PX4 profile not available yet"
        module = importlib.import_module("sitl.px4")
    except Exception as e:  # noqa: BLE001 (any failure of that module)
        return None, f"PX4 profile not available: {type(e).__name__}: {e}"
    if not hasattr(module, "run"):
        return None, "PX4 profile not available yet"
    return module, ""


def _fail(message: str) -> int:
    print(f"quadsitl: error: {message}", file=sys.stderr)
    return 2


def _on_signal(signum, frame):
    raise Stop()


def run_px4(px4, core: VehicleCore, opts: Options) -> int:
    """The PX4 profile's entry point, agreed with sitl/px4/:

        sitl.px4.run(core, opts) -> int (exit status)

    `core` is a ready VehicleCore (sitl.core); `opts` the validated sitl.options.Options
    (opts.instance, opts.signing_key, opts.tlog, opts.home, opts.args for the raw namespace, where
    options added by an optional `sitl.px4.add_arguments(parser)` appear). The module owns its
    TCP link and loop; it should let sitl.server.Stop (raised by SIGINT/SIGTERM) propagate or
    return on it."""
    return px4.run(core, opts)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    telemetry_mod.add_arguments(parser)
    px4, px4_missing = _px4_module()
    if px4 is not None and hasattr(px4, "add_arguments"):
        px4.add_arguments(parser)
    try:
        opts = parse(parser, argv)
    except OptionError as e:
        return _fail(str(e))
    if opts.px4 and px4 is None:
        return _fail(px4_missing)
    logging.basicConfig(level=opts.log_level.upper(), format="quadsitl %(levelname)s: %(message)s")
    try:
        telemetry = telemetry_mod.from_args(opts.args, opts.sysid)
    except ValueError as e:
        return _fail(str(e))
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    core = VehicleCore(opts.params, opts.home, opts.sysid, telemetry)
    try:
        if opts.px4:
            return run_px4(px4, core, opts)
        return _serve_udp(core, opts)
    except Stop:
        return 0
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        if core.drops:
            log.warning("dropped: %s", ", ".join(f"{k} {v}" for k, v in sorted(core.drops.items())))
        telemetry.close()
        if opts.tlog:
            opts.tlog.close()


def _serve_udp(core: VehicleCore, opts: Options) -> int:
    family = socket.AF_INET6 if ":" in opts.host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.bind((opts.host, opts.port))
    except OSError as e:
        sock.close()
        return _fail(f"--listen udp:{opts.host}:{opts.port}: cannot bind: {e.strerror}")
    host, port = sock.getsockname()[:2]
    print(f"quadsitl: listening on udp:{host}:{port} sysid {opts.sysid}", flush=True)
    link = UdpLink(core, sock, opts.signing_key, opts.tlog, opts.realtime, spin_s=opts.spin_s)
    gc.freeze()   # start-up objects (numpy, pymavlink's tables) out of the collector's scans
    try:
        link.serve_forever()
    finally:
        sock.close()
        log.info("steps %(steps)d, resends %(resends)d, rejected %(rejected)d", link.stats)


if __name__ == "__main__":
    sys.exit(main())
