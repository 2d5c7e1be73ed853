"""Lock-step exchanges per second: our SITL next to the cheapest servers speaking the protocol.

One driver (this process, pymavlink) steps, in alternating rounds:
- ours: `python -m sitl --no-zenoh` (physics, full bundle, all bookkeeping);
- bare: a pymavlink server that answers each HIL_ACTUATOR_CONTROLS with the same four-message
  bundle (LOCAL_POSITION_NED, ATTITUDE_QUATERNION, ACTUATOR_OUTPUT_STATUS, HIL_STATE_QUATERNION)
  in one datagram, with constant contents: no physics, no bookkeeping;
- pair: the same server answering with HIL_STATE_QUATERNION alone (the scale figure);
- ours-nospin: our SITL with --spin-us 0;
- ours-zenoh: our SITL with Zenoh on, publishing every frame to a subscriber of its state
  (`python -m sitl.watch --json`, pinned with the driver).
An exchange is one HIL_ACTUATOR_CONTROLS out and its bundle back, parsed. All servers run at once,
each pinned to CPU 0, the driver pinned to CPU 1 (os.sched_setaffinity), identically for every
kind; the driver steps them in turn in short slices, so that a change of the machine's load falls
on all kinds alike. Rates are total exchanges over total time per kind.

    python bench/lockstep.py [--seconds S] [--rounds R]
"""
from __future__ import annotations

import argparse
import os
import select
import socket
import statistics
import subprocess
import sys
import threading
import time

from pymavlink.dialects.v20 import common as mavlink2

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DT_US = 10_000


def pin(cpu: int) -> None:
    ncpu = os.cpu_count() or 1
    os.sched_setaffinity(0, {cpu % ncpu})


def bare_server(port_file: str, full: bool) -> None:
    """The bare server: parse, answer the same bundle with time_usec + dt, nothing else."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    with open(port_file, "w") as f:
        f.write(str(sock.getsockname()[1]))
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink2.MAVLink(None)
    q = [0.7071067811865476, 0.0, 0.0, 0.7071067811865476]
    while True:
        data, addr = sock.recvfrom(65535)
        for m in parser.parse_buffer(data) or []:
            if m.id != mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                continue
            t = m.time_usec + DT_US
            ms = t // 1000
            msgs = [mavlink2.MAVLink_hil_state_quaternion_message(t, q, 0.0, 0.0, 0.0, 473977420, 85455940, 489000,
                                                                  0, 0, 0, 0, 0, 0, 0, -1000)]
            if full:
                msgs = [mavlink2.MAVLink_local_position_ned_message(ms, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0),
                        mavlink2.MAVLink_attitude_quaternion_message(ms, *q, 0.0, 0.0, 0.0, [0.0] * 4),
                        mavlink2.MAVLink_actuator_output_status_message(t, 0xFF, [2.14] * 4 + [620.6] * 4 + [0.0] * 24),
                        *msgs]
            out = b""
            for msg in msgs:
                out += msg.pack(mav)
                mav.seq = (mav.seq + 1) & 0xFF
            sock.sendto(out, addr)


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc/PID/stat)."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start(argv: list[str], cpu: int) -> subprocess.Popen:
    """`python ARGV` pinned to `cpu`, stdout piped."""
    return subprocess.Popen([sys.executable, *argv], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                            preexec_fn=lambda: pin(cpu))


def start_sitl(options: list[str], cpu: int, procs: list, zenoh: bool = False, topic: str | None = None,
               watch_cpu: int = 1) -> tuple[int, int]:
    """Our SITL with `options`, Zenoh off or on (on a free loopback port), and for a Zenoh `topic`
    a `sitl.watch` subscriber to it that has seen a sample, added to `procs`: (SITL pid, UDP port)."""
    zenoh = ["--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"] if zenoh or topic else ["--no-zenoh"]
    sitl = start(["-m", "sitl", "--listen", "udp:127.0.0.1:0", *zenoh, *options], cpu)
    procs.append(sitl)
    port = int(sitl.stdout.readline().split("udp:")[1].split()[0].rsplit(":", 1)[1])
    if topic:
        watcher = start(["-m", "sitl.watch", "--zenoh-connect", zenoh[1], "--json", "--topic", topic], watch_cpu)
        procs.append(watcher)
        _await_subscriber(port, watcher)
    return sitl.pid, port


def _await_subscriber(sitl_port: int, watcher: subprocess.Popen, timeout_s: float = 30.0) -> None:
    """Resets the SITL (back to t_0, where a Driver starts) until the subscriber printed a sample;
    then drains the subscriber's output for good."""
    seen = threading.Event()

    def drain() -> None:
        for _ in watcher.stdout:
            seen.set()
    threading.Thread(target=drain, daemon=True).start()
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    reset = mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + timeout_s
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        while not seen.wait(0.2):
            if time.monotonic() > deadline:
                raise RuntimeError("the subscriber never saw the SITL")
            sock.sendto(reset.pack(mav), ("127.0.0.1", sitl_port))


def start_bare(kind: str, cpu: int, procs: list, tmp: str) -> tuple[int, int]:
    """The bare server of `kind` ('bare' or 'pair') added to `procs`: (pid, UDP port)."""
    port_file = os.path.join(tmp, f"{kind}.port")
    proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--serve", kind, "--port-file", port_file],
                            cwd=ROOT, preexec_fn=lambda: pin(cpu))
    procs.append(proc)
    for _ in range(200):
        if os.path.exists(port_file) and open(port_file).read():
            return proc.pid, int(open(port_file).read())
        time.sleep(0.05)
    raise RuntimeError(f"{kind} server did not start")


