"""One UDP socket driving every member of a swarm in lock step (each member as `python -m sitl`'s
udp profile serves it: gcs_scripts.client's contract, member by member).

A frame: every member's HIL_ACTUATOR_CONTROLS is sent at once (`send`), then the replies are
collected as they come (`collect`; `step` is both), in any order (the member is known by the
address a datagram comes from). A member whose bundle has not come is sent its command again
once nothing at all has arrived for `timeout_s`
(the SITL re-sends a bundle for a repeated command and never steps twice); `retries` such rounds
without it is an error naming the member. Setup requests (PARAM_REQUEST_READ, PARAM_SET, the reset)
go the same way, all of one member's requests in one datagram (at most MAX_MESSAGES_PER_DATAGRAM),
their answers parsed by pymavlink; the hot path decodes with gcs_scripts.swarm.codec.
"""
from __future__ import annotations

import re
import select
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from wire.commands import MAV_CMD_RELEASE, MAV_CMD_RESET

from ..client import NoAnswer, Rejected, SitlError
from .codec import FIRST_MSGID, SOURCE_COMPONENT, SOURCE_SYSTEM, BundleDecoder, Bundles, ControlsEncoder
from .datagrams import BatchSocket

MAX_MESSAGES_PER_DATAGRAM = 16
"""Requests packed into one datagram (the SITL handles up to 32 of one datagram)."""
RECEIVE_BUFFER_BYTES = 4 << 20
"""The socket's receive buffer asked for: a whole frame's bundles of a large swarm wait there."""
MAX_DATAGRAM = 65535
_FIRST_MSGID = np.frombuffer(FIRST_MSGID, dtype=np.uint8)
SPARE_SLOTS = 64
"""Receive slots beyond two per member (a frame's bundles, and later ones a member sent)."""
MIN_PACE_S = 2e-6
MAX_NAP_S = 0.002
"""Waiting for a frame's bundles: once the first has come and the queue is empty, the link naps
for as long as the missing ones took each so far (at least MIN_PACE_S each, at most MAX_NAP_S
in all), then takes what came; only when a nap brought nothing does it wait on the socket. A
wake-up per datagram costs the client (and the SITL that wakes it) more than the datagram. A
fleet answers in bursts (the frames whose commands are in after each burst it reads), a whole
integration apart, so the pace of the first ones can promise a long wait that the next burst
cuts short: a longer nap sleeps through it while the fleet waits (at N = 100, 20 ms halved the
real-time factor against 2 ms; docs/swarm.md section 4)."""


