"""What Zenoh telemetry costs the lock-step loop (issue 4), with bench/lockstep.py's method.

Four SITLs (`python -m sitl`) run at once, each pinned to CPU 0: with --no-zenoh; with Zenoh on
and nobody listening; with a subscriber to the state (`python -m sitl.watch --json`); with a
subscriber to every topic (`--topic '*'`). The subscribers and the driver (bench/lockstep.py's
Driver, pymavlink) are pinned to CPU 1. The driver steps the SITLs in turn in short slices, so
that a change of the machine's load falls on all alike. Printed per kind: exchanges per second
and their ratio to Zenoh off (target >= 0.9), and the SITL process's CPU time per exchange (all
its threads, Zenoh's included; with the SITL's default --spin-us it includes the polling after
each datagram, --spin-us 0 leaves only the work).

    python bench/zenoh_cost.py [--seconds S] [--rounds R] [--spin-us US]
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
import time

from pymavlink.dialects.v20 import common as mavlink2

import lockstep

SITL_CPU, DRIVER_CPU = 0, 1
START_TIMEOUT_S = 30.0
WARMUP_EXCHANGES = 200
KINDS = {  # name: (SITL options, subscriber topic or None)
    "zenoh off": (["--no-zenoh"], None),
    "zenoh on, no subscriber": ([], None),
    "zenoh on, state subscriber": ([], "state"),
    "zenoh on, all-topics subscriber": ([], "*"),
}


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(argv: list[str], cpu: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *argv], cwd=lockstep.ROOT, stdout=subprocess.PIPE, text=True,
                            preexec_fn=lambda: lockstep.pin(cpu))


def start_sitl(options: list[str], topic: str | None, procs: list) -> tuple[int, int]:
    """A SITL of one kind, and its subscriber if any, in `procs`: (pid, MAVLink UDP port)."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    sitl = start(["-m", "sitl", "--listen", "udp:127.0.0.1:0", "--zenoh-listen", endpoint, *options], SITL_CPU)
    procs.append(sitl)
    port = int(sitl.stdout.readline().split("udp:")[1].split()[0].rsplit(":", 1)[1])
    if topic:
        watcher = start(["-m", "sitl.watch", "--zenoh-connect", endpoint, "--json", "--topic", topic], DRIVER_CPU)
        procs.append(watcher)
        await_subscriber(port, watcher)
    return sitl.pid, port


def await_subscriber(sitl_port: int, watcher: subprocess.Popen) -> None:
    """Resets the SITL (back to t_0, where the Driver starts) until the subscriber printed a
    sample; then drains the subscriber's output for good."""
    seen = threading.Event()

    def drain() -> None:
        for _ in watcher.stdout:
            seen.set()
    threading.Thread(target=drain, daemon=True).start()
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    reset = mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + START_TIMEOUT_S
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        while not seen.wait(0.2):
            if time.monotonic() > deadline:
                raise RuntimeError("the subscriber never saw the SITL")
            sock.sendto(reset.pack(mav), ("127.0.0.1", sitl_port))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="length of one slice of one kind")
    ap.add_argument("--rounds", type=int, default=20, help="rounds, each one slice of every kind in turn")
    ap.add_argument("--spin-us", help="passed to every SITL (default: the SITL's)")
    args = ap.parse_args()
    spin = ["--spin-us", args.spin_us] if args.spin_us is not None else []
    lockstep.pin(DRIVER_CPU)
    exchanges, elapsed, cpu = (dict.fromkeys(KINDS, 0.0) for _ in range(3))
    procs: list[subprocess.Popen] = []
    try:
        sitls = {kind: start_sitl(options + spin, topic, procs) for kind, (options, topic) in KINDS.items()}
        drivers = {kind: lockstep.Driver(port) for kind, (_, port) in sitls.items()}
        for driver in drivers.values():
            for _ in range(WARMUP_EXCHANGES):
                driver.exchange()
        for _ in range(args.rounds):
            for kind, driver in drivers.items():
                before = lockstep.cpu_s(sitls[kind][0])
                n, el = driver.run(args.seconds)
                cpu[kind] += lockstep.cpu_s(sitls[kind][0]) - before
                exchanges[kind] += n
                elapsed[kind] += el
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()
    print(f"Zenoh telemetry cost: SITLs on CPU {SITL_CPU}, driver and subscribers on CPU {DRIVER_CPU} of "
          f"{os.cpu_count()}; {args.rounds} rounds of one {args.seconds:g} s slice per kind, in turn; "
          f"{' '.join(spin) or 'default --spin-us'}")
    off = exchanges["zenoh off"] / elapsed["zenoh off"]
    cpu_off = cpu["zenoh off"] / exchanges["zenoh off"] * 1e6
    for kind in KINDS:
        rate, cpu_us = exchanges[kind] / elapsed[kind], cpu[kind] / exchanges[kind] * 1e6
        print(f"  {kind:<32} {rate:7,.0f} exchanges/s  ratio to off {rate / off:5.2f}   "
              f"SITL CPU {cpu_us:4.0f} us/exchange ({cpu_us - cpu_off:+4.0f}, {cpu_us / cpu_off - 1:+4.0%})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
