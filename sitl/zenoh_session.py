"""Opening a Zenoh session from command-line options: shared by the SITL and `sitl.watch`.

Precedence: built-in defaults < the `--zenoh-config` file < the other command-line options.
Built-in defaults keep everything on this machine: peer mode, multicast scouting off, and
LOCAL_ENDPOINT as the meeting point (the SITL listens there, a subscriber connects there; in
client mode both connect there, where a zenohd router is expected). Every failure is a ValueError
with a one-line message. zenoh is imported by the functions that build or open a configuration
only: declaring the options needs no eclipse-zenoh.
"""
from __future__ import annotations

import argparse
import json
import re
from typing import TYPE_CHECKING

from wire.zenoh import VIEW_ENDPOINT, local_endpoint

if TYPE_CHECKING:
    import zenoh

LOCAL_ENDPOINT = local_endpoint()
"""Where a default SITL (instance 0) listens. A SITL started with no Zenoh session option also
connects to a running view's VIEW_ENDPOINT (sitl.telemetry): it is connected to the view before
its first frame, so the view shows a flight from its start (docs/view.md)."""
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
"""How often an endpoint that does not answer is tried again (Zenoh's default: 1 s, growing to 4 s):
a view or watch started before its SITL, or a SITL started before the view, meet within 1 s."""
MAX_INSTANCE = 99
SCOUTING_DELAY_MS = 50
"""How long zenoh.open waits for connect endpoints that do not answer (Zenoh's default 500 ms);
a reachable loopback endpoint connects, and its declarations arrive, well within it."""
MODES = ("peer", "client")
PRIORITIES = ("idle", "normal")
"""The publisher process's CPU priorities (--zenoh-priority): idle (default) publishes on CPU time
the lock-step loop and everything else on the machine leave over, so publishing never takes CPU
from a step; normal competes like any process (every sample even on a saturated machine, at the
cost of step rate)."""
TX_QUEUE_BATCHES = 16
"""deepen_tx_queue's depth, the most Zenoh allows."""
_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic")


def add_session_arguments(group) -> None:
    """The options that say how to join the Zenoh network (an argparse parser or group)."""
    group.add_argument("--zenoh-mode", choices=MODES, default=None,
                       help="Zenoh mode (default peer, or the config file's)")
    group.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                       help="connect to this Zenoh endpoint, e.g. tcp/192.168.1.10:7447 (repeatable)")
    group.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                       help="listen on this Zenoh endpoint, e.g. tcp/0.0.0.0:7447 (repeatable)")
    group.add_argument("--zenoh-config", metavar="FILE",
                       help="a Zenoh JSON5 configuration file for everything else")


def add_instance_argument(parser) -> None:
    """--instance N of a subscriber (sitl.watch, sitl.view): the SITL instance it connects to."""
    def instance(text: str) -> int:
        if not text.isdigit() or int(text) > MAX_INSTANCE:
            raise argparse.ArgumentTypeError(f"must be an integer in [0, {MAX_INSTANCE}], got {text!r}")
        return int(text)
    parser.add_argument("--instance", type=instance, default=0, metavar="N",
                        help=f"connect to SITL instance N's endpoint, tcp/127.0.0.1:7447+N, 0..{MAX_INSTANCE} "
                             "(default 0; instances N > 0 connect to instance 0, so 0 sees them all), unless "
                             "--zenoh-connect or --zenoh-config says where")


