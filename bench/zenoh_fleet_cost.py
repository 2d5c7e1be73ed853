"""What a fleet's Zenoh telemetry costs the SITL's loop, per member and frame.

One process (this one) plays the fleet's loop: N members (vehicle.Simulation, default 100) step
in a world paced at --rate-hz (default 100 Hz, real time); after each member's step the loop
calls its telemetry's frame(), after every member the fleet's world(). Only those telemetry
calls are timed. Kinds, in turn in short slices so that a change of the machine's load falls on
all alike:
- null: NullFleetTelemetry (--no-zenoh): the loop's calls alone;
- zenoh, nobody subscribed: sitl.zenoh_telemetry.ZenohFleetTelemetry, one publisher process;
- fleet-state subscriber: a subscriber to <prefix>/fleet0/state;
- all-states subscriber: a subscriber to <prefix>/*/state (every member's own and the fleet's);
- ros2, nobody subscribed: the same fleet with ROS 2 on (`--ros2`, docs/ros2.md), every member a
  node of the publisher process;
- ros2, all-odom subscriber: a subscriber to every member's odometry on rmw_zenoh's keys.
The subscribers are bench/lockstep.py's counting subscriber, at idle priority. Printed per kind:
the telemetry's time per member and frame (mean over all frames; the CPU time of the loop's
thread, so that on a busy machine the other processes' time slices are not counted), that time
less null's, and as a share of the member's step (measured alike, a yardstick), world()'s
time per call (the member list it is given built inside), the
publisher process's CPU per member and frame, the samples received against those sent, and the
frames dropped at the pipe.

    python bench/zenoh_fleet_cost.py [--members N] [--rate-hz HZ] [--seconds S] [--rounds R]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import lockstep

from sitl.telemetry import NullFleetTelemetry
from sitl.zenoh_telemetry import ZenohFleetTelemetry
from vehicle import Params, Simulation, hover_voltage_v
from wire.fleet import fleet_key, grid_offsets_ne

PREFIX = "bench"
KINDS = {"null": (None, False), "zenoh, nobody subscribed": ("", False),
         "fleet-state subscriber": (fleet_key(PREFIX, 0, "state"), False),
         "all-states subscriber": (f"{PREFIX}/*/state", False),
         "ros2, nobody subscribed": ("", True), "ros2, all-odom subscriber": (f"0/{PREFIX}/*/odom/**", True)}
"""Each kind: (the subscriber's key, None for no Zenoh, '' for no subscriber; ROS 2 on)."""


class Kind:
    """One kind's fleet, its members and its subscriber, and what it measured."""

    def __init__(self, topic: str | None, members: int, ros2: bool = False):
        self.subscriber = None
        if topic is None:
            self.fleet = NullFleetTelemetry()
        else:
            endpoint = f"tcp/127.0.0.1:{lockstep.free_tcp_port()}"
            self.fleet = ZenohFleetTelemetry([f"--zenoh-listen={endpoint}"], PREFIX, 0,
                                             ros2_domain_id=0 if ros2 else None)
            if topic:
                self.subscriber = subprocess.Popen(
                    [sys.executable, os.path.join(os.path.dirname(__file__), "lockstep.py"), "--count", topic,
                     "--zenoh-connect", endpoint, "--priority", "idle"],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.sims = [Simulation(Params()) for _ in range(members)]
        self.ids = [str(i + 1) for i in range(members)]
        self.members = [self.fleet.member(vid, (north, east, 0.0))
                        for vid, (north, east) in zip(self.ids, grid_offsets_ne(members))]
        self.volts = (hover_voltage_v(Params().airframe) + 0.01,) * 4
        self.ticks = self.frames = 0
        self.telemetry_s = self.world_s = self.step_s = 0.0
        self.sent = 0
        """Samples sent after the subscriber's start: every member's state and the fleet's, each tick."""
        self.counting = False

    def tick(self) -> None:
        """Steps every member, then times (CPU time of this thread: a busy machine's preemptions
        left out) their frame() calls and the world() call."""
        stepping = time.thread_time()
        for sim in self.sims:
            sim.step(self.volts)
        start = time.thread_time()
        for sim, member in zip(self.sims, self.members):
            member.frame(sim)
        middle = time.thread_time()
        self.fleet.world(self.sims[0].t_us, [(vid, 0, False) for vid in self.ids])
        end = time.thread_time()
        if self.counting:
            self.step_s += start - stepping
            self.telemetry_s += end - start
            self.world_s += end - middle
            self.ticks += 1
            self.frames += len(self.sims)

    def publisher_cpu_s(self) -> float:
        publisher = getattr(self.fleet, "publisher", None)
        return lockstep.cpu_s(publisher.pid) if publisher is not None else 0.0

    def await_subscriber(self, period_s: float) -> None:
        """Ticks until the subscriber has a sample, then has it count afresh."""
        if self.subscriber is not None:
            import select
            deadline = time.monotonic() + 60
            while not select.select([self.subscriber.stdout], [], [], period_s)[0]:
                if time.monotonic() > deadline:
                    raise RuntimeError("the subscriber never got a sample")
                self.tick()
            self.subscriber.stdout.readline()
            time.sleep(0.5)
            self.subscriber.stdin.write("start\n")
            self.subscriber.stdin.flush()
        self.counting = True

    def close(self) -> int | None:
        """Closes the fleet; the subscriber's count."""
        self.fleet.close()
        if self.subscriber is None:
            return None
        return lockstep.subscriber_count(self.subscriber)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=100)
    ap.add_argument("--rate-hz", type=float, default=100.0, help="world ticks per second of wall time")
    ap.add_argument("--seconds", type=float, default=1.0, help="length of one slice of one kind")
    ap.add_argument("--rounds", type=int, default=10)
    args = ap.parse_args()
    period_s = 1.0 / args.rate_hz
    kinds = {name: Kind(topic, args.members, ros2) for name, (topic, ros2) in KINDS.items()}
    for kind in kinds.values():
        kind.await_subscriber(period_s)
    publisher_s = dict.fromkeys(kinds, 0.0)
    late = 0
    for _ in range(args.rounds):
        for name, kind in kinds.items():
            cpu0 = kind.publisher_cpu_s()
            next_s = time.perf_counter()
            end_s = next_s + args.seconds
            while next_s < end_s:
                kind.tick()
                next_s += period_s
                wait_s = next_s - time.perf_counter()
                if wait_s > 0:
                    time.sleep(wait_s)
                else:
                    late += 1
            time.sleep(0.1)   # the publisher's last burst of the slice
            publisher_s[name] += kind.publisher_cpu_s() - cpu0
    counts = {name: kind.close() for name, kind in kinds.items()}
    print(f"fleet telemetry cost: {args.members} members, world at {args.rate_hz:g} Hz, {args.rounds} rounds "
          f"of a {args.seconds:g} s slice per kind, in turn; {late} ticks late (the loop behind the wall clock); "
          f"{os.cpu_count()} CPUs")
    null = kinds["null"]
    for name, kind in kinds.items():
        dropped = getattr(kind.fleet, "publisher", None)
        received = ""
        if counts[name] is not None:
            per_tick = {"fleet-state subscriber": 1, "ros2, all-odom subscriber": args.members}.get(name, args.members + 1)
            received = f", samples received {counts[name]:,} of about {kind.ticks * per_tick:,} sent"
        print(f"  {name:<26} {kind.telemetry_s / kind.frames * 1e6:5.2f} us a member a frame, "
              f"{(kind.telemetry_s - null.telemetry_s * kind.frames / null.frames) / kind.frames * 1e6:+5.2f} on null's, "
              f"{kind.telemetry_s / kind.step_s:4.0%} of its step "
              f"(world() {kind.world_s / kind.ticks * 1e6:6.1f} us a call), publisher CPU "
              f"{publisher_s[name] / kind.frames * 1e6:5.1f} us a member a frame"
              f"{f', dropped {dropped.dropped:,} at the pipe' if dropped is not None else ''}{received}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
