"""The view under hostile input (issue 24 #7, #10): a bounded number of vehicles, bounded samples,
vehicles outside --trust-vehicles refused; its HTTP server bounded in connections, in the time a
request may take to arrive, and with a listen backlog for many pages at once."""
from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from sitl.view import samples, server
from sitl.view.fleet import MAX_VEHICLES, STALE_S, Fleet
from sitl.view.server import ViewServer


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _state(vehicle: str, t_us: int = 0, **extra) -> bytes:
    return json.dumps({"schema_version": 1, "vehicle_id": vehicle, "t_us": t_us, "t_s": t_us / 1e6,
                       "pos_enu_m": [0.0, 0.0, 1.0], "vel_enu_mps": [0.0] * 3, "quat_wxyz_enu_flu": [1.0, 0, 0, 0],
                       "euler_rad_enu": [0.0] * 3, **extra}).encode()


def test_at_most_max_vehicles_and_a_stale_one_makes_room():
    clock = Clock()
    fleet = Fleet(clock)
    for n in range(MAX_VEHICLES * 3):                     # 20,000 fake ids in the issue: here 3x the limit
        fleet.receive(f"quadsitl/{n}/state", _state(str(n)))
    message = fleet.message({})
    assert len(message["vehicles"]) == MAX_VEHICLES and message["refused"] == 2 * MAX_VEHICLES
    clock.now += STALE_S + 1                              # all stale now: a newcomer takes the oldest place
    fleet.receive("quadsitl/new/state", _state("new"))
    assert "new" in fleet.message({})["vehicles"] and len(fleet.message({})["vehicles"]) == MAX_VEHICLES


def test_oversized_samples_ids_and_rotor_lists_are_refused():
    big = _state("1", padding="x" * (5 << 20))            # a 5 MiB field
    with pytest.raises(samples.Malformed, match="bytes, more than"):
        samples.parse("quadsitl/1/state", big)
    with pytest.raises(samples.Malformed, match="vehicle id longer"):
        samples.parse(f"quadsitl/{'7' * 100}/state", _state("7" * 100))
    motors = json.dumps({"schema_version": 1, "vehicle_id": "1", "t_us": 0, "rotor_radps": [1.0] * 100,
                         "volts_v": [1.0] * 4}).encode()
    with pytest.raises(samples.Malformed, match="rotor_radps"):
        samples.parse("quadsitl/1/motors", motors)
    fleet = Fleet()
    fleet.receive("quadsitl/1/state", big)
    message = fleet.message({})
    assert not message["vehicles"] and message["malformed"] == 1 and len(message["malformed_last"]) < 300


def test_only_trusted_vehicles_are_shown():
    fleet = Fleet(trusted=frozenset({"1", "2"}))
    for vid in ("1", "2", "7"):                           # a peer spoofing vehicle 7
        fleet.receive(f"quadsitl/{vid}/state", _state(vid))
    message = fleet.message({})
    assert sorted(message["vehicles"]) == ["1", "2"] and message["refused"] == 1


@pytest.fixture
def view(monkeypatch):
    monkeypatch.setattr(server, "HEADER_TIMEOUT_S", 0.5)   # the timer reads it per connection
    stop = threading.Event()
    s = ViewServer(("127.0.0.1", 0), Fleet(), 20.0, stop)
    thread = threading.Thread(target=s.serve_forever, daemon=True)
    thread.start()
    yield s
    stop.set()
    s.shutdown()
    s.server_close()


def _get(port: int, path: str = "/static/index.html") -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
        c.sendall(f"GET {path} HTTP/1.0\r\n\r\n".encode())
        out = b""
        while chunk := c.recv(65536):
            out += chunk
        return out


def test_connections_bounded_and_half_open_ones_cut_after_the_header_timeout(view):
    port = view.server_address[1]
    idle = [socket.create_connection(("127.0.0.1", port), timeout=10) for _ in range(server.MAX_CONNECTIONS)]
    try:
        deadline = time.monotonic() + 5
        while view.refused == 0 and time.monotonic() < deadline:     # every slot taken: one more is refused
            extra = _get(port)
        assert extra.startswith(b"HTTP/1.0 503"), extra[:40]
        start = time.monotonic()
        idle[0].settimeout(server.HEADER_TIMEOUT_S + 5)
        assert idle[0].recv(100) == b""                              # cut by the server, no request came
        assert time.monotonic() - start <= server.HEADER_TIMEOUT_S + 1
    finally:
        for c in idle:
            c.close()
    deadline = time.monotonic() + 5
    while not (page := _get(port)).startswith(b"HTTP/1.0 200") and time.monotonic() < deadline:
        time.sleep(0.05)                                             # slots come back as the threads end
    assert page.startswith(b"HTTP/1.0 200")


def test_a_slow_drip_of_header_bytes_is_cut_too(view):
    with socket.create_connection(("127.0.0.1", view.server_address[1]), timeout=10) as c:
        start = time.monotonic()
        cut = False
        while time.monotonic() - start < server.HEADER_TIMEOUT_S + 3:
            try:
                c.sendall(b"G")
            except OSError:
                cut = True
                break
            time.sleep(0.5)
        assert cut or c.recv(10) == b""
        assert time.monotonic() - start <= server.HEADER_TIMEOUT_S + 2


def _first_bytes(conn, n: int) -> bytes:
    """The first n bytes the server sends (fewer if it closes first): a stream may give them in parts."""
    data = b""
    while len(data) < n:
        chunk = conn.recv(n - len(data))
        if not chunk:
            break
        data += chunk
    return data


def test_two_hundred_pages_at_once_are_all_answered_at_once(view):
    port = view.server_address[1]
    conns = []
    try:
        start = time.monotonic()
        for _ in range(200):
            conns.append(socket.create_connection(("127.0.0.1", port), timeout=5))
            conns[-1].sendall(b"GET /events HTTP/1.0\r\n\r\n")
        status = [_first_bytes(c, 12) for c in conns]   # served (an SSE stream) or refused at once
        assert time.monotonic() - start < 3.0
        assert sum(s.startswith(b"HTTP/1.0 200") for s in status) == server.MAX_CONNECTIONS
        assert sum(s.startswith(b"HTTP/1.0 503") for s in status) == 200 - server.MAX_CONNECTIONS
    finally:
        for c in conns:
            c.close()
