"""MAVLink framing for the SITL's links: an Encoder (everything sent is MAVLink 2, signed when a key
is set) and a Decoder that never raises and names why it dropped what it dropped.

pymavlink's parser reads MAVLink 1 and 2. With a signing key, only correctly signed MAVLink 2
frames pass; the signature is checked before the replay timestamp is recorded, so a forged frame
cannot move a stream's timestamp (pymavlink records it first), and timestamps are judged per stream
against this machine's clock (_Parser.check_signature).
"""
from __future__ import annotations

import hashlib
import struct
import time
from collections import Counter

from pymavlink.dialects.v20 import common as mavlink2

SIGNING_EPOCH_S = 1420070400  # 2015-01-01, the MAVLink signing timestamp origin (10 us units)


SIGNING_SLACK = 6000 * 1000
"""One minute in the signing timestamp's 10 us units."""


class _Parser(mavlink2.MAVLink):
    def check_signature(self, msgbuf, srcSystem, srcComponent):  # noqa: N803 (pymavlink's names)
        """Signature first, then the replay rule, per stream (link id, system, component): a stream's
        timestamps only go up; a stream's first frame, and any frame, must lie within a minute of
        this machine's own clock (not of the latest timestamp seen, so that one frame with a clock a
        day ahead moves no other stream's limit)."""
        h = hashlib.new("sha256")
        h.update(self.signing.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != msgbuf[-6:]:
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        key = (msgbuf[-13], srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(key)
        if last is not None and timestamp <= last:
            return False
        if abs(timestamp - signing_now()) > SIGNING_SLACK:
            return False
        self.signing.stream_timestamps[key] = timestamp
        return True


def signing_now() -> int:
    """This machine's clock as a signing timestamp (10 us units since 2015-01-01)."""
    return int((max(time.time(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)


def _setup_signing(mav: mavlink2.MAVLink, key: bytes | None, sign_outgoing: bool) -> None:
    if key is None:
        return
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.link_id = 0
    mav.signing.timestamp = signing_now()


def _drop_reason(bad: mavlink2.MAVLink_bad_data) -> str:
    reason = str(bad.reason)
    if reason.startswith("Bad prefix"):
        return "garbage"
    if "CRC" in reason:
        return "bad_crc"
    if "signature" in reason:
        data = bad.data
        signed = len(data) > 2 and data[0] == mavlink2.PROTOCOL_MARKER_V2 and data[2] & mavlink2.MAVLINK_IFLAG_SIGNED
        return "bad_signature" if signed else "unsigned"
    if "length" in reason:
        return "bad_length"
    if "incompat_flags" in reason:
        return "bad_incompat_flags"
    return "malformed"


class Decoder:
    """Datagrams (or stream chunks) in, valid messages out; `drops` counts the rest by reason."""

    def __init__(self, signing_key: bytes | None = None, drops: Counter | None = None):
        self._mav = _Parser(None)
        self._mav.robust_parsing = True
        _setup_signing(self._mav, signing_key, sign_outgoing=False)
        self._unsigned = signing_key is None
        """Without signing, a datagram that is exactly one HIL_ACTUATOR_CONTROLS is read directly."""
        self.drops: Counter[str] = Counter() if drops is None else drops

    def controls(self, data: bytes):
        """(time_usec, controls (a tuple of 16), source system) of a datagram that is exactly one unsigned
        HIL_ACTUATOR_CONTROLS with a good CRC, read without building the message (the lock-step
        hot path); None for anything else, or when signing is on (`decode` then reads it)."""
        if not self._unsigned or (t := _controls_payload(data)) is None:
            return None
        return t[0], t[2:18], data[5]

    def decode(self, data: bytes, datagram: bool = True) -> list:
        """The valid messages in `data`. datagram=True: a frame left incomplete at the end is
        dropped as 'truncated' (UDP); False: it waits for the next chunk (TCP)."""
        mav = self._mav
        if datagram and self._unsigned and (controls := _controls_frame(data)) is not None:
            return [controls]
        out = []
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # pymavlink raising on hostile input must not stop the link
            msgs = []
            self.drops["malformed"] += 1
            self._clear()
        for m in msgs:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                self.drops[_drop_reason(m)] += 1
            elif isinstance(m, mavlink2.MAVLink_unknown):
                self.drops["unknown_id"] += 1
            else:
                out.append(m)
        if datagram and mav.buf_len() > 0:
            self.drops["truncated"] += 1
            self._clear()
        return out

    def _clear(self) -> None:
        mav = self._mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False


_CONTROLS = mavlink2.MAVLink_hil_actuator_controls_message
_CONTROLS_SIZE = _CONTROLS.unpacker.size
_CONTROLS_EXTRA = bytes((_CONTROLS.crc_extra,))
_CONTROLS_ID = bytes((_CONTROLS.id & 0xFF, _CONTROLS.id >> 8 & 0xFF, _CONTROLS.id >> 16))


def _controls_payload(data: bytes):
    """HIL_ACTUATOR_CONTROLS' fields in wire order (time_usec, flags, controls[16], mode) of a
    datagram that is exactly one unsigned MAVLink 2 frame of it with a good CRC; None otherwise."""
    n = len(data)
    if n < 13 or data[0] != mavlink2.PROTOCOL_MARKER_V2 or data[2] or n != data[1] + 12 \
            or data[1] > _CONTROLS_SIZE or data[7:10] != _CONTROLS_ID:
        return None
    if _crc(data[1:-2] + _CONTROLS_EXTRA, CRC_START) != data[-2] | data[-1] << 8:
        return None
    return _CONTROLS.unpacker.unpack(data[10:-2] + _ZEROS[n - 12])   # the payload untrimmed


def _controls_frame(data: bytes):
    """A datagram that is exactly one unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS frame with a good
    CRC, decoded into the message pymavlink's parser would give (fields, header, frame bytes);
    None for anything else, which that parser then reads."""
    t = _controls_payload(data)
    if t is None:
        return None
    msgbuf = bytearray(data)
    fields = _CONTROLS_ATTRIBUTES.copy()
    fields["_header"] = mavlink2.MAVLink_header(_CONTROLS.id, 0, data[3], data[1], data[4], data[5], data[6])
    fields["_msgbuf"] = msgbuf
    fields["_payload"] = msgbuf[6:-2]
    fields["_crc"] = data[-2] | data[-1] << 8
    fields["time_usec"], fields["flags"], fields["controls"], fields["mode"] = t[0], t[1], list(t[2:18]), t[18]
    m = _new_object(_CONTROLS)
    m.__dict__ = fields
    return m


_new_object = object.__new__
_ZEROS = [bytes(_CONTROLS_SIZE - n) for n in range(_CONTROLS_SIZE + 1)]
_CONTROLS_ATTRIBUTES = {k: v for k, v in vars(_CONTROLS(0, [0.0] * 16, 0, 0)).items()
                        if k not in ("_header", "_msgbuf", "_payload", "_crc")}
"""What pymavlink's constructor sets that is the same for every HIL_ACTUATOR_CONTROLS (its type,
field names, not signed): `_controls_frame` builds the message pymavlink would, attribute for
attribute, without running its constructor (half the cost of a frame's decoding)."""


def _payload_packer(cls):
    """payload(msg) -> bytes for a pymavlink message class: its wire fields in wire order through
    its own struct, arrays spread, char arrays from pymavlink's `_<name>_raw` bytes (as its own
    pack() does). Generated once per class, as pymavlink generates its pack methods."""
    args = []
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
        if cls.fieldtypes[cls.fieldnames.index(name)] == "char":
            args.append(f"m._{name}_raw")
        else:
            args.append(f"*m.{name}" if n else f"m.{name}")
    ns = {"pack": cls.unpacker.pack}
    exec(f"def payload(m):\n    return pack({', '.join(args)})\n", ns)  # from the class's field list only
    return ns["payload"]


Packed = tuple[int, int, bytes]
"""A message whose payload is already packed: a plain tuple (message id, crc_extra, its fields in
wire order, untrimmed), for Encoder beside pymavlink's messages: the state bundle is packed so
(sitl.bundle); a plain tuple, since one is made for every message of every frame."""


class Encoder:
    """Messages out as MAVLink 2 frames from (sysid, compid), signed when a key is given.

    Byte for byte what pymavlink's `msg.pack(mav)` writes (trailing zeros of the payload cut,
    CRC with the message's crc_extra, signature of SHA-256 over secret + frame), assembled without
    pymavlink's per-frame objects: the state bundle is the SITL's hot path. A message is a
    pymavlink message or a Packed tuple."""

    _HEADER = struct.Struct("<BBBBBBHB")
    """The header after the magic byte: len, incompat and compat flags, seq, sysid, compid, msgid."""

    def __init__(self, sysid: int, compid: int = 1, signing_key: bytes | None = None):
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self._key = signing_key
        holder = mavlink2.MAVLink(None)
        _setup_signing(holder, signing_key, sign_outgoing=True)
        self.signing = holder.signing
        """pymavlink's signing state: link id and the next outgoing timestamp (10 us units since 2015)."""
        self._packers: dict[type, object] = {}

    def encode(self, msg) -> bytes:
        return self.encode_all((msg,))

    def encode_all(self, msgs) -> bytes:
        """The frames of `msgs`, one after the other (one datagram: the state bundle). A message
        that cannot be packed raises (struct.error, ...) and nothing is taken from the sequence."""
        parts, seq, sysid, compid = [], self.seq, self.sysid, self.compid
        signed = self._key is not None
        header_of = self._HEADER.pack
        for msg in msgs:
            if type(msg) is tuple:
                msg_id, crc_extra, payload = msg
            else:
                msg_id, crc_extra, payload = self._fields(msg)
            payload = payload.rstrip(b"\0") or b"\0"
            body = header_of(len(payload), signed, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16) + payload
            seq = (seq + 1) & 0xFF
            frame = _MAGIC + body + _CRC16.pack(_crc(body + _CRC_EXTRA[crc_extra], CRC_START))
            parts.append(self._signed(frame) if signed else frame)
        self.seq = seq
        return b"".join(parts)

    def _fields(self, msg) -> tuple[int, int, bytes]:
        """(id, crc_extra, untrimmed payload) of a pymavlink message."""
        cls = type(msg)
        packer = self._packers.get(cls)
        if packer is None:
            packer = self._packers[cls] = _payload_packer(cls)
        return cls.id, cls.crc_extra, packer(msg)

    def _signed(self, frame: bytes) -> bytes:
        """frame + its signature: link id, timestamp (48 bits), SHA-256 of secret + frame (6 bytes)."""
        sig = self.signing
        frame += struct.pack("<BQ", sig.link_id, sig.timestamp)[:7]
        sig.timestamp += 1
        return frame + hashlib.sha256(self._key + frame).digest()[:6]


_CRC_EXTRA = [bytes((i,)) for i in range(256)]
_MAGIC = bytes((mavlink2.PROTOCOL_MARKER_V2,))
_CRC16 = struct.Struct("<H")


CRC_START = 0xFFFF


def _x25_continued(data: bytes, crc: int) -> int:
    x25 = mavlink2.x25crc()
    x25.crc = crc
    x25.accumulate(data)
    return x25.crc


_crc = mavlink2.mcrf4xx or _x25_continued
"""_crc(data, crc): CRC-16/MCRF4XX (X.25) as MAVLink computes it, of `data` continued from `crc`
(CRC_START for a frame's first bytes); pymavlink's fastcrc when installed."""
