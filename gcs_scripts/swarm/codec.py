"""The lock-step wire of many members at once: HIL_ACTUATOR_CONTROLS encoded for every member in
one go, and the members' state bundles (wire.bundle's four messages, one datagram each) checked and
decoded into arrays, one entry per member, with no Python work per member beyond a list's item.

The frames are MAVLink 2 as pymavlink writes them (payload's trailing zeros cut, X.25 CRC with the
message's CRC_EXTRA); the layouts are pymavlink's own message definitions (field order and struct
format), never typed in here. Decoding follows wire.bundle.decode step for step (the same
`same_time` rule, the same frame conversions of vehicle.frames, elementwise), so a member's
arrays hold the bits wire.bundle.decode gives for its datagram (tested).

The CRC: MAVLink's X.25 (CRC-16/MCRF4XX, reflected polynomial 0x8408, start 0xFFFF) is linear over
GF(2) in its start value and its bytes, so the CRC of L bytes is a constant of L XOR one table entry
per byte, the entry picked by the byte's value and its distance to the end (`crcs`): a frame's CRC
is then a gather and an XOR-reduction over a (G, L) array of G frames, a handful of numpy calls
whatever L.
"""
from __future__ import annotations

import re
import struct
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from vehicle import frames
from wire import bundle as wire_bundle

MAGIC_V2 = 0xFD
HEADER = struct.Struct("<BBBBBBBHB")
"""magic, payload length, incompat flags, compat flags, seq, sysid, compid, msgid (24 bits)."""
HEADER_BYTES = HEADER.size
FRAME_OVERHEAD = HEADER_BYTES + 2
"""A MAVLink 2 frame's bytes besides its payload (unsigned): the header and the CRC."""
SOURCE_SYSTEM = 255
SOURCE_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER


def _tables(max_bytes: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, C): T[k, b] the CRC contribution of byte b followed by k bytes (start 0), C[L] the CRC
    of L zero bytes from the start 0xFFFF, for k, L <= max_bytes (uint16)."""
    byte_table = np.zeros(256, dtype=np.uint16)
    for b in range(256):
        c = b
        for _ in range(8):
            c = (c >> 1) ^ 0x8408 if c & 1 else c >> 1
        byte_table[b] = c
    shift = lambda s: (s >> 8) ^ byte_table[s & 0xFF]           # one zero byte more
    t = np.empty((max_bytes + 1, 256), dtype=np.uint16)
    t[0] = byte_table
    c = np.empty(max_bytes + 1, dtype=np.uint16)
    c[0] = 0xFFFF
    for k in range(1, max_bytes + 1):
        t[k] = shift(t[k - 1])
        c[k] = shift(c[k - 1:k])[0]
    return t, c


CRC_MAX_BYTES = HEADER_BYTES - 1 + 255 + 1
"""The longest run a frame's CRC covers: header (less the magic), payload, CRC_EXTRA."""
_CRC_BY_DISTANCE, _CRC_OF_ZEROS = _tables(CRC_MAX_BYTES)
_CRC_FLAT = _CRC_BY_DISTANCE.ravel()
_BYTE_TABLE = _CRC_BY_DISTANCE[0]


def crcs(rows: np.ndarray, extra: int | None = None) -> np.ndarray:
    """MAVLink's CRC of each row of a (G, L) uint8 array, followed by the byte `extra` if given (a
    message's CRC_EXTRA; at most CRC_MAX_BYTES in all): pymavlink's x25crc(row (+ extra)).crc of
    every row."""
    length = rows.shape[1]
    if extra is not None:
        length += 1
    distance = (length - 1 - np.arange(rows.shape[1])) * 256
    crc = np.bitwise_xor.reduce(_CRC_FLAT[rows + distance], axis=1) ^ _CRC_OF_ZEROS[length]
    if extra is not None:
        crc = crc ^ _BYTE_TABLE[extra]
    return crc


def _dtype(cls) -> np.dtype:
    """The numpy layout of a message's full (untruncated) payload, from pymavlink's definition."""
    codes = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format.lstrip("<"))
    fields = [(name, "<" + code, (int(count),) if count else ()) for name, (count, code)
              in zip(cls.ordered_fieldnames, codes, strict=True)]
    return np.dtype(fields)


_CLASSES = {c.msgname: c for c in (mavlink.MAVLink_local_position_ned_message,
                                   mavlink.MAVLink_attitude_quaternion_message,
                                   mavlink.MAVLink_actuator_output_status_message,
                                   mavlink.MAVLink_hil_state_quaternion_message)}
