"""The lock-step bundles of a MAVLink tlog, decoded into frames for the fits (docs/sitl.md section 3).

A bundle of t_k is LOCAL_POSITION_NED, ATTITUDE_QUATERNION, ACTUATOR_OUTPUT_STATUS, then
HIL_STATE_QUATERNION, all of that time (wire.bundle decodes it). Its ACTUATOR_OUTPUT_STATUS carries the voltages held over
t_(k-1)..t_k and its accelerations the specific force averaged over that frame: both belong to the
frame that *ends* at t_k. Repeated bundles (re-sent answers: same time, same state) are kept
once. Time going back, or the same time with another state, is a reset, a step of more than one
frame a gap: either ends a segment, and frames are only paired within a segment (never across a
gap, never interpolated). Everything is converted to the
model's frames (world ENU, body FLU) with vehicle.frames, float64 of the float32/int16 values.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

from wire import bundle as wire_bundle

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)



class LogError(ValueError):
    """A log from which nothing can be identified; the message says why."""


@dataclass(frozen=True)
class Segment:
    """Consecutive bundles t_0 .. t_K, one frame dt apart: row k is the state of t_k; volts_v[k] and
    accel_flu_mps2[k] belong to the frame t_(k-1)..t_k (row 0's to the frame before the segment)."""

    t_us: np.ndarray            # (K + 1,)
    pos_enu_m: np.ndarray       # (K + 1, 3)
    vel_enu_mps: np.ndarray     # (K + 1, 3)
    quat_wxyz: np.ndarray       # (K + 1, 4) ENU<-FLU, normalised
    rates_flu: np.ndarray       # (K + 1, 3) rad/s
    rotor_radps: np.ndarray     # (K + 1, rotors)
    volts_v: np.ndarray         # (K + 1, rotors)
    accel_flu_mps2: np.ndarray  # (K + 1, 3) from the int16 mG fields


@dataclass(frozen=True)
class Log:
    path: str
    dt_s: float
    segments: tuple[Segment, ...]
    duplicates: int             # repeated bundles dropped
    gaps: int                   # forward jumps of more than one frame
    resets: int                 # times going back
    controls: dict              # t_us -> the 16 float32 controls sent with time_usec = t_us (last one)

    @property
    def n_frames(self) -> int:
        return sum(len(s.t_us) - 1 for s in self.segments)


def _row(b: wire_bundle.Bundle) -> tuple:
    q = np.array(b.quat_wxyz_enu_flu)
    return (b.t_us, b.pos_enu_m, b.vel_enu_mps, q / np.linalg.norm(q), b.rates_radps_flu, b.rotor_radps, b.volts_v,
            b.accel_flu_mps2)


def _open(path: str):
    """The tlog at `path` opened as a log (never as a serial port or a memory-mapped log, which
    mavutil picks by the name); LogError when it is no readable regular file."""
    if not os.path.exists(path):
        raise LogError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise LogError(f"{path}: not a regular file")
    mavutil.set_dialect("common")
    try:
        return mavutil.mavlogfile(str(path), robust_parsing=True)
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror or e}") from None


def _messages(mlog, types: list):
    """The log's messages of `types` until its end, or until a frame pymavlink cannot take (a log
    cut in the middle of a frame ends there)."""
    while True:
        try:
            m = mlog.recv_match(type=types)
        except (AttributeError, IndexError, ValueError, struct.error):
            return
        if m is None:
            return
        yield m


def bundles(path: str) -> tuple[list, dict]:
    """(the complete bundles in log order as rows of _row, {t_us: controls sent}) of a tlog."""
    mlog = _open(str(path))
    parts: dict = {}
    rows, controls = [], {}
    types = [*wire_bundle.MESSAGES, "HIL_ACTUATOR_CONTROLS"]
    for m in _messages(mlog, types):
        kind = m.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            controls[m.time_usec] = tuple(m.controls)
        elif kind != wire_bundle.CLOSING:
            parts[kind] = m
        else:
            b = wire_bundle.decode(parts, m)
            if b is not None:
                rows.append(_row(b))
            parts = {}
    mlog.close()
    return rows, controls


def read(path: str) -> Log:
    """The log's segments; LogError when the file is no log, holds no lock-step bundle, no two
    consecutive ones, or a bundle with a non-finite value."""
    rows, controls = bundles(path)
    if not rows:
        raise LogError(f"{path}: no lock-step bundle (LOCAL_POSITION_NED, ATTITUDE_QUATERNION, "
                       "ACTUATOR_OUTPUT_STATUS, then HIL_STATE_QUATERNION of the same time): nothing can be "
                       "identified; record the SITL's own --tlog or a lock-step client's")
    bad = [r[0] for r in rows if not all(np.all(np.isfinite(v)) for v in r[1:])]
    if bad:
        raise LogError(f"{path}: {len(bad)} bundles hold non-finite values (NaN or inf), the first at "
                       f"t = {bad[0]} us: nothing is identified from such a log")
    t = np.array([r[0] for r in rows], dtype=np.int64)
    steps = np.diff(t)
    forward = steps[steps > 0]
    if forward.size == 0:
        raise LogError(f"{path}: {len(rows)} bundles but time never advances: no frame to identify from")
    dt_us = int(np.median(forward))
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(a, b))
    keep = [True] + [not (s == 0 and same(a, b)) for s, a, b in zip(steps, rows, rows[1:])]
    duplicates = len(rows) - sum(keep)                  # a re-sent bundle (same time, same state) is kept once
    rows = [r for r, k in zip(rows, keep) if k]
    t = t[np.array(keep)]
    steps = np.diff(t)
    breaks = np.flatnonzero(steps != dt_us) + 1           # a reset (time back or the same) or a gap
    segments = []
    for lo, hi in zip(np.concatenate([[0], breaks]), np.concatenate([breaks, [len(rows)]])):
        if hi - lo >= 2:
            cols = list(zip(*rows[lo:hi]))
            segments.append(Segment(*(np.array(c, dtype=np.int64 if i == 0 else float) for i, c in enumerate(cols))))
    if not segments:
        raise LogError(f"{path}: no two consecutive bundles one frame ({dt_us} us) apart: every frame is "
                       "cut by a gap or a reset")
    return Log(str(path), dt_us * 1e-6, tuple(segments), duplicates, int((steps > dt_us).sum()),
               int((steps <= 0).sum()), controls)
