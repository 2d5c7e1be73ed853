"""The view's HTTP server: the page and its assets (static/, read once at start) and `/events`,
a Server-Sent Events stream that sends each page, every 1 / rate_hz s of wall time, what it has
not seen yet of the fleet (Fleet.message) as one JSON event. Each page has its own thread; a page
that stops reading is dropped after SEND_TIMEOUT_S, and it never holds up Zenoh's callbacks (they
only update the Fleet).

Limits (docs/sitl.md, "Limits and trust"): at most MAX_CONNECTIONS connections at once (one more
is answered 503 and closed), a request's line and headers within HEADER_TIMEOUT_S of the connect,
a listen backlog of LISTEN_BACKLOG."""
from __future__ import annotations

import importlib.resources
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import urlsplit

import orjson

from .fleet import Fleet

SEND_TIMEOUT_S = 10.0
HEADER_TIMEOUT_S = 5.0
"""A connection that has not sent its request line and headers this long after connecting is closed."""
MAX_CONNECTIONS = 64
"""Connections served at once (pages, asset requests and half-open connections alike)."""
LISTEN_BACKLOG = 128
"""Connections the kernel queues before they are accepted."""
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
    request_queue_size = LISTEN_BACKLOG

    def __init__(self, address: tuple[str, int], fleet: Fleet, rate_hz: float, stop: threading.Event):
        self.fleet, self.period_s, self.stop = fleet, 1.0 / rate_hz, stop
        self.assets = assets()
        self._slots = threading.BoundedSemaphore(MAX_CONNECTIONS)
        self.refused = 0
        """Connections refused (503) because MAX_CONNECTIONS were being served."""
        super().__init__(address, _Handler)

    def process_request(self, request, client_address) -> None:
        """A thread for the connection if a slot is free, else 503 and close (no thread)."""
        if not self._slots.acquire(blocking=False):
            self.refused += 1
            try:
                request.setblocking(False)
                request.send(b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\n\r\n")
            except OSError:
                pass
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()


class _Handler(BaseHTTPRequestHandler):
    server: ViewServer
    timeout = HEADER_TIMEOUT_S
    """The socket's timeout while the request is read (socketserver.StreamRequestHandler)."""

    def setup(self) -> None:
        """Reading the request line and headers has HEADER_TIMEOUT_S in all (a client sending a
        byte now and then is cut too): a timer shuts the socket down unless the request came."""
        super().setup()
        self._deadline = threading.Timer(HEADER_TIMEOUT_S, self._too_slow)
        self._deadline.daemon = True
        self._deadline.start()

    def _too_slow(self) -> None:
        try:
            self.connection.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass

    def finish(self) -> None:
        self._deadline.cancel()
        super().finish()

    def do_GET(self) -> None:
        self._deadline.cancel()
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
