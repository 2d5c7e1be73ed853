"""What Zenoh telemetry costs the lock-step loop, in detail, with bench/lockstep.py's method.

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
import sys

import lockstep

SITL_CPU, DRIVER_CPU = 0, 1
KINDS = {  # name: (Zenoh on, subscriber topic or None)
    "zenoh off": (False, None),
    "zenoh on, no subscriber": (True, None),
    "zenoh on, state subscriber": (True, "state"),
    "zenoh on, all-topics subscriber": (True, "*"),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="length of one slice of one kind")
    ap.add_argument("--rounds", type=int, default=20, help="rounds, each one slice of every kind in turn")
    ap.add_argument("--spin-us", help="passed to every SITL (default: the SITL's)")
    args = ap.parse_args()
    spin = ["--spin-us", args.spin_us] if args.spin_us is not None else []
    lockstep.pin(DRIVER_CPU)
    procs: list = []
    try:
        servers = {kind: lockstep.start_sitl(spin, SITL_CPU, procs, zenoh, topic, DRIVER_CPU)
                   for kind, (zenoh, topic) in KINDS.items()}
        res = lockstep.interleaved(servers, args.seconds, args.rounds)
    finally:
        lockstep.stop_all(procs)
    print(f"Zenoh telemetry cost: SITLs on CPU {SITL_CPU}, driver and subscribers on CPU {DRIVER_CPU} of "
          f"{os.cpu_count()}; {args.rounds} rounds of one {args.seconds:g} s slice per kind, in turn; "
          f"{' '.join(spin) or 'default --spin-us'}")
    off, cpu_off = res["zenoh off"][:2]
    for kind, (rate, cpu_us, _) in res.items():
        print(f"  {kind:<32} {rate:7,.0f} exchanges/s  ratio to off {rate / off:5.2f}   "
              f"SITL CPU {cpu_us:4.0f} us/exchange ({cpu_us - cpu_off:+4.0f}, {cpu_us / cpu_off - 1:+4.0%})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
