"""The floor of a fleet served from Python: N UDP sockets, one datagram each way per member and
frame, and nothing else (no MAVLink, no physics), measured in one run (`python bench/udp_floor.py`).

An echo process binds N loopback sockets (as `python -m sitl --fleet` binds one per member) and,
from one epoll loop, answers every datagram with a reply of the state bundle's size; a client
(this process) sends each member's command from one socket and waits for the N replies, frame
after frame (as the swarm client does). Per N: the real-time factor at 100 Hz frames and the CPU
per member frame of each side (utime + stime from /proc). A fleet cannot go faster than this on
the machine: its work per member frame (decoding, the lock-step rule, the step, the bundle) comes
on top of these system calls.

    python bench/udp_floor.py [--members 10,100,1000] [--frames F]
"""
from __future__ import annotations

import argparse
import os
import select
import socket
import time

COMMAND_BYTES = 65
"""A HIL_ACTUATOR_CONTROLS frame of four controls (trailing zeros cut)."""
BUNDLE_BYTES = 330
"""The four-message state bundle's datagram, about."""
FRAME_S = 0.01


def cpu_s(pid: int) -> float:
    """utime + stime of a process, s."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def loopback_sockets(n: int) -> list[socket.socket]:
    """n non-blocking UDP sockets on free loopback ports (the members' endpoints of a stand-in)."""
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
    return socks


def echo(n: int, ports_fd: int) -> None:
    """Bind n sockets, write their ports to ports_fd, answer every datagram until killed."""
    socks = loopback_sockets(n)
    os.write(ports_fd, (",".join(str(s.getsockname()[1]) for s in socks) + "\n").encode())
    by_fd = {s.fileno(): s for s in socks}
    poll = select.epoll()
    for s in socks:
        poll.register(s.fileno(), select.EPOLLIN)
    reply = bytes(BUNDLE_BYTES)
    while True:
        for fd, _ in poll.poll(1.0):
            s = by_fd[fd]
            data, addr = s.recvfrom(2048)
            s.sendto(reply, addr)


def flight(n: int, frames: int) -> tuple[float, float, float]:
    """(real-time factor, client CPU us, echo CPU us per member frame) of one flight."""
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read_fd)
        try:
            echo(n, write_fd)
        finally:
            os._exit(0)
    os.close(write_fd)
    with os.fdopen(read_fd) as f:
        ports = [int(p) for p in f.readline().split(",")]
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    client.settimeout(10.0)
    addrs = [("127.0.0.1", p) for p in ports]
    command = bytes(COMMAND_BYTES)
    try:
        warm = max(2, frames // 10)
        for k in range(frames):
            if k == warm:
                t0, own0, echo0 = time.perf_counter(), time.process_time(), cpu_s(pid)
            for addr in addrs:
                client.sendto(command, addr)
            for _ in addrs:
                client.recv(2048)
        wall = time.perf_counter() - t0
        own, other = time.process_time() - own0, cpu_s(pid) - echo0
    finally:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
        client.close()
    member_frames = n * (frames - warm)
    return FRAME_S * (frames - warm) / wall, own / member_frames * 1e6, other / member_frames * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members", default="10,100,1000")
    p.add_argument("--frames", type=int, default=0, help="frames a flight (default: 200000 member frames / N)")
    args = p.parse_args()
    print(f"{'N':>5} {'real time':>10} {'client us':>10} {'echo us':>8}   (CPU per member frame)")
    for n in (int(x) for x in args.members.split(",")):
        rtf, client_us, echo_us = flight(n, args.frames or max(20, 200000 // n))
        print(f"{n:5d} {rtf:9.2f}x {client_us:10.1f} {echo_us:8.1f}")
    print(f"load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
