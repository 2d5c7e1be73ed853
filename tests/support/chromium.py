"""Headless Chromium driven over its DevTools protocol, with nothing but the standard library: a
WebSocket client of a few lines (RFC 6455: masked text frames out, unmasked frames in) that sends
Runtime.evaluate and Page.captureScreenshot.

`Chromium(url)` starts `chromium --headless --remote-debugging-port=0` on a fresh profile,
reads the DevTools port from the line Chromium prints, attaches to its page and waits until it
has loaded; close() stops it and every process it started (its own process group: renderer and
zygote children outlive the browser process by a moment and still write into the profile), then
removes the profile. BROWSER is the executable found on PATH, or None (then the browser tests skip, saying so).
"""
from __future__ import annotations

import base64
import json
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request

from .processes import stop_process

BROWSER = shutil.which("chromium") or shutil.which("chromium-browser")
SKIP_REASON = "no chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)"
START_TIMEOUT_S = 15.0


class Chromium:
    def __init__(self, url: str, width: int = 1400, height: int = 1100):
        self._profile = tempfile.mkdtemp(prefix="quadsitl-chromium-")
        self.proc = subprocess.Popen(
            [BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--disable-dev-shm-usage", "--remote-debugging-port=0", "--remote-allow-origins=*",
             f"--user-data-dir={self._profile}", f"--window-size={width},{height}", url],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, bufsize=0,
            start_new_session=True)
        try:
            port = self._devtools_port()
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as answer:
                page = next(t for t in json.load(answer) if t["type"] == "page")
            self._sock = _websocket(page["webSocketDebuggerUrl"])
            self._id = 0
            self.wait_for(f"location.href === {json.dumps(url)} && document.readyState === 'complete'",
                          START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise

    def _devtools_port(self) -> int:
        """The port of Chromium's "DevTools listening on" line. Its stderr is unbuffered (bufsize=0):
        a buffered readline after select would take the lines that came together and leave that one
        unseen by the next select (a reader late on a busy machine)."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if select.select([self.proc.stderr], [], [], 0.2)[0]:
                line = self.proc.stderr.readline().decode(errors="replace")
                if line.startswith("DevTools listening on ws://"):
                    return int(line.split("ws://")[1].split("/")[0].rsplit(":", 1)[1])
                if not line:
                    break
        raise RuntimeError(f"chromium printed no DevTools port within {START_TIMEOUT_S} s")

    def call(self, method: str, **params):
        """One DevTools command; its result (events in between are ignored)."""
        self._id += 1
        _send(self._sock, json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            answer = json.loads(_receive(self._sock))
            if answer.get("id") == self._id:
                if "error" in answer:
                    raise RuntimeError(f"{method}: {answer['error']}")
                return answer["result"]

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (JSON-able values only)."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout_s: float = 5.0, period_s: float = 0.1):
        """The first truthy value of expression, polled; TimeoutError after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"{expression} still {value!r} after {timeout_s} s")
            time.sleep(period_s)

    def screenshot(self, clip: dict | None = None) -> bytes:
        """A PNG of the page, or of clip {x, y, width, height} (CSS pixels)."""
        params = {"format": "png"}
        if clip:
            params["clip"] = {**clip, "scale": 1}
        return base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])

    def close(self) -> None:
        if getattr(self, "_sock", None):
            self._sock.close()
        stop_process(self.proc)
        self.proc.stderr.close()
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        _remove_profile(self._profile)


def _remove_profile(path: str, timeout_s: float = 5.0) -> None:
    """Remove the profile directory, retrying while a dying child still writes into it."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            shutil.rmtree(path)
            return
        except FileNotFoundError:
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _websocket(url: str) -> socket.socket:
    """A connected WebSocket to ws://HOST:PORT/PATH, after the opening handshake."""
    hostport, _, path = url.removeprefix("ws://").partition("/")
    host, _, port = hostport.rpartition(":")
    sock = socket.create_connection((host, int(port)), timeout=10)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                  f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = sock.recv(1)
        if not chunk:
            raise ConnectionError("DevTools closed the WebSocket handshake")
        head += chunk
    if b" 101 " not in head.split(b"\r\n")[0]:
        raise ConnectionError(f"DevTools refused the WebSocket: {head.splitlines()[0]!r}")
    return sock


def _send(sock: socket.socket, text: str) -> None:
    data, mask = text.encode(), os.urandom(4)
    n = len(data)
    header = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else
                              bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 else
                              bytes([0x80 | 127]) + struct.pack(">Q", n))
    sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))


def _receive(sock: socket.socket) -> str:
    """The next whole text message (fragments joined)."""
    message = b""
    while True:
        first, second = _exactly(sock, 2)
        n = second & 0x7F
        if n == 126:
            n = struct.unpack(">H", _exactly(sock, 2))[0]
        elif n == 127:
            n = struct.unpack(">Q", _exactly(sock, 8))[0]
        message += _exactly(sock, n)
        if first & 0x80:
            return message.decode()


def _exactly(sock: socket.socket, n: int) -> bytes:
    data = bytearray()
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionError("DevTools closed the WebSocket")
        data += chunk
    return bytes(data)
