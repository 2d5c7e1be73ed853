"""What the live view (`python -m sitl.view`) costs the lock-step loop, with bench/zenoh_cost.py's
method (bench/lockstep.py's driver and interleaved slices).

Four SITLs run at once, their lock-step processes pinned to CPU 0, the driver pinned to CPU 1:
Zenoh off; Zenoh on with nobody listening; Zenoh on with a view attached (subscribed to every
vehicle's state, motors, wind and reference) and no page open; the same with a page open in a
headless Chromium (tests/support/chromium.py; without one on PATH, a plain reader of the page's
event stream, and the line says so). The views, the page and the SITLs' publishers are left to
the scheduler. Printed per kind: exchanges per second and their ratio to Zenoh on with nobody
listening (the view is one more subscriber: the question is what it adds), and the messages the
page received.

    python bench/view_cost.py [--seconds S] [--rounds R]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
import urllib.request

import lockstep
from lockstep import ROOT, free_tcp_port

sys.path.insert(0, os.path.join(ROOT, "tests"))
from support.chromium import BROWSER, Chromium  # noqa: E402  (the tests' DevTools client)

SITL_CPU, DRIVER_CPU = 0, 1
KINDS = ("zenoh off", "zenoh on, nobody listening", "view attached, no page", "view attached, a page open")


def start_view(endpoint: str, procs: list) -> str:
    """`python -m sitl.view` connected to endpoint, once it shows the vehicle; returns its URL."""
    view = subprocess.Popen([sys.executable, "-m", "sitl.view", "--port", "0", "--zenoh-connect", endpoint],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    procs.append(view)
    url = view.stdout.readline().split("serving ")[1].strip()
    with urllib.request.urlopen(f"{url}events", timeout=10) as events:
        for line in events:
            if line.startswith(b"data: ") and json.loads(line.removeprefix(b"data: "))["vehicles"]:
                break
    return url


class EventReader:
    """The page's event stream read by a thread of this process, where no Chromium is at hand."""

    def __init__(self, url: str):
        self.messages = 0
        self._events = urllib.request.urlopen(f"{url}events", timeout=10)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self._events:
            self.messages += line.startswith(b"data: ")

    def close(self) -> None:
        self._events.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="length of one slice of one kind")
    ap.add_argument("--rounds", type=int, default=20, help="rounds, each one slice of every kind in turn")
    args = ap.parse_args()
    lockstep.pin(DRIVER_CPU)
    procs: list = []
    page = None
    try:
        servers, endpoints = {}, {}
        for kind in KINDS:
            endpoints[kind] = f"tcp/127.0.0.1:{free_tcp_port()}"
            servers[kind] = lockstep.start_sitl(["--zenoh-listen", endpoints[kind]] if kind != "zenoh off" else [],
                                                SITL_CPU, procs, zenoh=kind != "zenoh off")
        start_view(endpoints[KINDS[2]], procs)
        url = start_view(endpoints[KINDS[3]], procs)
        page = Chromium(url) if BROWSER else EventReader(url)
        res = lockstep.interleaved(servers, args.seconds, args.rounds)
        time.sleep(0.5)
        received = page.evaluate("window.quadsitlView.messages") if BROWSER else page.messages
    finally:
        if page is not None:
            page.close()
        lockstep.stop_all(procs)
    print(f"Live view cost: SITLs' lock-step processes on CPU {SITL_CPU}, the driver on CPU {DRIVER_CPU} of "
          f"{os.cpu_count()}, publishers, views and the page unpinned; {args.rounds} rounds of one "
          f"{args.seconds:g} s slice per kind, in turn; the page: "
          f"{'headless Chromium' if BROWSER else 'an event-stream reader (no chromium on PATH)'}")
    base = res[KINDS[1]]
    for kind, r in res.items():
        print(f"  {kind:<28} {r.rate:7,.0f} exchanges/s  ratio to nobody listening {r.rate / base.rate:5.2f}   "
              f"SITL CPU {r.cpu_us:4.0f} us/exchange, its publisher {r.helper_cpu_us:3.0f} us")
    print(f"page: {received:,} messages received")
    return 0


if __name__ == "__main__":
    sys.exit(main())
