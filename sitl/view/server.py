"""The view's HTTP server: the page and its assets (static/, read once at start) and `/events`,
a Server-Sent Events stream that sends each page, every 1 / rate_hz s of wall time, what it has
not seen yet of the fleet (Fleet.message) as one JSON event. Each page has its own thread; a page
that stops reading is dropped after SEND_TIMEOUT_S, and it never holds up Zenoh's callbacks (they
only update the Fleet)."""
from __future__ import annotations

import importlib.resources
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import urlsplit

import orjson

from .fleet import Fleet

SEND_TIMEOUT_S = 10.0
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".png": "image/png", ".svg": "image/svg+xml"}


def assets() -> dict[str, tuple[bytes, str]]:
    """'/static/NAME' -> (content, content type) of every file of static/, and '/' its index.html."""
    found = {}
    for item in (importlib.resources.files(__package__) / "static").iterdir():
        suffix = "." + item.name.rsplit(".", 1)[-1]
        if item.is_file() and suffix in _TYPES:
            found[f"/static/{item.name}"] = (item.read_bytes(), _TYPES[suffix])
    found["/"] = found["/static/index.html"]
    return found


class ViewServer(ThreadingHTTPServer):
    """Binds at construction (OSError when the port is taken); serve_forever() serves."""

    daemon_threads = True

    def __init__(self, address: tuple[str, int], fleet: Fleet, rate_hz: float, stop: threading.Event):
        self.fleet, self.period_s, self.stop = fleet, 1.0 / rate_hz, stop
        self.assets = assets()
        super().__init__(address, _Handler)


class _Handler(BaseHTTPRequestHandler):
    server: ViewServer

    def do_GET(self) -> None:
        path = urlsplit(self.path).path
        if path == "/events":
            self._events()
        elif path in self.server.assets:
            content, kind = self.server.assets[path]
            self.send_response(200)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(content)))
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            self.wfile.write(content)
        else:
            self.send_error(404)

    def _events(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.connection.settimeout(SEND_TIMEOUT_S)
        cursor: dict[str, list[int]] = {}
        try:
            while not self.server.stop.is_set():
                self.wfile.write(b"data: " + orjson.dumps(self.server.fleet.message(cursor)) + b"\n\n")
                self.server.stop.wait(self.server.period_s)
        except (BrokenPipeError, ConnectionResetError, socket.timeout):
            pass  # the page went away, or stopped reading

    def log_message(self, format: str, *args) -> None:
        """Quiet: no line per request."""