class SwarmLink:
    """Drives the members at `addresses` ((host, port) each) in lock step; `batched`: many datagrams
    per system call (gcs_scripts.swarm.datagrams; None: where the C library can); `first`: the
    number of its member 0 in a larger swarm (gcs_scripts.swarm.groups), as messages name them.
    Not thread-safe."""

    def __init__(self, addresses: list[tuple[str, int]], timeout_s: float = 0.5, retries: int = 10,
                 batched: bool | None = None, first: int = 0):
        if not timeout_s > 0 or retries < 1:
            raise ValueError(f"timeout_s {timeout_s:g} and retries {retries}: both must be positive")
        self.addresses = list(addresses)
        self.n = len(self.addresses)
        self.timeout_s, self.retries, self.first = timeout_s, retries, first
        self._index = {a: i for i, a in enumerate(self.addresses)}
        if len(self._index) != self.n:
            raise ValueError("two members share an address")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self._sock.bind(("127.0.0.1" if all(a[0].startswith("127.") for a in self.addresses) else "0.0.0.0", 0))
        self._sock.setblocking(False)
        self._port = BatchSocket(self._sock, self.addresses, 2 * self.n + SPARE_SLOTS, batched)
        self._mav = mavlink.MAVLink(None, srcSystem=SOURCE_SYSTEM, srcComponent=SOURCE_COMPONENT)
        self._mav.robust_parsing = True
        self._encoder = ControlsEncoder(self.n)
        self._decoder = BundleDecoder(self.n)
        self.sysids = np.zeros(self.n, dtype=np.int64)
        self.t_us = 0
        self._times = np.zeros(self.n, dtype=np.int64)
        self.resent = 0
        """Datagrams sent again because their answer had not come within timeout_s."""
        self.rejected = 0
        """Datagrams that looked like a member's bundle and were not a whole one of the awaited time."""
        self.foreign = 0
        """Datagrams from addresses that are no member's (passed by)."""
        self._drove = False
        """A reset was sent: close() gives the members up."""
        self._sent = None
        """(blocks, t_us awaited) of the frame `send` sent and `collect` has not taken yet."""

    def close(self) -> None:
        """Give the members up if this link drove them (MAV_CMD_RELEASE, once, best effort: a SITL
        that does not answer lets the role lapse), then the socket."""
        if self._drove:
            self._drove = False
            try:
                self.release()
            except SitlError:
                pass
        self._sock.close()

    def release(self) -> None:
        """MAV_CMD_RELEASE to every member: another client may drive them at once (docs/sitl.md)."""
        def request(i):
            return [("release", self._mav.command_long_encode(int(self.sysids[i]), 0, MAV_CMD_RELEASE, 0, 0, 0, 0, 0,
                                                              0, 0, 0).pack(self._mav))]

        def answer(i, m):
            return "release" if m.get_type() == "COMMAND_ACK" and m.command == MAV_CMD_RELEASE else None

        self._requests(request, answer, "release (MAV_CMD_USER_4)")

    def __enter__(self) -> "SwarmLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def name(self, i: int) -> str:
        host, port = self.addresses[i]
        return f"member {self.first + i} (udp:{host}:{port})"

    # --- setup ----------------------------------------------------------------------------------

    def connect(self) -> np.ndarray:
        """A HEARTBEAT to every member, answered with its bundle: learns each member's system id
        and time; returns the (N,) times, us."""
        self._heartbeats("a HEARTBEAT (is a SITL listening there?)")
        return self._times.copy()

    def _heartbeats(self, what: str, at_us: int | None = None) -> None:
        """Every member's bundle in answer to a HEARTBEAT (of time at_us, if given: others are passed by)."""
        hb = self._mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(self._mav)
        block = np.frombuffer(hb * self.n, dtype=np.uint8).reshape(self.n, len(hb))
        self._bundles([(np.arange(self.n), block)], at_us, what, refusals=False)
        self._times = self._decoder.t_us.copy()
        self.sysids = self._decoder.sysid.copy()

    def get_params(self, names) -> dict[str, np.ndarray]:
        """{name: (N,) the value each member holds} by PARAM_REQUEST_READ."""
        names = list(names)
        got = {name: np.full(self.n, np.nan) for name in names}

        def request(i):
            return [(name, self._mav.param_request_read_encode(int(self.sysids[i]), 0, name.encode(), -1).pack(self._mav))
                    for name in names]

        def answer(i, m):
            if m.get_type() == "PARAM_VALUE":
                name = _param_name(m)
                if name in got:
                    got[name][i] = float(m.param_value)
                    return name
            return None

        self._requests(request, answer, "PARAM_REQUEST_READ")
        return got

    def set_params(self, values: dict[str, np.ndarray]) -> None:
        """PARAM_SET of every name to each member's value ((N,) arrays), confirmed by PARAM_VALUE;
        a refusal (a warning STATUSTEXT naming the parameter) is Rejected."""
        wanted = {name: np.asarray(v, dtype=np.float32).astype(float) for name, v in values.items()}

        def request(i):
            return [(name, self._mav.param_set_encode(int(self.sysids[i]), 0, name.encode(), wanted[name][i],
                                                      mavlink.MAV_PARAM_TYPE_REAL32).pack(self._mav))
                    for name in wanted]

        def answer(i, m):
            kind = m.get_type()
            if kind == "PARAM_VALUE":
                name = _param_name(m)
                if name in wanted and float(m.param_value) == wanted[name][i]:
                    return name
            elif kind == "STATUSTEXT" and m.severity <= mavlink.MAV_SEVERITY_WARNING:
                text = _text(m)
                for name in wanted:
                    if re.search(rf"(?<![A-Z0-9_]){re.escape(name)}(?![A-Z0-9_])", text):
                        raise Rejected(f"{self.name(i)} refused PARAM_SET {name} = {wanted[name][i]:g}: {text}")
            return None

        self._requests(request, answer, "PARAM_SET")

    def reset(self) -> Bundles:
        """MAV_CMD_RESET to every member, then the bundles of t = 0."""
        def request(i):
            return [("reset", self._mav.command_long_encode(int(self.sysids[i]), 0, MAV_CMD_RESET, 0, 0, 0, 0, 0, 0, 0,
                                                            0).pack(self._mav))]

        def answer(i, m):
            if m.get_type() == "COMMAND_ACK" and m.command == MAV_CMD_RESET:
                if m.result != mavlink.MAV_RESULT_ACCEPTED:
                    raise Rejected(f"{self.name(i)} refused the reset (MAV_RESULT {m.result})")
                return "reset"
            return None

        self._drove = True
        self._requests(request, answer, "reset (MAV_CMD_USER_1)")
        self._heartbeats("a HEARTBEAT with the bundle of t = 0 after the reset", at_us=0)
        self.t_us = 0
        return self._decoder.bundles(0)

    # --- the frames -------------------------------------------------------------------------------

    def step(self, controls, dt_us: int) -> Bundles:
        """One frame for every member: controls ((rotors, N) in [0, 1]) at the members' t_k; the
        bundles of t_k + dt_us (`send`, then `collect`)."""
        self.send(controls, dt_us)
        return self.collect()

    def send(self, controls, dt_us: int) -> None:
        """The first half of a frame: every member's command, controls ((rotors, N) in [0, 1]) at
        the members' t_k, sent at once; `collect` then awaits the bundles of t_k + dt_us. Between
        the two the caller may do other work (drive other members) while the SITL integrates."""
        if self._sent is not None:
            raise RuntimeError("a frame was sent and not collected: collect() before the next send()")
        blocks = self._encoder.blocks(self.t_us, controls)
        for members, block in blocks:
            self._port.send(block, members)
        self._sent = (blocks, self.t_us + dt_us)

    def collect(self) -> Bundles:
        """The second half of a frame: the bundles of t_k + dt_us of the frame `send` sent (the
        members whose bundle does not come sent their command again, as `step` does); the
        members' time then moves on."""
        if self._sent is None:
            raise RuntimeError("no frame was sent: send() before collect()")
        blocks, t_next = self._sent
        self._sent = None
        self._bundles(blocks, t_next, f"HIL_ACTUATOR_CONTROLS at t = {self.t_us} us", refusals=True, sent=True)
        self.t_us = t_next
        return self._decoder.bundles(t_next)

    # --- the wire -----------------------------------------------------------------------------------

    def _bundles(self, blocks: list, t_us: int | None, what: str, refusals: bool, sent: bool = False) -> None:
        """Send member i its frame ([(members, frames (G, L) uint8)] of `blocks`; `sent`: the
        first time was already) and take its
        answer, the bundle of t_us (None: of any time), for every member; the decoder then holds
        them. A datagram from a member is taken as its answer if its first frame is a
        LOCAL_POSITION_NED; once every member has one, they are checked at once
        (BundleDecoder.load_slots), and a member whose datagram is not a whole bundle of t_us
        (`rejected` counts them) gets its next such datagram (those a member sent after its first
        are kept for this), else waits on. Its other datagrams go to `_slow` if `refusals`;
        datagrams from elsewhere are counted (`foreign`). The members without a bundle are sent
        their frame again once nothing has come from them for `timeout_s`. The datagrams go out
        and come in many per system call (gcs_scripts.swarm.datagrams): the common case, a batch
        of first bundles from distinct members, is taken in a few array operations."""
        n, port, timeout_s, decoder, now = self.n, self._port, self.timeout_s, self._decoder, time.monotonic
        got = np.full(n, -1, dtype=np.int64)        # the slot of each member's candidate
        later: list[tuple[int, int]] = []           # (member, slot) of the datagrams after its first
        used = 0
        for attempt in range(self.retries):
            if attempt:
                self.resent += int(np.count_nonzero(got < 0))
            for members, block in blocks if attempt or not sent else ():
                wanted = got[members] < 0
                if not wanted.all():
                    members, block = members[wanted], block[wanted]
                port.send(block, members)
            missing = int(np.count_nonzero(got < 0))
            deadline = now() + timeout_s
            while True:
                first_at, first_missing, slept = None, missing, False
                while missing:
                    if used == port.slots:
                        used = self._compact(got, later)
                    count = port.receive(used)
                    t = now()
                    if count:
                        took, heard = self._take(got, later, used, count, refusals)
                        used += count
                        if heard:
                            deadline = t + timeout_s
                        if took:
                            missing -= took
                            slept = False
                            if first_at is None:
                                first_at = t
                        if missing < 2:
                            continue
                    elif slept or first_at is None or missing < 2:
                        slept = False
                        left = deadline - t
                        if left <= 0 or not select.select([self._sock], [], [], left)[0]:
                            break
                        continue
                    if first_at is not None and not slept:
                        pace_s = max(MIN_PACE_S, (t - first_at) / max(1, first_missing - missing - 1))
                        time.sleep(min(missing * pace_s, MAX_NAP_S, max(0.0, deadline - t)))
                        slept = True
                if decoder.load_slots(port.buffer, got, port.lengths, t_us).all():
                    return
                timed_out = missing > 0
                missing = self._next_candidates(got, later, refusals)
                if timed_out and missing:
                    break                          # send the ones without a bundle again
        waiting = np.flatnonzero(got < 0).tolist()
        raise NoAnswer(f"{len(waiting)} of {n} members did not answer {what} within {self.retries} tries of "
                       f"{timeout_s:g} s, {self.name(waiting[0])} first")

    def _take(self, got: np.ndarray, later: list, first: int, count: int, refusals: bool) -> tuple[int, bool]:
        """Look at the datagrams just received (slots first..first + count - 1): a member's first
        whose first frame is a LOCAL_POSITION_NED becomes its candidate (`got`: its slot), a later
        one is kept (`later`), its others go to `_slow` if `refusals`, those from elsewhere are
        counted (`foreign`). (How many members got a candidate, whether any datagram came from a
        member without one.) A batch of candidates from distinct members that had none, the
        common case, takes a few array operations."""
        port, stop = self._port, first + count
        sources, msgids = port.sources[first:stop], port.buffer[first:stop, 7:10]
        if (msgids == _FIRST_MSGID).all() and port.lengths[first:stop].min() >= 10 and sources.min() >= 0 \
                and got[sources].max() < 0:
            slots = np.arange(first, stop)
            got[sources] = slots
            if (got[sources] == slots).all():                  # from distinct members
                return count, True
            got[sources] = -1
        firsts = (msgids == _FIRST_MSGID).all(axis=1) & (port.lengths[first:stop] >= 10)
        took, heard = 0, False
        for slot, i, bundle in zip(range(first, stop), sources.tolist(), firsts.tolist()):
            if i < 0:
                self.foreign += 1
                continue
            heard = heard or got[i] < 0
            if not bundle:
                if refusals:
                    self._slow(i, port.datagram(slot))
            elif got[i] < 0:
                got[i] = slot
                took += 1
            else:
                later.append((i, slot))
        return took, heard

    def _next_candidates(self, got: np.ndarray, later: list, refusals: bool) -> int:
        """After a load: each member whose datagram was not a whole bundle drops it (to `_slow` if
        `refusals`) for its next one kept in `later`, if any; how many members are left without one."""
        for i in np.flatnonzero(self._decoder.t_us < 0).tolist():
            if got[i] >= 0:
                self.rejected += 1
                if refusals:
                    self._slow(i, self._port.datagram(int(got[i])))
            j = next((j for j, (member, _) in enumerate(later) if member == i), None)
            got[i] = -1 if j is None else later.pop(j)[1]
        return int(np.count_nonzero(got < 0))

    def _compact(self, got: np.ndarray, later: list) -> int:
        """Every receive slot is used: the candidates and the kept datagrams move to the first slots
        (the oldest kept ones dropped if they alone would fill them); the first free slot."""
        del later[:max(0, len(later) - (self._port.slots - self.n - 1))]
        held = np.flatnonzero(got >= 0)
        keep = np.concatenate([got[held], np.array([slot for _, slot in later], dtype=np.int64)])
        self._port.move(keep)
        got[held] = np.arange(len(held))
        later[:] = [(i, len(held) + k) for k, (i, _) in enumerate(later)]
        return len(keep)

    def _slow(self, i: int, data: bytes) -> None:
        """A datagram that is not the awaited bundle: a refusal of the command (a STATUSTEXT
        "rejected: ...") raises Rejected; one without a STATUSTEXT (a HEARTBEAT) is not parsed."""
        if mavlink.MAVLINK_MSG_ID_STATUSTEXT not in _message_ids(data):
            return
        for m in self._mav.parse_buffer(data) or []:
            if m.get_type() == "STATUSTEXT" and _text(m).lower().startswith("rejected"):
                raise Rejected(f"{self.name(i)} {_text(m)}")

    def _requests(self, request, answer, what: str) -> None:
        """Every member's requests ([(tag, frame)] of request(i)) until answer(i, message) has
        named every tag."""
        pending = {i: dict(request(i)) for i in range(self.n)}

        def handle(i, data):
            for m in self._mav.parse_buffer(data) or []:
                tag = answer(i, m)
                if tag is not None:
                    pending[i].pop(tag, None)
            return not pending[i]

        def frames(i):
            items = list(pending[i].values())
            return [b"".join(items[j:j + MAX_MESSAGES_PER_DATAGRAM])
                    for j in range(0, len(items), MAX_MESSAGES_PER_DATAGRAM)]

        self._rounds(None, raw=handle, what=what, frames_of=frames)

    def _rounds(self, datagrams, raw, what: str, frames_of=None) -> None:
        """Send each member its datagrams ({i: [bytes]}, or frames_of(i) for the ones still
        waiting) and read replies, raw(i, data) -> whether member i is done, until all are; the
        waiting ones again after `timeout_s` without any datagram, `retries` times."""
        waiting = set(range(self.n))
        sock, index = self._sock, self._index
        for attempt in range(self.retries):
            if attempt:
                self.resent += len(waiting)
            for i in sorted(waiting):
                for d in (datagrams[i] if frames_of is None else frames_of(i)):
                    try:
                        sock.sendto(d, self.addresses[i])
                    except (BlockingIOError, ConnectionRefusedError):
                        pass  # a full buffer or an ICMP error of an earlier datagram: the next round decides
            deadline = time.monotonic() + self.timeout_s
            while waiting:
                try:
                    data, addr = sock.recvfrom(MAX_DATAGRAM)
                except BlockingIOError:
                    left = deadline - time.monotonic()
                    if left <= 0 or not select.select([sock], [], [], left)[0]:
                        break
                    continue
                except ConnectionRefusedError:
                    continue
                i = index.get(addr)
                if i is not None and i in waiting:
                    deadline = time.monotonic() + self.timeout_s
                    if raw(i, data):
                        waiting.discard(i)
            if not waiting:
                return
        first = min(waiting)
        raise NoAnswer(f"{len(waiting)} of {self.n} members did not answer {what} within {self.retries} tries of "
                       f"{self.timeout_s:g} s, {self.name(first)} first")


def _message_ids(data: bytes) -> list[int]:
    """The message ids of the MAVLink 2 frames a datagram holds, as far as their headers can be
    read (a MAVLink 1 frame or garbage: what was read before it, then -1)."""
    ids, off = [], 0
    while off + 12 <= len(data):
        if data[off] != 0xFD:
            return ids + [-1]
        ids.append(data[off + 7] | data[off + 8] << 8 | data[off + 9] << 16)
        off += 12 + data[off + 1] + (13 if data[off + 2] & 1 else 0)
    return ids if off == len(data) else ids + [-1]


def _param_name(m) -> str:
    pid = m.param_id
    return (pid.decode(errors="replace") if isinstance(pid, bytes) else pid).rstrip("\x00")


def _text(m) -> str:
    return m.text.rstrip("\x00") if isinstance(m.text, str) else m.text.decode(errors="replace")
