"""Hostile run: every MAVLink message type of the common dialect, with random field values and a
valid CRC, against each link of the SITL; then the amplification and flood figures.

Links fuzzed, each a real `python -m sitl` process on free loopback ports (--no-zenoh):
- udp: the plain lock-step link (--listen);
- px4: the PX4 TCP link (as a connected PX4) and its ground-station UDP link;
- ardupilot: the ground-station UDP link beside the JSON backend, and the JSON port itself
  (the MAVLink frames and random servo-like packets).
Field values: integers anywhere in their type's range (target_system mostly 0 or 1, so that the
messages are handled rather than dropped as foreign), floats among 0, +-1, +-3e38, +-inf, NaN and
random ones, random bytes in char arrays (so a payload field `id` takes any value). After every
PROBE_EVERY messages, and at the end, the SITL must answer a HEARTBEAT with its state bundle
within PROBE_TIMEOUT_S; at the end SIGTERM must end it with status 0, no traceback and no
"internal error" in its log.

    python bench/fuzz.py [--rounds R] [--seed S]

Prints, per link: messages sent, probes answered, the drop counters, and the process's verdict;
then the amplification of one datagram of PARAM_REQUEST_LIST frames and of HEARTBEAT frames
(answer bytes back / bytes in, and how long another peer waits meanwhile), a driver's step rate
alone and beside 31 observers asking every stream at 1 MHz, and the tlog size after a flood. Exit status 1 if any verdict fails.
"""
from __future__ import annotations

import argparse
import os
import random
import re
import select
import socket
import struct
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("MAVLINK20", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PROBE_EVERY = 200
PROBE_TIMEOUT_S = 2.0
_INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
               "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint32_t": (0, 2 ** 32 - 1), "int64_t": (-2 ** 63, 2 ** 63 - 1),
               "uint64_t": (0, 2 ** 64 - 1)}
_FLOATS = (0.0, 1.0, -1.0, 3e38, -3e38, float("inf"), float("-inf"), float("nan"))


def message_classes() -> list[type]:
    """Every message class of the common dialect, by id."""
    return [mavlink2.mavlink_map[i] for i in sorted(mavlink2.mavlink_map)]


def _value(rng: random.Random, name: str, kind: str):
    if kind == "char":
        raise AssertionError("char arrays are built whole")
    if kind in ("float", "double"):
        return rng.choice(_FLOATS) if rng.random() < 0.5 else rng.uniform(-1e6, 1e6)
    lo, hi = _INT_RANGES[kind]
    if name in ("target_system", "target_component") and rng.random() < 0.8:
        return rng.choice((0, 1))
    return rng.choice((lo, hi, 0, 1)) if rng.random() < 0.3 else rng.randint(lo, hi)


def random_message(cls: type, rng: random.Random):
    """An instance of cls with random field values its wire types can carry."""
    args = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes):
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if kind == "char":
            args.append(bytes(rng.randint(32, 126) for _ in range(rng.randint(0, max(1, n)))))
        elif n:
            args.append([_value(rng, name, kind) for _ in range(n)])
        else:
            args.append(_value(rng, name, kind))
    return cls(*args)


class Sitl:
    """`python -m sitl ARGS --no-zenoh --listen udp:127.0.0.1:0`, its log in a file; `ports` from
    its banner line (tcp:/udp: HOST:PORT, in order)."""

    def __init__(self, *args: str, tlog: str | None = None):
        self.log_path = tempfile.mktemp(prefix="fuzz_", suffix=".log")
        self._log = open(self.log_path, "w")
        cmd = [sys.executable, "-m", "sitl", *args, "--listen", "udp:127.0.0.1:0", "--no-zenoh", "--log-level", "info"]
        if tlog:
            cmd += ["--tlog", tlog]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=self._log, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], 30)
        line = self.proc.stdout.readline() if ready else ""
        self.ports = [int(p) for p in re.findall(r"(?:tcp|udp):[^\s,]*:(\d+)", line)]
        if not self.ports:
            raise RuntimeError(f"SITL did not start: {line!r}")
        self.gcs_port = self.ports[-1]

    def stop(self) -> tuple[int, str]:
        self.proc.terminate()
        try:
            rc = self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = "hung"
        self._log.close()
        with open(self.log_path) as f:
            text = f.read()
        os.unlink(self.log_path)
        return rc, text


