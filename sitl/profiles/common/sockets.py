"""Sockets of the profiles: a bind whose failure is a one-line OptionError naming the port."""
from __future__ import annotations

import errno
import socket

from sitl.options import OptionError


def bind(host: str, port: int, kind: int, option: str) -> socket.socket:
    """A profile's socket (UDP or TCP, IPv4 or IPv6) bound to host:port; an OptionError that names
    the option and the port, and for a port in use suggests --instance N."""
    scheme = "tcp" if kind == socket.SOCK_STREAM else "udp"
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, kind)
    if kind == socket.SOCK_STREAM:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        hint = " (another SITL? give this one its own --instance N)" if e.errno == errno.EADDRINUSE else ""
        raise OptionError(f"{option} {scheme}:{host}:{port}: cannot bind: {e.strerror}{hint}") from None
    return sock