def session_config(args: argparse.Namespace, *, serves: bool) -> zenoh.Config:
    """The Zenoh configuration the options ask for.

    serves: True for the SITL (in peer mode it listens on LOCAL_ENDPOINT unless told otherwise),
    False for a subscriber (it connects to the endpoint of its --instance, LOCAL_ENDPOINT by
    default, unless told otherwise, and listens nowhere unless told).
    """
    import zenoh

    config = _load_file(args.zenoh_config) if args.zenoh_config else zenoh.Config()
    from_file = args.zenoh_config is not None
    mode = args.zenoh_mode or _configured(config, "mode") or "peer"
    _insert(config, "mode", mode)
    if _configured(config, "scouting/multicast/enabled") is None:
        _insert(config, "scouting/multicast/enabled", False)
    if _configured(config, "scouting/delay") is None:
        _insert(config, "scouting/delay", SCOUTING_DELAY_MS)
    if _configured(config, "connect/retry") is None:
        _insert(config, "connect/retry", CONNECT_RETRY)
    for endpoint in (*args.zenoh_listen, *args.zenoh_connect):
        _check_endpoint(endpoint)
    listen = args.zenoh_listen or ([LOCAL_ENDPOINT] if serves and mode == "peer" else [])
    if args.zenoh_listen or not (from_file and _file_sets_listen(config)):
        _insert(config, "listen/endpoints", listen)
    meeting = LOCAL_ENDPOINT if serves else local_endpoint(getattr(args, "instance", 0))
    connect = args.zenoh_connect or ([] if serves and mode == "peer" else [meeting])
    if args.zenoh_connect or not (from_file and _configured(config, "connect/endpoints")):
        _insert(config, "connect/endpoints", connect)
    return config


def deepen_tx_queue(config: zenoh.Config) -> None:
    """Zenoh's queue of outgoing data at its deepest, 16 batches of up to 64 KiB instead of 2,
    unless the configuration file sets it: a publisher's bursts then wait there rather than being
    dropped while a subscriber catches up."""
    import zenoh

    key = "transport/link/tx/queue/size/data"
    if _configured(config, key) == _configured(zenoh.Config(), key):
        _insert(config, key, TX_QUEUE_BATCHES)


def open_session(config: zenoh.Config) -> zenoh.Session:
    """zenoh.open, its errors (port in use, no router in client mode, ...) as ValueError."""
    import zenoh

    try:
        return zenoh.open(config)
    except zenoh.ZError as e:
        message = zenoh_message(e)
        if "in use" in message:
            message += " (another SITL or a zenohd? give this one its own --instance N or --zenoh-listen)"
        raise ValueError(f"cannot open the Zenoh session ({describe(config)}): {message}") from None


def describe(config: zenoh.Config) -> str:
    """'mode peer, listen [...], connect [...], multicast scouting off': for errors and the log."""
    multicast = "off" if _configured(config, "scouting/multicast/enabled") is False else "on"
    return (f"mode {_configured(config, 'mode')}, listen {_configured(config, 'listen/endpoints')}, "
            f"connect {_configured(config, 'connect/endpoints')}, multicast scouting {multicast}")


def zenoh_message(error: Exception) -> str:
    """A ZError's text on one line, without the Rust source locations it carries."""
    text = re.sub(r" at /\S+\.rs:\d+\.?", "", str(error))
    text = re.sub(r'(Json5Err\(|JSON error: )?Message \{ msg: "(.*?)".*', r"\2", text)
    return " ".join(text.split())


def _check_endpoint(endpoint: str) -> None:
    """IP endpoints need HOST:PORT: Zenoh finds that out only when it uses one, and a peer does
    not fail on an endpoint it cannot connect to (it keeps trying, as it should for a router
    that is not up yet)."""
    protocol, _, locator = endpoint.partition("/")
    address = re.split(r"[?#]", locator)[0]
    _, colon, port = address.rpartition(":")
    if protocol in _IP_PROTOCOLS and not (colon and port.isdigit() and int(port) <= 65535):
        raise ValueError(f"Zenoh endpoint {endpoint!r}: expected {protocol}/HOST:PORT, PORT 0..65535")


def _load_file(path: str) -> zenoh.Config:
    import zenoh

    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as e:
        raise ValueError(f"--zenoh-config {path}: {zenoh_message(e)}") from None


def _configured(config: zenoh.Config, key: str):
    """The value at key, or None where nothing set it (Zenoh reports unset keys as null)."""
    return json.loads(config.get_json(key))


def _file_sets_listen(config: zenoh.Config) -> bool:
    """Zenoh's default listen endpoints are a per-mode map; a file that sets them gives a list."""
    import zenoh

    return _configured(config, "listen/endpoints") != _configured(zenoh.Config(), "listen/endpoints")


def _insert(config: zenoh.Config, key: str, value) -> None:
    import zenoh

    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as e:
        raise ValueError(f"Zenoh {key} {json.dumps(value)}: {zenoh_message(e)}") from None