class Peer:
    """A MAVLink 2 ground station on its own UDP socket."""

    def __init__(self, port: int):
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def send(self, msg) -> None:
        self.send_raw(msg.pack(self.mav))

    def drain(self, quiet_s: float = 0.05) -> int:
        """Bytes received until quiet_s of silence."""
        n = 0
        while select.select([self.sock], [], [], quiet_s)[0]:
            n += len(self.sock.recv(65535))
        return n

    def probe(self) -> bool:
        """A HEARTBEAT answered by a HIL_STATE_QUATERNION (a bundle) within PROBE_TIMEOUT_S."""
        self.drain(0.0)
        self.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        deadline = time.monotonic() + PROBE_TIMEOUT_S
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([self.sock], [], [], left)[0]:
                break
            for m in self.parser.parse_buffer(self.sock.recv(65535)) or []:
                if m.get_type() == "HIL_STATE_QUATERNION":
                    return True
        return False

    def drops(self) -> dict[str, int]:
        self.drain(0.0)
        self.send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_2, 0, 0, 0, 0, 0, 0, 0, 0))
        out, deadline = {}, time.monotonic() + PROBE_TIMEOUT_S
        while (left := deadline - time.monotonic()) > 0 and select.select([self.sock], [], [], min(left, 0.3))[0]:
            for m in self.parser.parse_buffer(self.sock.recv(65535)) or []:
                if m.get_type() == "STATUSTEXT" and m.text.startswith("DROP "):
                    _, reason, n = m.text.split()
                    out[reason] = int(n)
        out.pop("none", None)
        return out


def fuzz_link(name: str, sitl: Sitl, sinks, rng: random.Random, rounds: int) -> dict:
    """Every message type `rounds` times to each sink (a function of the packed frame)."""
    peer = Peer(sitl.gcs_port)
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    sent = probes = answered = unpackable = 0
    start = time.monotonic()
    for _ in range(rounds):
        for cls in message_classes():
            try:
                frame = random_message(cls, rng).pack(mav)
            except (struct.error, OverflowError, ValueError, TypeError):
                unpackable += 1
                continue
            for sink in sinks:
                sink(frame)
            sent += 1
            if sent % PROBE_EVERY == 0:
                peer.drain(0.0)
                probes += 1
                answered += peer.probe()
    probes += 1
    answered += peer.probe()
    drops = peer.drops()
    elapsed = time.monotonic() - start
    rc, log = sitl.stop()
    ok = rc == 0 and "Traceback" not in log and "internal error" not in log and answered == probes
    return {"link": name, "sent": sent, "skipped": unpackable, "probes": f"{answered}/{probes}", "seconds": elapsed,
            "drops": drops, "exit": rc, "tracebacks": log.count("Traceback"),
            "internal_errors": log.count("internal error"), "ok": ok}


SENDERS = 30
"""Source sockets the fuzzer takes turns with: each peer but the driver is read at most 50
datagrams a second (100 at once), and a fuzzer's messages must be handled, not dropped unread."""


class Senders:
    """SENDERS ground-station sockets towards one port, taking turns."""

    def __init__(self, port: int):
        self.peers = [Peer(port) for _ in range(SENDERS)]
        self.n = 0

    def send_raw(self, data: bytes) -> None:
        peer = self.peers[self.n % SENDERS]
        self.n += 1
        peer.send_raw(data)
        peer.drain(0.0)


def fuzz_udp(rng, rounds):
    sitl = Sitl()
    return fuzz_link("udp", sitl, [Senders(sitl.gcs_port).send_raw], rng, rounds)