_PARTS = tuple(_CLASSES[name] for name in wire_bundle.MESSAGES)
_IDS = tuple(c.id for c in _PARTS)
_DTYPES = tuple(_dtype(c) for c in _PARTS)
_SIZES = tuple(d.itemsize for d in _DTYPES)
_CONTROLS = mavlink.MAVLink_hil_actuator_controls_message
_CONTROLS_DTYPE = _dtype(_CONTROLS)
FIRST_MSGID = HEADER.pack(0, 0, 0, 0, 0, 0, 0, _IDS[0] & 0xFFFF, _IDS[0] >> 16)[7:]
"""The msgid bytes (7..9) of a bundle datagram's first frame: what the link looks at as one arrives."""
_BUNDLE_DTYPE = np.dtype([(c.msgname, d) for c, d in zip(_PARTS, _DTYPES)])
"""The four full payloads of a bundle, one after the other."""
_ZERO_ROW = CRC_MAX_BYTES + 1
_CRC_FLAT_ZERO = np.concatenate([_CRC_FLAT, np.zeros(256, dtype=np.uint16)])
"""_CRC_FLAT and a row of zeros (row _ZERO_ROW): for the bytes a CRC does not cover."""
MAX_LAYOUTS = 256


@dataclass(frozen=True)
class _Layout:
    """Where everything is in a bundle datagram whose four payloads have the lengths `plens`:
    header bytes that must hold given values (magic, payload length, no incompat flag, msgid),
    the CRC table row of each byte (its distance to its frame's CRC end, or the zero row), each
    frame's first column, CRC constant and CRC columns, and the payloads' columns."""

    plens: tuple
    width: int
    header_columns: np.ndarray
    header_values: np.ndarray
    crc_rows: np.ndarray
    frame_starts: np.ndarray
    crc_constants: np.ndarray
    crc_columns: np.ndarray
    """The columns of each frame's CRC, low byte first: as the frames' CRCs (G, 4) little-endian
    uint16 read as (G, 8) bytes."""
    payloads: tuple
    """(first column, end column, offset in _BUNDLE_DTYPE) of each payload."""

    @classmethod
    def of(cls, plens: tuple) -> "_Layout":
        columns, values, rows, starts, constants, low, payloads = [], [], [], [], [], [], []
        a = 0
        for part, plen in zip(_PARTS, plens):
            header = HEADER.pack(MAGIC_V2, plen, 0, 0, 0, 0, 0, part.id & 0xFFFF, part.id >> 16)
            columns += [a + c for c in (0, 1, 2, 7, 8, 9)]
            values += [header[c] for c in (0, 1, 2, 7, 8, 9)]
            covered = HEADER_BYTES - 1 + plen + 1                     # header less the magic, payload, CRC_EXTRA
            rows += [_ZERO_ROW] + [covered - 1 - k for k in range(covered - 1)] + [_ZERO_ROW] * 2
            starts.append(a)
            constants.append(_CRC_OF_ZEROS[covered] ^ _BYTE_TABLE[part.crc_extra])
            stop = a + HEADER_BYTES + plen
            low.append(stop)
            payloads.append((a + HEADER_BYTES, stop, _BUNDLE_DTYPE.fields[part.msgname][1]))
            a = stop + 2
        return cls(tuple(plens), a, np.array(columns), np.array(values, dtype=np.uint8),
                   np.array(rows, dtype=np.int64) * 256, np.array(starts), np.array(constants, dtype=np.uint16),
                   np.array([c for stop in low for c in (stop, stop + 1)]), tuple(payloads))


def _plens(datagram: bytes) -> tuple | None:
    """The payload lengths of a datagram's four frames if its headers are those of a bundle
    (MAVLink 2, unsigned, wire.bundle's messages in order, no payload longer than the message's,
    filling it), else None."""
    d, end, off, plens = datagram, len(datagram), 0, []
    for msgid, size in zip(_IDS, _SIZES):
        if off + FRAME_OVERHEAD > end or d[off] != MAGIC_V2 or d[off + 2] or d[off + 1] > size \
                or (d[off + 7] | d[off + 8] << 8 | d[off + 9] << 16) != msgid:
            return None
        plens.append(d[off + 1])
        off += FRAME_OVERHEAD + d[off + 1]
    return tuple(plens) if off == end else None


@dataclass(frozen=True)
class Bundles:
    """The members' bundles of one t_k, as wire.bundle.Bundle's fields with (N,) arrays: world
    ENU, body FLU, SI units; `volts_v`, `rotor_radps`: (rotors, N) arrays, a row per rotor (what
    the controller's rotor loop takes whole)."""

    t_us: int
    pos_enu_m: tuple
    vel_enu_mps: tuple
    quat_wxyz_enu_flu: tuple
    rates_radps_flu: tuple
    volts_v: np.ndarray
    rotor_radps: np.ndarray
    accel_flu_mps2: tuple


