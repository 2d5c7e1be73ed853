"""Lock-step exchanges per second: our SITL next to the cheapest servers speaking the protocol.

One driver (this process, pymavlink) steps, in alternating rounds:
- ours: `python -m sitl --no-zenoh` (physics, full bundle, all bookkeeping);
- bare: a pymavlink server that answers each HIL_ACTUATOR_CONTROLS with the same four-message
  bundle (LOCAL_POSITION_NED, ATTITUDE_QUATERNION, ACTUATOR_OUTPUT_STATUS, HIL_STATE_QUATERNION)
  in one datagram, with constant contents: no physics, no bookkeeping;
- pair: the same server answering with HIL_STATE_QUATERNION alone (the scale figure);
- ours-nospin: our SITL with --spin-us 0.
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


def _start(kind: str, cpu: int, tmp: str):
    if kind.startswith("ours"):
        cmd = [sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--no-zenoh"]
        if kind == "ours-nospin":
            cmd += ["--spin-us", "0"]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True, preexec_fn=lambda: pin(cpu))
        line = proc.stdout.readline()
        return proc, int(line.split("udp:")[1].split()[0].rsplit(":", 1)[1])
    port_file = os.path.join(tmp, f"{kind}.port")
    if os.path.exists(port_file):
        os.remove(port_file)
    cmd = [sys.executable, os.path.abspath(__file__), "--serve", kind, "--port-file", port_file]
    proc = subprocess.Popen(cmd, cwd=ROOT, preexec_fn=lambda: pin(cpu))
    for _ in range(200):
        if os.path.exists(port_file) and open(port_file).read():
            return proc, int(open(port_file).read())
        time.sleep(0.05)
    proc.kill()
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
    kinds = ("ours", "bare", "pair", "ours-nospin")
    totals = {k: [0, 0.0, 0.0] for k in kinds}
    rates: dict[str, list[float]] = {k: [] for k in kinds}
    procs = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            drivers, pids = {}, {}
            for kind in kinds:
                proc, port = _start(kind, server_cpu, tmp)
                procs.append(proc)
                pids[kind] = proc.pid
                drivers[kind] = Driver(port)
                for _ in range(200):   # warm-up
                    drivers[kind].exchange()
            for _ in range(args.rounds):
                for kind in kinds:
                    cpu0 = cpu_s(pids[kind])
                    n, el = drivers[kind].run(args.seconds)
                    totals[kind][0] += n
                    totals[kind][1] += el
                    totals[kind][2] += cpu_s(pids[kind]) - cpu0
                    rates[kind].append(n / el)
        finally:
            for proc in procs:
                proc.terminate()
                proc.wait(10)
                if proc.stdout:
                    proc.stdout.close()
    rate = {k: n / el for k, (n, el, _) in totals.items()}
    cpu_us = {k: c / n * 1e6 for k, (n, _, c) in totals.items()}
    ratios = [o / b for o, b in zip(rates["ours"], rates["bare"])]
    print(f"pinning: every server on CPU {server_cpu}, the driver on CPU {driver_cpu} of {os.cpu_count()} "
          f"(os.sched_setaffinity); {args.rounds} rounds of one {args.seconds:g} s slice per kind, in turn")
    print(f"our SITL (physics, full bundle):        {rate['ours']:8,.0f} exchanges/s  "
          f"({rate['ours'] * DT_US * 1e-6:5.1f}x real time at dt = 0.01 s)")
    print(f"our SITL with --spin-us 0 (no polling): {rate['ours-nospin']:8,.0f} exchanges/s  "
          f"(ratio {rate['ours-nospin'] / rate['bare']:.2f})")
    print(f"bare pymavlink server (same bundle):    {rate['bare']:8,.0f} exchanges/s")
    print(f"bare pair (controls <-> HIL_STATE_Q):   {rate['pair']:8,.0f} exchanges/s  "
          f"({rate['pair'] * DT_US * 1e-6:5.1f}x real time)")
    print(f"server CPU per exchange (user + system): ours {cpu_us['ours']:.0f} us, ours --spin-us 0 "
          f"{cpu_us['ours-nospin']:.0f} us, bare {cpu_us['bare']:.0f} us, pair {cpu_us['pair']:.0f} us")
    print(f"ratio ours / bare: {statistics.median(ratios):.2f} (median of the {len(ratios)} rounds, range "
          f"{min(ratios):.2f}-{max(ratios):.2f}; over all slices {rate['ours'] / rate['bare']:.2f}); target >= 0.8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