def fuzz_px4(rng, rounds):
    sitl = Sitl("--px4", "--px4-port", "0", "--realtime", "4")
    px4 = socket.create_connection(("127.0.0.1", sitl.ports[0]), timeout=5)
    px4.setblocking(False)
    gcs = Senders(sitl.gcs_port)

    def to_px4(frame: bytes) -> None:
        try:
            px4.send(frame)
        except BlockingIOError:
            pass
        try:
            while px4.recv(1 << 20):   # read what the link sends, so that it never backs up
                pass
        except (BlockingIOError, InterruptedError):
            pass
    try:
        return fuzz_link("px4 (tcp + ground station)", sitl, [to_px4, gcs.send_raw], rng, rounds)
    finally:
        px4.close()


def fuzz_ardupilot(rng, rounds):
    sitl = Sitl("--ardupilot", "--ardupilot-port", "0")
    gcs = Senders(sitl.gcs_port)
    json_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    json_addr = ("127.0.0.1", sitl.ports[0])

    def to_json(frame: bytes) -> None:
        json_sock.sendto(frame, json_addr)
        json_sock.sendto(struct.pack("<HHI", 18458, rng.randint(0, 20000), rng.randint(0, 2 ** 32 - 1))
                         + bytes(rng.randint(0, 255) for _ in range(rng.choice((32, 64, 7)))), json_addr)
    try:
        return fuzz_link("ardupilot (json + ground station)", sitl, [to_json, gcs.send_raw], rng, rounds)
    finally:
        json_sock.close()


ANSWER_TYPES = {"param_request_list": {"PARAM_VALUE"},
                "heartbeat": {"LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ACTUATOR_OUTPUT_STATUS",
                              "HIL_STATE_QUATERNION"}}
"""What a PARAM_REQUEST_LIST (the parameters) or a HEARTBEAT (the state bundle) is answered with."""


def _answer_bytes(peer: Peer, window_s: float, types: set[str]) -> int:
    """Bytes of the messages of `types` that reach peer within window_s."""
    n, end = 0, time.monotonic() + window_s
    while (left := end - time.monotonic()) > 0 and select.select([peer.sock], [], [], left)[0]:
        for m in peer.parser.parse_buffer(peer.sock.recv(65535)) or []:
            if m.get_type() in types:
                n += len(m.get_msgbuf())
    return n


def amplification() -> dict:
    """For one datagram of PARAM_REQUEST_LIST frames, and one of HEARTBEATs, as large as the link
    takes (8 KiB) and as large as UDP allows (64 KiB), each from a fresh peer: (answer bytes back,
    their ratio to the bytes in, the time until another peer's HEARTBEAT is answered: the stall)."""
    sitl = Sitl()
    out = {}
    try:
        for name, msg in (("param_request_list", mavlink2.MAVLink_param_request_list_message(1, 1)),
                          ("heartbeat", mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))):
            for size in (8192, 65000):
                peer, other = Peer(sitl.gcs_port), Peer(sitl.gcs_port)
                frame = msg.pack(peer.mav)
                datagram = frame * (size // len(frame))
                start = time.monotonic()
                peer.send_raw(datagram)
                other.probe()
                stall_s = time.monotonic() - start
                back = _answer_bytes(peer, 0.5, ANSWER_TYPES[name])
                out[f"{name} x{size // len(frame)} ({len(datagram)} B)"] = (back, back / len(datagram), stall_s)
                peer.sock.close()
                other.sock.close()
    finally:
        sitl.stop()
    return out


def _chatter(ports: list[int], stop, rate_hz: float) -> None:
    """Every observer socket sends a HEARTBEAT at rate_hz until stop is set (a process)."""
    socks = [Peer(port) for port in ports]
    frame = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(socks[0].mav)
    start, n = time.monotonic(), 0
    while not stop.is_set():
        for peer in socks:
            peer.send_raw(frame)
            peer.drain(0.0)
        n += 1
        time.sleep(max(0.0, start + n / rate_hz - time.monotonic()))


STREAMS = (mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
           mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
           mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
           mavlink2.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)


def driver_rate(observers: int, seconds: float = 2.0, chatter_hz: float = 0.0) -> float:
    """Lock-step steps per second of one driver beside `observers` peers that ask for every stream
    message at 1 MHz (SET_MESSAGE_INTERVAL 1 us) or, with chatter_hz, send HEARTBEATs at that rate."""
    import multiprocessing
    sitl = Sitl()
    stop = multiprocessing.Event()
    try:
        if chatter_hz:   # a process of its own, so that it does not share this one's interpreter
            multiprocessing.Process(target=_chatter, args=([sitl.gcs_port] * observers, stop, chatter_hz),
                                    daemon=True).start()
        else:
            for peer in [Peer(sitl.gcs_port) for _ in range(observers)]:
                for msgid in STREAMS:
                    peer.send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                                    msgid, 1, 0, 0, 0, 0, 0))
        driver = Peer(sitl.gcs_port)
        driver.send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0))
        driver.drain(0.2)
        t_us, steps, end = 0, 0, time.monotonic() + seconds
        while time.monotonic() < end:
            answered = False
            while not answered and time.monotonic() < end:   # re-sent after 20 ms without an answer
                driver.send(mavlink2.MAVLink_hil_actuator_controls_message(t_us, [0.2] * 16, 0, 0))
                while not answered and select.select([driver.sock], [], [], 0.02)[0]:
                    msgs = driver.parser.parse_buffer(driver.sock.recv(65535)) or []
                    answered = any(m.get_type() == "HIL_STATE_QUATERNION" and m.time_usec > t_us for m in msgs)
            t_us += 10_000
            steps += answered
        return steps / seconds
    finally:
        stop.set()
        sitl.stop()


