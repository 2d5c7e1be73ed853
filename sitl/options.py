"""Command line of `python -m sitl`: parsing and validation, before any socket or file is opened
(except that --tlog is created here, so that an unwritable path fails early too).

Every problem is an OptionError with a one-line message; `__main__` prints it and exits 2.
"""
from __future__ import annotations

import argparse
import ipaddress
import math
from dataclasses import dataclass

from vehicle import ParamError, Params, load_params
from wire import params as wire_params

from .geo import Home
from .tlog import Tlog

DEFAULT_LISTEN = "udp:127.0.0.1:14560"
LOG_LEVELS = ("debug", "info", "warning", "error")


class OptionError(ValueError):
    """A bad option or file; the message is one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print usage and exit; we want one line
        raise OptionError(message)


@dataclass
class Options:
    host: str
    port: int
    params: Params
    home: Home
    sysid: int
    realtime: float | None
    tlog: Tlog | None
    signing_key: bytes | None
    log_level: str
    spin_s: float
    px4: bool
    instance: int
    args: argparse.Namespace
    """The raw namespace (telemetry and PX4 options live there)."""


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="quadsitl", description="Lock-step quadrotor SITL over MAVLink 2 / UDP.")
    p.add_argument("--listen", default=DEFAULT_LISTEN, metavar="udp:HOST:PORT",
                   help=f"where to bind (default {DEFAULT_LISTEN}; port 0 picks a free one)")
    p.add_argument("--params", metavar="FILE.toml", help="parameter file (see vehicle/params/paper.toml)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a MAVLink parameter (repeatable, applied after --params)")
    p.add_argument("--home", default="47.397742,8.545594,488.0", metavar="LAT,LON,ALT",
                   help="home position: degrees, degrees, metres above mean sea level")
    p.add_argument("--sysid", default="1", metavar="N", help="MAVLink system id, 1..255 (default 1)")
    p.add_argument("--realtime", metavar="FACTOR",
                   help="free-run: with no driver, advance at FACTOR times wall-clock speed")
    p.add_argument("--tlog", metavar="FILE", help="record every MAVLink frame in and out")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing secret: a file of 32 bytes (or 64 hex digits)")
    p.add_argument("--spin-us", default="300", metavar="US",
                   help="after each datagram, poll this long before sleeping (default 300; 0: never poll)")
    p.add_argument("--log-level", default="warning", choices=LOG_LEVELS)
    p.add_argument("--px4", action="store_true", help="PX4 profile: TCP link on 4560+N (sitl.px4)")
    p.add_argument("--instance", default=None, metavar="N", help="PX4 instance N (with --px4)")
    return p


def _listen(text: str) -> tuple[str, int]:
    scheme, _, rest = text.partition(":")
    host, sep, port = rest.rpartition(":")
    if scheme != "udp" or not sep:
        raise OptionError(f"--listen {text!r}: expected udp:HOST:PORT")
    if not host:
        raise OptionError(f"--listen {text!r}: an explicit HOST is required")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if host != "localhost":
            raise OptionError(f"--listen {text!r}: HOST must be an IP address or localhost") from None
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise OptionError(f"--listen {text!r}: PORT must be 0..65535")
    return host, int(port)


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise OptionError(f"{what} {text!r}: not a number") from None
    if not math.isfinite(v):
        raise OptionError(f"{what} {text!r}: must be finite")
    return v


def _home(text: str) -> Home:
    parts = text.split(",")
    if len(parts) != 3:
        raise OptionError(f"--home {text!r}: expected LAT,LON,ALT")
    lat, lon, alt = (_number(x, "--home") for x in parts)
    if not -90 <= lat <= 90 or not -180 <= lon <= 180:
        raise OptionError(f"--home {text!r}: latitude must lie in [-90, 90], longitude in [-180, 180]")
    return Home(lat, lon, alt)


def _int(text: str, what: str, lo: int, hi: int) -> int:
    if not text.strip().isdigit() or not lo <= int(text) <= hi:
        raise OptionError(f"{what} {text!r}: must be an integer in [{lo}, {hi}]")
    return int(text)


def _signing_key(path: str) -> bytes:
    try:
        raw = open(path, "rb").read()
    except OSError as e:
        raise OptionError(f"--signing-key {path}: cannot read: {e.strerror}") from None
    if len(raw) == 32:
        return raw
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    raise OptionError(f"--signing-key {path}: must hold exactly 32 bytes or 64 hex digits, has {len(raw)} bytes")


def _params(args) -> Params:
    try:
        params = load_params(args.params) if args.params else Params()
        for text in args.param:
            name, value = wire_params.parse_assignment(text)
            params = wire_params.with_value(params, name, value)
    except ParamError as e:
        raise OptionError(str(e)) from None
    return params


def parse(parser: argparse.ArgumentParser, argv: list[str] | None) -> Options:
    """Parse and validate; opens the --tlog file last (nothing else is opened)."""
    args = parser.parse_args(argv)
    host, port = _listen(args.listen)
    params = _params(args)
    home = _home(args.home)
    sysid = _int(args.sysid, "--sysid", 1, 255)
    realtime = None
    if args.realtime is not None:
        realtime = _number(args.realtime, "--realtime")
        if not 0 < realtime <= 1000:
            raise OptionError(f"--realtime {args.realtime!r}: must lie in (0, 1000]")
    if args.instance is not None and not args.px4:
        raise OptionError("--instance needs --px4")
    instance = 0 if args.instance is None else _int(args.instance, "--instance", 0, 999)
    spin_s = _int(args.spin_us, "--spin-us", 0, 100_000) * 1e-6
    key = _signing_key(args.signing_key) if args.signing_key else None
    tlog = None
    if args.tlog:
        try:
            tlog = Tlog(args.tlog)
        except OSError as e:
            raise OptionError(f"--tlog {args.tlog}: cannot write: {e.strerror}") from None
    return Options(host, port, params, home, sysid, realtime, tlog, key, args.log_level, spin_s, args.px4, instance,
                   args)
