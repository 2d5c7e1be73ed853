"""The swarm link's own CPU per member frame next to a bare Python UDP exchange of the same
datagrams, measured in one run (`python bench/swarm_link.py`).

Both drive N members that a stand-in process serves (this script with --serve: N UDP sockets,
each answering a HIL_ACTUATOR_CONTROLS of time t at once with a canned state bundle of
t + 10 ms, a HEARTBEAT with the bundle of t = 0; no physics, no barrier):
- link: gcs_scripts.swarm.link.SwarmLink.step, F frames (the encoding, sending, receiving,
  checking and decoding of the swarm client, without its controller);
- bare: the same N frames sent with socket.sendto and N replies taken with socket.recvfrom
  (select when none is waiting), nothing looked at: the floor of a Python client that makes one
  system call per datagram (the link batches them: gcs_scripts.swarm.datagrams).
Per N and round: each one's CPU (utime + stime of this process) per member frame, us, and its
voluntary context switches per member frame; the last line per N: link over bare, best rounds.
Rounds alternate the two so that a change of the machine's load falls on both.

    python bench/swarm_link.py [--members 100,1000] [--frames F] [--rounds R]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import select
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from gcs_scripts.swarm.link import RECEIVE_BUFFER_BYTES, SwarmLink  # noqa: E402
from udp_floor import loopback_sockets  # noqa: E402  (bench/ is this script's folder)
from wire import bundle as wire_bundle  # noqa: E402

DT_US = 10000
CONTROLS_ID = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS


def bundle(t_us: int) -> bytes:
    """A hovering member's bundle of t_us, as pymavlink packs it."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    active, actuator = wire_bundle.actuator_outputs((7.1, 7.2, 7.1, 7.2), (820.0, 821.0, 820.5, 821.5))
    t_ms = t_us // 1000
    msgs = [mav.local_position_ned_encode(t_ms, 0.5, -1.25, -1.2, 0.3, 0.01, -0.01),
            mav.attitude_quaternion_encode(t_ms, 0.99875, 0.04995, 2.5e-5, -1e-6, -0.0038, 0.004, -3.7e-4, [0.0] * 4),
            mav.actuator_output_status_encode(t_us, active, actuator),
            mav.hil_state_quaternion_encode(t_us, [0.99875, 0.04995, 2.5e-5, -1e-6], -0.0038, 0.004, -3.7e-4,
                                            473977420, 85455940, 489200, 30, 0, -1, 30, 30, 1, -2, -1001)]
    return b"".join(m.pack(mav) for m in msgs)


def serve(n: int, ticks: int) -> None:
    """The stand-in: prints its N ports as one JSON line, then answers until killed."""
    bundles = [bundle(k * DT_US) for k in range(ticks + 2)]
    socks = loopback_sockets(n)
    poller = select.epoll()
    by_fd = {}
    for s in socks:
        poller.register(s.fileno(), select.EPOLLIN)
        by_fd[s.fileno()] = s
    print(json.dumps([s.getsockname()[1] for s in socks]), flush=True)
    while True:
        for fd, _ in poller.poll():
            s = by_fd[fd]
            while True:
                try:
                    data, peer = s.recvfrom(65535)
                except BlockingIOError:
                    break
                msgid = int.from_bytes(data[7:10], "little") if len(data) >= 12 else -1
                if msgid == 0:
                    s.sendto(bundles[0], peer)
                elif msgid == CONTROLS_ID:
                    t_us = int.from_bytes(data[10:10 + min(8, data[1])], "little")
                    s.sendto(bundles[min(t_us // DT_US + 1, len(bundles) - 1)], peer)


def _meter():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime, r.ru_nvcsw


def fly_link(addresses, frames: int) -> tuple[float, float]:
    """(CPU s, voluntary switches) of `frames` SwarmLink.step calls."""
    n = len(addresses)
    with SwarmLink(addresses, timeout_s=2.0) as link:
        link.connect()
        controls = np.full((4, n), 0.5, dtype=np.float32)
        cpu0, sw0 = _meter()
        for _ in range(frames):
            link.step(controls, DT_US)
        cpu1, sw1 = _meter()
        if link.resent:
            print(f"  link: {link.resent} datagrams sent again", file=sys.stderr)
    return cpu1 - cpu0, sw1 - sw0


def fly_bare(addresses, frames: int) -> tuple[float, float]:
    """(CPU s, voluntary switches) of `frames` rounds of N sendto and N recvfrom."""
    n = len(addresses)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.hil_actuator_controls_encode(0, [0.5] * 4 + [0.0] * 12, 0, 0).pack(mav)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        cpu0, sw0 = _meter()
        for _ in range(frames):
            for address in addresses:
                sock.sendto(frame, address)
            got = 0
            while got < n:
                try:
                    sock.recvfrom(65535)
                    got += 1
                except BlockingIOError:
                    if not select.select([sock], [], [], 2.0)[0]:
                        raise TimeoutError(f"bare: {n - got} of {n} replies missing after 2 s") from None
        cpu1, sw1 = _meter()
    return cpu1 - cpu0, sw1 - sw0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--members", default="100,1000", help="the swarm sizes, comma-separated")
    p.add_argument("--frames", type=int, default=300, help="frames per flight (default 300; a third at N >= 1000)")
    p.add_argument("--rounds", type=int, default=3, help="flights of each kind per N, alternating")
    p.add_argument("--serve", type=int, help=argparse.SUPPRESS)
    p.add_argument("--ticks", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.serve:
        serve(args.serve, args.ticks)
        return 0
    print(f"{'N':>5} {'kind':>5} {'CPU us per member frame':>24} {'switches per member frame':>26}")
    for n in (int(x) for x in args.members.split(",")):
        frames = args.frames if n < 1000 else max(1, args.frames // 3)
        stand_in = subprocess.Popen([sys.executable, __file__, "--serve", str(n), "--ticks", str(frames + 2)],
                                    stdout=subprocess.PIPE, text=True)
        try:
            addresses = [("127.0.0.1", port) for port in json.loads(stand_in.stdout.readline())]
            best = {}
            for _ in range(args.rounds):
                for kind, fly in (("link", fly_link), ("bare", fly_bare)):
                    cpu_s, switches = fly(addresses, frames)
                    us = 1e6 * cpu_s / (n * frames)
                    best[kind] = min(best.get(kind, us), us)
                    print(f"{n:>5} {kind:>5} {us:>24.1f} {switches / (n * frames):>26.3f}")
            print(f"{n:>5} link / bare: {best['link'] / best['bare']:.2f} (best rounds: {best['link']:.1f} us, "
                  f"{best['bare']:.1f} us)")
        finally:
            stand_in.kill()
            stand_in.wait()
            stand_in.stdout.close()
    print("load average (1, 5, 15 min) at the end: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