def tlog_flood(seconds: float = 3.0, rate_bps: float = 1.25e6) -> tuple[int, int]:
    """(bytes a flooding observer sent at rate_bps, bytes of the tlog) over `seconds` (the issue's
    12.5 MB in 10 s)."""
    path = tempfile.mktemp(prefix="fuzz_", suffix=".tlog")
    sitl = Sitl(tlog=path)
    peer = Peer(sitl.gcs_port)
    frame = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(peer.mav)
    datagram = frame * (8192 // len(frame))
    sent, start = 0, time.monotonic()
    while (now := time.monotonic()) < start + seconds:
        if sent < (now - start) * rate_bps:
            peer.send_raw(datagram)
            sent += len(datagram)
        else:
            time.sleep(0.001)
        peer.drain(0.0)
    sitl.stop()
    size = os.path.getsize(path)
    os.unlink(path)
    return sent, size


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=10, help="random instances of each message type per link (default 10)")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    rng = random.Random(args.seed)
    print(f"{len(message_classes())} message types of the common dialect, {args.rounds} random instances each, "
          f"seed {args.seed}")
    ok = True
    for run in (fuzz_udp, fuzz_px4, fuzz_ardupilot):
        r = run(rng, args.rounds)
        ok &= r["ok"]
        drops = ", ".join(f"{k} {v}" for k, v in sorted(r["drops"].items()))
        print(f"{r['link']}: {r['sent']} messages in {r['seconds']:.1f} s ({r['skipped']} not packable by pymavlink), "
              f"probes answered {r['probes']}, exit {r['exit']}, tracebacks {r['tracebacks']}, internal errors "
              f"{r['internal_errors']}: {'ok' if r['ok'] else 'FAILED'}\n  drops: {drops}")
    for name, (back, ratio, stall_s) in amplification().items():
        print(f"amplification, one datagram of {name}: {back} B of answers back, {ratio:.2f}x; another peer "
              f"answered {stall_s * 1e3:.0f} ms after it")
    alone, crowded, chatty = driver_rate(0), driver_rate(31), driver_rate(31, chatter_hz=1000.0)
    print(f"driver: {alone:.0f} steps/s alone, {crowded:.0f} steps/s beside 31 observers asking every stream at "
          f"1 MHz ({crowded / alone:.2f}x), {chatty:.0f} steps/s beside 31 observers sending HEARTBEATs at "
          f"1 kHz each ({chatty / alone:.2f}x)")
    sent, size = tlog_flood()
    print(f"tlog flood: {sent / 1e6:.1f} MB of heartbeats sent in 3 s by an observer, tlog {size / 1e6:.2f} MB")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