class Driver:
    """A lock-step driver of one server: sends HIL_ACTUATOR_CONTROLS(t_k), waits for the bundle
    of t_(k+1), parses it, repeats."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)
        self.controls = [0.127] * 4 + [0.0] * 12
        self.t_us = 0   # every server starts at t_0 = 0

    def exchange(self) -> None:
        t = self.t_us
        self.sock.sendto(mavlink2.MAVLink_hil_actuator_controls_message(t, self.controls, 1, 1).pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        while True:
            ready, _, _ = select.select([self.sock], [], [], 5.0)
            if not ready:
                raise RuntimeError("server stopped answering")
            for m in self.parser.parse_buffer(self.sock.recvfrom(65535)[0]) or []:
                if m.id == mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION and m.time_usec == t + DT_US:
                    self.t_us = m.time_usec
                    return

    def run(self, seconds: float) -> tuple[int, float]:
        """(exchanges, elapsed seconds) of a slice of about `seconds`."""
        n = 0
        start = time.perf_counter()
        end = start + seconds
        while True:
            self.exchange()
            n += 1
            if n % 50 == 0 and time.perf_counter() >= end:
                return n, time.perf_counter() - start

    def close(self) -> None:
        self.sock.close()


def interleaved(servers: dict[str, tuple[int, int]], seconds: float, rounds: int) -> dict[str, tuple]:
    """Steps every server {kind: (pid, port)} in turn, `rounds` times a slice of `seconds`, after a
    warm-up. Returns {kind: (exchanges/s over all slices, server CPU us per exchange, [rate of
    each round])}."""
    drivers = {kind: Driver(port) for kind, (_, port) in servers.items()}
    totals = {kind: [0, 0.0, 0.0, []] for kind in servers}
    try:
        for driver in drivers.values():
            for _ in range(200):
                driver.exchange()
        for _ in range(rounds):
            for kind, driver in drivers.items():
                cpu0 = cpu_s(servers[kind][0])
                n, el = driver.run(seconds)
                t = totals[kind]
                t[0] += n
                t[1] += el
                t[2] += cpu_s(servers[kind][0]) - cpu0
                t[3].append(n / el)
    finally:
        for driver in drivers.values():
            driver.close()
    return {kind: (n / el, c / n * 1e6, r) for kind, (n, el, c, r) in totals.items()}


def stop_all(procs: list) -> None:
    for proc in procs:
        proc.kill()
        proc.wait()
        if proc.stdout:
            proc.stdout.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="length of one slice of one kind")
    ap.add_argument("--rounds", type=int, default=20, help="rounds, each one slice of every kind in turn")
    ap.add_argument("--serve", choices=("bare", "pair"), help=argparse.SUPPRESS)
    ap.add_argument("--port-file", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve:
        bare_server(args.port_file, full=args.serve == "bare")
        return 0
    import tempfile
    server_cpu, driver_cpu = 0, 1
    pin(driver_cpu)
    procs: list = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            servers = {"ours": start_sitl([], server_cpu, procs),
                       "bare": start_bare("bare", server_cpu, procs, tmp),
                       "pair": start_bare("pair", server_cpu, procs, tmp),
                       "ours-nospin": start_sitl(["--spin-us", "0"], server_cpu, procs),
                       "ours-zenoh": start_sitl([], server_cpu, procs, topic="state", watch_cpu=driver_cpu)}
            res = interleaved(servers, args.seconds, args.rounds)
        finally:
            stop_all(procs)
    rate = {k: r[0] for k, r in res.items()}
    cpu_us = {k: r[1] for k, r in res.items()}
    ratios = [o / b for o, b in zip(res["ours"][2], res["bare"][2])]
    zenoh_ratios = [z / o for z, o in zip(res["ours-zenoh"][2], res["ours"][2])]
    print(f"pinning: every server on CPU {server_cpu}, the driver on CPU {driver_cpu} of {os.cpu_count()} "
          f"(os.sched_setaffinity); {args.rounds} rounds of one {args.seconds:g} s slice per kind, in turn")
    print(f"our SITL (physics, full bundle):        {rate['ours']:8,.0f} exchanges/s  "
          f"({rate['ours'] * DT_US * 1e-6:5.1f}x real time at dt = 0.01 s)")
    print(f"our SITL with --spin-us 0 (no polling): {rate['ours-nospin']:8,.0f} exchanges/s  "
          f"(ratio {rate['ours-nospin'] / rate['bare']:.2f})")
    print(f"bare pymavlink server (same bundle):    {rate['bare']:8,.0f} exchanges/s")
    print(f"bare pair (controls <-> HIL_STATE_Q):   {rate['pair']:8,.0f} exchanges/s  "
          f"({rate['pair'] * DT_US * 1e-6:5.1f}x real time)")
    print(f"our SITL, Zenoh publishing every frame to a state subscriber: {rate['ours-zenoh']:8,.0f} exchanges/s")
    print(f"server CPU per exchange (user + system): ours {cpu_us['ours']:.0f} us, ours --spin-us 0 "
          f"{cpu_us['ours-nospin']:.0f} us, ours with Zenoh {cpu_us['ours-zenoh']:.0f} us, "
          f"bare {cpu_us['bare']:.0f} us, pair {cpu_us['pair']:.0f} us")
    print(f"ratio ours / bare: {statistics.median(ratios):.2f} (median of the {len(ratios)} rounds, range "
          f"{min(ratios):.2f}-{max(ratios):.2f}; over all slices {rate['ours'] / rate['bare']:.2f}); target >= 0.8")
    print(f"ratio Zenoh on / off: {statistics.median(zenoh_ratios):.2f} (median of the rounds; over all slices "
          f"{rate['ours-zenoh'] / rate['ours']:.2f}); target >= 0.9")
    return 0


if __name__ == "__main__":
    sys.exit(main())
