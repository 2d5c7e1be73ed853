"""ArduPilot JSON backend: exchanges per second of our SITL next to a bare responder.

One driver (this process, a fake ArduPilot) steps, in alternating rounds:
- ours: `python -m sitl --ardupilot --no-zenoh` (lock-step rule, physics at 1200 Hz, the answer);
- bare: a UDP responder that parses each servo packet and answers the same JSON text (the same
  template, constant state, the timestamp of the frame count) without physics or bookkeeping.
An exchange is one 40-byte servo packet out (frame_count + 1, hover PWM) and its answer back,
parsed with json.loads. As bench/lockstep.py: both servers pinned to CPU 0, the driver to CPU 1
(os.sched_setaffinity), short slices in turn so that a change of load falls on both alike.

    python bench/ardupilot.py [--seconds S] [--rounds R]
"""
from __future__ import annotations

import argparse
import json
import os
import select
import socket
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.lockstep import pin, stop_all  # noqa: E402
from sitl.profiles.ardupilot import answer, packets  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RATE_HZ = 1200
HOVER_PWM = [1127] * 4


def bare_server(port_file: str) -> None:
    """Parse, answer the template with a constant state at the packet's time, nothing else."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    with open(port_file, "w") as f:
        f.write(str(sock.getsockname()[1]))
    h = 0.7071067811865476
    state = (0.0, 0.0, 0.0, 0.0, 0.0, -9.81, 0.0, 0.0, 0.00046, 0.0, 0.0, 0.0, h, 0.0, 0.0, h)
    while True:
        data, addr = sock.recvfrom(65535)
        try:
            pkt = packets.parse(data)
        except packets.BadPacket:
            continue
        sock.sendto(answer.encode(((pkt.frame_count + 1) / pkt.frame_rate_hz, *state)), addr)


def start(kind: str, cpu: int, procs: list, tmp: str) -> tuple[int, int]:
    """(pid, port) of the server of `kind`, pinned to `cpu`."""
    if kind == "ours":
        proc = subprocess.Popen([sys.executable, "-m", "sitl", "--ardupilot", "--ardupilot-port", "0", "--listen",
                                 "udp:127.0.0.1:0", "--no-zenoh"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
        procs.append(proc)
        port = int(proc.stdout.readline().split("udp:")[1].split(",")[0].rsplit(":", 1)[1])
        os.sched_setaffinity(proc.pid, {cpu % (os.cpu_count() or 1)})
        return proc.pid, port
    port_file = os.path.join(tmp, "bare.port")
    proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--serve", "--port-file", port_file],
                            cwd=ROOT, preexec_fn=lambda: pin(cpu))
    procs.append(proc)
    for _ in range(200):
        if os.path.exists(port_file) and open(port_file).read():
            return proc.pid, int(open(port_file).read())
        time.sleep(0.05)
    raise RuntimeError("bare server did not start")


class Driver:
    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", port)
        self.frame_count = 0

    def exchange(self) -> None:
        self.sock.sendto(packets.pack(RATE_HZ, self.frame_count, HOVER_PWM), self.addr)
        if not select.select([self.sock], [], [], 5.0)[0]:
            raise RuntimeError("server stopped answering")
        json.loads(self.sock.recv(65535))
        self.frame_count += 1

    def run(self, seconds: float) -> tuple[int, float]:
        n, start = 0, time.perf_counter()
        while True:
            self.exchange()
            n += 1
            if n % 50 == 0 and time.perf_counter() >= start + seconds:
                return n, time.perf_counter() - start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="length of one slice of one kind")
    ap.add_argument("--rounds", type=int, default=20, help="rounds, each one slice of every kind in turn")
    ap.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--port-file", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve:
        bare_server(args.port_file)
        return 0
    import tempfile
    pin(1)
    procs: list = []
    rounds = {"ours": [], "bare": []}
    with tempfile.TemporaryDirectory() as tmp:
        try:
            drivers = {kind: Driver(start(kind, 0, procs, tmp)[1]) for kind in rounds}
            for d in drivers.values():
                for _ in range(500):
                    d.exchange()
            for _ in range(args.rounds):
                for kind, d in drivers.items():
                    n, el = d.run(args.seconds)
                    rounds[kind].append(n / el)
        finally:
            stop_all(procs)
    ours, bare = (statistics.mean(rounds[k]) for k in ("ours", "bare"))
    ratios = [o / b for o, b in zip(rounds["ours"], rounds["bare"])]
    print(f"pinning: both servers on CPU 0, the driver on CPU 1 of {os.cpu_count()}; {args.rounds} rounds of one "
          f"{args.seconds:g} s slice per kind, in turn")
    print(f"our SITL (ArduPilot profile, 1200 Hz): {ours:8,.0f} exchanges/s  ({ours / RATE_HZ:5.1f}x real time)")
    print(f"bare responder (same JSON text):       {bare:8,.0f} exchanges/s")
    print(f"ratio ours / bare: {statistics.median(ratios):.2f} (median of the {len(ratios)} rounds, range "
          f"{min(ratios):.2f}-{max(ratios):.2f}); target >= 0.8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