class BundleDecoder:
    """Checks and reads one datagram per member at once (`load`, `load_slots`), then gives the
    bundles as arrays (`bundles`). The datagrams are rows of one byte array (the link's receive
    slots, gcs_scripts.swarm.datagrams); those of one layout (the first's, in flight nearly always
    all of them; then the first left's, and so on) form a (G, L) array whose headers, CRCs and
    payloads are checked and read column-wise."""

    def __init__(self, n: int):
        self.n = n
        self.sysid = np.zeros(n, dtype=np.int64)
        """Each member's system id, from its last datagram that was a whole bundle."""
        self.t_us = np.full(n, -1, dtype=np.int64)
        """Each member's bundle time of the last load, us (-1: not a whole bundle)."""
        self._payloads = np.zeros((n, _BUNDLE_DTYPE.itemsize), dtype=np.uint8)
        self._bundles = self._payloads.view(_BUNDLE_DTYPE).reshape(n)
        self._layouts: dict[tuple, _Layout] = {}

    def load(self, datagrams: list, t_us: int | None) -> np.ndarray:
        """(N,) bool: whether datagrams[i] (bytes, or None: member i sent none) is a whole bundle
        (four MAVLink 2 frames of wire.bundle's messages, in order, unsigned, filling it, their
        CRCs right) of t_us (None: of the time its closing message says), by wire.bundle's
        same_time rule. The bundles of the members for which it holds are then `bundles`."""
        n = self.n
        lengths = np.fromiter((len(d) if d else 0 for d in datagrams), dtype=np.int64, count=n)
        rows = np.zeros((n, max(1, int(lengths.max(initial=0)))), dtype=np.uint8)
        for i, d in enumerate(datagrams):
            if d:
                rows[i, :len(d)] = np.frombuffer(d, dtype=np.uint8)
        return self.load_slots(rows, np.where(lengths > 0, np.arange(n), -1), lengths, t_us)

    def load_slots(self, buffer: np.ndarray, slots: np.ndarray, lengths: np.ndarray, t_us: int | None) -> np.ndarray:
        """`load` of datagrams held in the rows of `buffer` ((S, W) uint8): member i's is row
        slots[i] (-1: it sent none), of lengths[slots[i]] bytes. Those of one layout (the first
        left's, and so on) are gathered into one (G, L) array."""
        n = self.n
        have = slots >= 0
        length = np.where(have, lengths[np.where(have, slots, 0)], 0)
        payloads = np.zeros((n, _BUNDLE_DTYPE.itemsize), dtype=np.uint8)
        valid = np.zeros(n, dtype=bool)
        todo = np.flatnonzero(have)
        while len(todo):
            first = int(todo[0])
            plens = _plens(buffer[slots[first], :length[first]].tobytes())
            if plens is None:
                todo = todo[1:]
                continue
            layout = self._layout(plens)
            width = layout.width
            rows = todo[length[todo] == width]
            block = buffer[:, :width][slots[rows]]
            same = (block[:, layout.header_columns] == layout.header_values).all(axis=1)
            if not same.all():
                rows, block = rows[same], block[same]
            crc = np.bitwise_xor.reduceat(_CRC_FLAT_ZERO[block + layout.crc_rows], layout.frame_starts, axis=1)
            crc ^= layout.crc_constants
            good = (block[:, layout.crc_columns] == crc.astype("<u2", copy=False).view(np.uint8)).all(axis=1)
            into = slice(None) if len(rows) == n else rows        # every member, one layout: no scatter
            for first_column, stop, at in layout.payloads:
                payloads[into, at:at + stop - first_column] = block[:, first_column:stop]
            valid[into] = good
            self.sysid[into] = np.where(good, block[:, 5], self.sysid[into])
            todo = todo[:0] if len(rows) == len(todo) else todo[~np.isin(todo, rows)]
        self._payloads = payloads
        self._bundles = b = payloads.view(_BUNDLE_DTYPE).reshape(n)
        lpn, att, aos, hsq = (b[c.msgname] for c in _PARTS)
        t = hsq["time_usec"].astype(np.int64) if t_us is None else t_us
        t_ms = t // 1000
        ok = valid & (hsq["time_usec"] == t) & (lpn["time_boot_ms"] == t_ms) & (att["time_boot_ms"] == t_ms) \
            & (aos["time_usec"] == t)
        self.t_us = np.where(ok, t, -1)
        return ok

    def _layout(self, plens: tuple) -> _Layout:
        layout = self._layouts.get(plens)
        if layout is None:
            if len(self._layouts) >= MAX_LAYOUTS:
                self._layouts.clear()
            layout = self._layouts[plens] = _Layout.of(plens)
        return layout

    def bundles(self, t_us: int) -> Bundles:
        """The bundles of the last load (of t_us), in the model's frames (the entries of members
        whose datagram was not a whole bundle are meaningless)."""
        lpn, att, aos, hsq = (self._bundles[c.msgname] for c in _PARTS)
        active = aos["active"][self.t_us >= 0]
        if len(active) and np.any(active != active[0]):
            raise ValueError("the members report different rotor counts "
                             f"{sorted({wire_bundle.rotor_count(int(a)) for a in np.unique(active)})}: a swarm "
                             "flies one airframe")
        rotors = wire_bundle.rotor_count(int(active[0])) if len(active) else 0
        x, y, z, vx, vy, vz = self._rows("LOCAL_POSITION_NED", ("x", "y", "z", "vx", "vy", "vz"))
        q1, q2, q3, q4, p, q, r = self._rows("ATTITUDE_QUATERNION",
                                             ("q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed"))
        actuator = self._rows("ACTUATOR_OUTPUT_STATUS", ("actuator",), 2 * rotors)
        return Bundles(
            t_us=t_us,
            pos_enu_m=frames.ned_to_enu((x, y, z)),
            vel_enu_mps=frames.ned_to_enu((vx, vy, vz)),
            quat_wxyz_enu_flu=frames.quat_ned_frd_to_enu_flu((q1, q2, q3, q4)),
            rates_radps_flu=frames.frd_to_flu((p, q, r)),
            volts_v=actuator[:rotors],
            rotor_radps=actuator[rotors:],
            accel_flu_mps2=frames.frd_to_flu(tuple(wire_bundle.MG_MPS2
                                                   * self._rows("HIL_STATE_QUATERNION", ("xacc", "yacc", "zacc")))))

    def _rows(self, message: str, names: tuple, count: int | None = None) -> np.ndarray:
        """(K, N) float64: the consecutive fields `names` of one message (of one type; the first
        `count` values where given) of every member's last bundle, one row per value, in one cast."""
        part = _BUNDLE_DTYPE.fields[message]
        fields = part[0].fields
        first, last = fields[names[0]], fields[names[-1]]
        start, stop = part[1] + first[1], part[1] + last[1] + last[0].itemsize
        kind = first[0].base
        values = self._payloads[:, start:stop].view(kind)
        if count is not None:
            values = values[:, :count]
        return np.ascontiguousarray(values.T, dtype=np.float64)


