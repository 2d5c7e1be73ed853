"""ArduPilot's servo packets (its SITL JSON backend, SIM_JSON): little-endian
{uint16 magic, uint16 frame_rate [Hz], uint32 frame_count, uint16 pwm[N] [us]}, magic 18458 with
16 channels (40 bytes) or 29569 with 32 (72 bytes, SERVO_32_ENABLE 1). pwm[n - 1] is SERVOn."""
from __future__ import annotations

import struct
from typing import NamedTuple

MAGIC_16 = 18458
MAGIC_32 = 29569
LAYOUTS = {MAGIC_16: struct.Struct("<HHI16H"), MAGIC_32: struct.Struct("<HHI32H")}
HEADER_BYTES = 8


class ServoPacket(NamedTuple):
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


class BadPacket(ValueError):
    """A datagram that is no servo packet; `reason` names the drop counter: short, bad_magic, bad_length."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def parse(data: bytes) -> ServoPacket:
    if len(data) < HEADER_BYTES:
        raise BadPacket("short")
    layout = LAYOUTS.get(data[0] | data[1] << 8)
    if layout is None:
        raise BadPacket("bad_magic")
    if len(data) != layout.size:
        raise BadPacket("short" if len(data) < layout.size else "bad_length")
    _, rate, count, *pwm = layout.unpack(data)
    return ServoPacket(rate, count, tuple(pwm))


def pack(frame_rate_hz: int, frame_count: int, pwm_us, magic: int = MAGIC_16) -> bytes:
    """The packet ArduPilot would send (for tests and the benchmark); pwm padded with zeros."""
    layout = LAYOUTS[magic]
    n = layout.size // 2 - 4
    pwm = list(pwm_us)[:n]
    return layout.pack(magic, frame_rate_hz, frame_count, *pwm, *[0] * (n - len(pwm)))
