"""`python -m sitl.view`: serve a live view of every vehicle publishing on Zenoh (docs/view.md).

    python -m sitl.view [--host 127.0.0.1] [--port 8090] [--rate-hz 20] [Zenoh options as sitl.watch]

It joins the Zenoh network as `sitl.watch` does (by default it connects to a default SITL's
tcp/127.0.0.1:7447), prints `quadsitl.view: serving http://HOST:PORT/` and serves until Ctrl-C
or SIGTERM (exit status 0). A port in use, a bad option or a Zenoh session that cannot open is
one line on stderr and exit status 2.
"""
from __future__ import annotations

import argparse
import errno
import math
import signal
import sys
import threading

from wire.cli import Parser, fail
from wire.zenoh import DEFAULT_PREFIX, VIEW_ENDPOINT

from ..zenoh_publisher import lower_priority
from ..zenoh_session import PRIORITIES, add_instance_argument, add_session_arguments, open_session, session_config
from . import feed
from .fleet import Fleet
from .server import ViewServer

DEFAULT_PORT = 8090
PROG = "quadsitl.view"


def _port(text: str) -> int:
    if not text.isdigit() or int(text) > 65535:
        raise argparse.ArgumentTypeError(f"expected 0..65535 (0: a free port), got {text!r}")
    return int(text)


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and 0 < value <= 100):
        raise argparse.ArgumentTypeError(f"must be in (0, 100], got {text}")
    return value


def _vehicle_ids(text: str) -> frozenset[str]:
    ids = frozenset(v.strip() for v in text.split(","))
    if "" in ids or any("/" in v or "*" in v for v in ids):
        raise argparse.ArgumentTypeError(f"expected vehicle ids separated by commas, got {text!r}")
    return ids


def _open(args: argparse.Namespace):
    """The view's Zenoh session: it connects where the SITLs listen (--instance) and, unless told
    where to listen, listens on VIEW_ENDPOINT, where SITLs started with the default options connect
    before their first frame. A VIEW_ENDPOINT taken (another view) is said in one line, and this
    view goes on without it (it still finds the SITLs it connects to)."""
    if args.zenoh_listen or args.zenoh_config:
        return open_session(session_config(args, serves=False))
    try:
        return open_session(session_config(argparse.Namespace(**{**vars(args), "zenoh_listen": [VIEW_ENDPOINT]}),
                                           serves=False))
    except ValueError as e:
        if "in use" not in str(e):
            raise
        print(f"{PROG}: note: {VIEW_ENDPOINT} is taken (another view?): SITLs started from now on show up here "
              "once this view connects to them, not from their first frame", file=sys.stderr)
        return open_session(session_config(args, serves=False))


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="python -m sitl.view", name=PROG, description=__doc__.split("\n")[0],
                    epilog="exit status: 0 ended by Ctrl-C or SIGTERM, 2 usage error")
    add_instance_argument(parser)
    add_session_arguments(parser)
    parser.add_argument("--zenoh-prefix", default=DEFAULT_PREFIX, metavar="PREFIX",
                        help=f"the SITLs' key prefix (default {DEFAULT_PREFIX})")
    parser.add_argument("--trust-vehicles", type=_vehicle_ids, default=None, metavar="ID[,ID...]",
                        help="show only these vehicle ids; samples of any other are refused and counted "
                             "(default: every vehicle on the prefix; any Zenoh peer may publish there)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="the address to serve on (default 127.0.0.1; 0.0.0.0 opens it to the network, "
                             "without authentication)")
    parser.add_argument("--port", type=_port, default=DEFAULT_PORT, help=f"HTTP port (default {DEFAULT_PORT}; 0: a free one)")
    parser.add_argument("--rate-hz", type=_rate, default=20.0, metavar="HZ",
                        help="updates pushed to each page per second of wall time (default 20)")
    parser.add_argument("--priority", choices=PRIORITIES, default="idle",
                        help="this process's CPU priority (default idle: only CPU time the SITLs leave over)")
    args = parser.parse_args(argv)
    stop = threading.Event()
    fleet = Fleet(trusted=args.trust_vehicles)
    try:
        server = ViewServer((args.host, args.port), fleet, args.rate_hz, stop)
    except OSError as e:
        hint = " (another view? give this one --port N, or --port 0 for a free one)" if e.errno == errno.EADDRINUSE else ""
        return fail(PROG, f"cannot serve on {args.host}:{args.port}: {e.strerror or e}{hint}")
    try:
        session = _open(args)
    except ValueError as e:
        server.server_close()
        return fail(PROG, str(e))
    if args.priority == "idle":
        lower_priority()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    feed.attach(session, args.zenoh_prefix, fleet, stop)
    host, port = server.server_address[:2]
    print(f"{PROG}: serving http://{host}:{port}/", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        server.server_close()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