class ControlsEncoder:
    """HIL_ACTUATOR_CONTROLS frames for N members (target: whoever receives them; the udp
    profile's lock-step link takes the driver's command), with each member's sequence number:
    the frames of one payload length (in flight, nearly always all of them) built as one
    (G, L) array, CRCs column-wise."""

    def __init__(self, n: int):
        self.n = n
        self._payload = np.zeros(n, _CONTROLS_DTYPE)
        self._seq = 0

    def blocks(self, t_us: int, controls) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every member's frame, time_usec t_us, controls[0:rotors] = `controls` ((rotors, N)
        float32), mode 0: [(members (G,), their frames (G, L) uint8)], one entry per frame length
        (the members in order within each)."""
        p = self._payload
        p["time_usec"] = t_us
        p["controls"][:] = 0.0
        p["controls"][:, :len(controls)] = np.asarray(controls, dtype=np.float32).T
        raw = p.view(np.uint8).reshape(self.n, -1)
        size = raw.shape[1]
        nonzero = raw != 0
        lengths = np.where(nonzero.any(axis=1), size - np.argmax(nonzero[:, ::-1], axis=1), 1)
        seq = self._seq
        self._seq = (seq + 1) & 0xFF
        if (lengths == lengths[0]).all():
            return [(np.arange(self.n), self._frames(raw, int(lengths[0]), seq))]
        out = []
        for length in np.unique(lengths).tolist():
            rows = np.flatnonzero(lengths == length)
            out.append((rows, self._frames(raw[rows], length, seq)))
        return out

    @staticmethod
    def _frames(raw: np.ndarray, length: int, seq: int) -> np.ndarray:
        """The frames of payloads raw[:, :length] ((G, 81) uint8), (G, length + FRAME_OVERHEAD) uint8."""
        width = length + FRAME_OVERHEAD
        block = np.empty((len(raw), width), dtype=np.uint8)
        msgid = _CONTROLS.id
        block[:, :HEADER_BYTES] = np.frombuffer(HEADER.pack(MAGIC_V2, length, 0, 0, seq, SOURCE_SYSTEM,
                                                            SOURCE_COMPONENT, msgid & 0xFFFF, msgid >> 16), np.uint8)
        stop = HEADER_BYTES + length
        block[:, HEADER_BYTES:stop] = raw[:, :length]
        block[:, stop:] = crcs(block[:, 1:stop], _CONTROLS.crc_extra).astype("<u2").view(np.uint8).reshape(-1, 2)
        return block
