"""MAVLink messages of the vehicle's state (NED/FRD, docs/model.md section 1, via vehicle.frames only).

`packed_bundle` (the links' hot path) and `state_bundle` (the same as pymavlink messages) are the
lock-step bundle of t_k as the wire contract (wire.bundle) lays it out: LOCAL_POSITION_NED,
ATTITUDE_QUATERNION, ACTUATOR_OUTPUT_STATUS, HIL_STATE_QUATERNION, from one statement of their
fields (`bundle_values`). `packed_bundles` packs the bundles of many vehicles stepped together (a
fleet's batch core) at once with numpy, from the same statement over arrays: the same bytes.
time_boot_ms fields carry sim time (t_k in ms, truncated); time_usec fields t_k in us.

Units on the wire: HIL_STATE_QUATERNION lat/lon degE7, alt mm above mean sea level, velocities
cm/s, accelerations mG (the body specific force, 1 mG = 9.80665e-3 m/s^2, as the MAVLink message
definition says); integer fields are rounded and saturated to their type's range.
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from vehicle import frames
from wire import bundle as wire_bundle
from wire.bundle import G0_MPS2, actuator_outputs

from .geo import Home
from .mavio import Packed

I16 = (-32768, 32767)
I32 = (-2 ** 31, 2 ** 31 - 1)
U16 = (0, 65535)


def saturate(x: float, lim: tuple[int, int]) -> int:
    """x rounded and saturated to [lo, hi]; NaN -> 0."""
    lo, hi = lim
    if lo < x < hi:   # the common case first (False for NaN)
        return round(x)
    return 0 if x != x else lo if x <= lo else hi


def saturate_array(x, lim: tuple[int, int]):
    """`saturate` of each element of the float array x (round half to even, as round() does)."""
    lo, hi = lim   # integers: rint(x) of x inside (lo, hi) stays inside [lo, hi]
    return np.where(x == x, np.minimum(np.maximum(np.rint(x), lo), hi), 0.0)


class VehicleState:
    """The state of t_k in MAVLink's frames and units, computed once per frame."""

    __slots__ = ("t_us", "time_boot_ms", "pos_ned_m", "vel_ned_mps", "quat_ned_frd", "rates_frd_radps",
                 "accel_frd_mps2", "volts_v", "rotor_radps", "lat_deg", "lon_deg", "alt_m", "_sim", "_euler")

    def __init__(self, sim, home: Home, projection):
        self._sim = sim
        self._euler = None
        _convert(self, sim)
        n, e, d = self.pos_ned_m
        self.lat_deg, self.lon_deg = projection.reproject(n, e) if math.isfinite(n + e) else (math.nan, math.nan)
        self.alt_m = home.alt_m - d

    @property
    def euler_ned_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) NED/FRD, computed on first use (the bundle does not need it)."""
        if self._euler is None:
            self._euler = tuple(float(a) for a in frames.euler_enu_to_ned(*self._sim.euler_rad))
        return self._euler


class VehicleStates:
    """The states of t_k of many vehicles stepped together (a batch vehicle.Simulation, its views
    (n,) arrays) in MAVLink's frames and units: VehicleState's fields as arrays (times shared),
    each vehicle's latitude and longitude from its own home, as VehicleState computes them."""

    def __init__(self, batch, homes, projections):
        _convert(self, batch)
        n, e, d = self.pos_ned_m
        lat_lon = [p.reproject(a, b) if math.isfinite(a + b) else (math.nan, math.nan)
                   for p, a, b in zip(projections, n.tolist(), e.tolist())]
        self.lat_deg, self.lon_deg = np.array(lat_lon, dtype=float).reshape(-1, 2).T
        self.alt_m = np.array([h.alt_m for h in homes], dtype=float) - d


def _convert(s, sim) -> None:
    """The fields of `s` that are the state's own, converted to NED/FRD (floats or arrays)."""
    s.t_us = sim.t_us
    s.time_boot_ms = (s.t_us // 1000) & 0xFFFFFFFF
    s.pos_ned_m = frames.enu_to_ned(sim.pos_enu_m)
    s.vel_ned_mps = frames.enu_to_ned(sim.vel_enu_mps)
    s.quat_ned_frd = frames.quat_enu_flu_to_ned_frd(sim.quat_wxyz_enu_flu)
    s.rates_frd_radps = frames.flu_to_frd(sim.rates_radps_flu)
    s.accel_frd_mps2 = frames.flu_to_frd(sim.specific_force_flu)
    s.volts_v = tuple(sim.volts_v)
    s.rotor_radps = tuple(sim.rotor_radps)


BUNDLE_CLASSES = (mavlink2.MAVLink_local_position_ned_message, mavlink2.MAVLink_attitude_quaternion_message,
                  mavlink2.MAVLink_actuator_output_status_message, mavlink2.MAVLink_hil_state_quaternion_message)
"""The bundle's messages in wire.bundle's order; their constructors take the fields in wire order."""
assert tuple(c.msgname for c in BUNDLE_CLASSES) == wire_bundle.MESSAGES
assert all(list(c.fieldnames) == list(c.ordered_fieldnames) for c in BUNDLE_CLASSES)
_PACKERS = tuple((c.id, c.crc_extra, c.unpacker.pack) for c in BUNDLE_CLASSES)


def bundle_values(s: VehicleState, saturate=saturate, sqrt=math.sqrt) -> tuple[tuple, tuple, tuple, tuple]:
    """The fields of the four messages of the bundle of t_k, each message's in wire order with its
    arrays spread (as its struct packs them). With saturate_array and np.sqrt, of VehicleStates:
    each field a (n,) array or a value shared by all."""
    vx, vy, vz = s.vel_ned_mps
    q0, q1, q2, q3 = s.quat_ned_frd
    p, qr, r = s.rates_frd_radps
    ax, ay, az = s.accel_frd_mps2
    ax, ay, az = ax / G0_MPS2 * 1000.0, ay / G0_MPS2 * 1000.0, az / G0_MPS2 * 1000.0
    speed_cms = saturate(sqrt(vx * vx + vy * vy + vz * vz) * 100.0, U16)
    active, actuator = actuator_outputs(s.volts_v, s.rotor_radps)
    t_ms = s.time_boot_ms
    return ((t_ms, *s.pos_ned_m, vx, vy, vz),
            (t_ms, q0, q1, q2, q3, p, qr, r, 0.0, 0.0, 0.0, 0.0),
            (s.t_us, active, *actuator),
            (s.t_us, q0, q1, q2, q3, p, qr, r,
             saturate(s.lat_deg * 1e7, I32), saturate(s.lon_deg * 1e7, I32), saturate(s.alt_m * 1000.0, I32),
             saturate(vx * 100.0, I16), saturate(vy * 100.0, I16), saturate(vz * 100.0, I16), speed_cms, speed_cms,
             saturate(ax, I16), saturate(ay, I16), saturate(az, I16)))


def packed_bundle(s: VehicleState) -> list[Packed]:
    """The lock-step bundle of t_k, packed: what the links send every frame (sitl.mavio.Encoder
    frames it byte for byte as pymavlink frames state_bundle's messages)."""
    return [(msg_id, crc_extra, pack(*values)) for (msg_id, crc_extra, pack), values
            in zip(_PACKERS, bundle_values(s))]


def _record_dtype(fmt: str) -> np.dtype:
    """A numpy record laid out as the little-endian struct format `fmt` (no padding), one field per
    value with arrays spread: its bytes are what struct.pack(fmt, *values) gives."""
    fields, count = [], ""
    for c in fmt.lstrip("<"):
        if c.isdigit():
            count += c
            continue
        fields += [np.dtype(c).newbyteorder("<")] * int(count or 1)
        count = ""
    return np.dtype({"names": [f"f{i}" for i in range(len(fields))], "formats": fields})


_RECORDS = tuple((c.id, c.crc_extra, _record_dtype(c.unpacker.format)) for c in BUNDLE_CLASSES)
assert all(d.itemsize == c.unpacker.size for (_, _, d), c in zip(_RECORDS, BUNDLE_CLASSES))


def packed_bundles(s: VehicleStates) -> list[list[Packed]]:
    """The lock-step bundle of t_k of each vehicle of `s`, packed: per vehicle what packed_bundle
    gives for its VehicleState, byte for byte, for every state within the core's finite range
    (sitl.core.STATE_LIMIT: its floats fit float32; for one beyond, struct refuses to pack and
    numpy gives inf: such a vehicle is held, and its bundle comes from packed_bundle)."""
    n = len(s.alt_m)
    payloads = []
    with np.errstate(all="ignore"):   # a held vehicle's values (not used) may not fit
        for (_, _, dtype), values in zip(_RECORDS, bundle_values(s, saturate_array, np.sqrt)):
            record = np.empty(n, dtype)
            for name, value in zip(dtype.names, values):
                record[name] = value
            payloads.append(record.view(np.dtype((np.void, dtype.itemsize))).tolist())   # bytes, one a vehicle
    (i0, x0, _), (i1, x1, _), (i2, x2, _), (i3, x3, _) = _RECORDS
    return [[(i0, x0, p0), (i1, x1, p1), (i2, x2, p2), (i3, x3, p3)] for p0, p1, p2, p3 in zip(*payloads)]


def state_bundle(s: VehicleState) -> list:
    """The four messages of the lock-step bundle of t_k, in order, as pymavlink messages."""
    out = []
    for cls, values in zip(BUNDLE_CLASSES, bundle_values(s)):
        args, i = [], 0
        for n in cls.array_lengths:
            args.append(list(values[i:i + n]) if n else values[i])
            i += n or 1
        out.append(cls(*args))
    return out


def attitude(s: VehicleState):
    roll, pitch, yaw = s.euler_ned_rad
    p, q, r = s.rates_frd_radps
    return mavlink2.MAVLink_attitude_message(s.time_boot_ms, roll, pitch, yaw, p, q, r)


def local_position_ned(s: VehicleState):
    x, y, z = s.pos_ned_m
    vx, vy, vz = s.vel_ned_mps
    return mavlink2.MAVLink_local_position_ned_message(s.time_boot_ms, x, y, z, vx, vy, vz)


def global_position_int(s: VehicleState, home: Home):
    """Altitudes in mm (MSL and above home), velocities cm/s NED, heading cdeg in [0, 36000)."""
    vx, vy, vz = s.vel_ned_mps
    yaw = s.euler_ned_rad[2]
    hdg = saturate(math.degrees(yaw) % 360.0 * 100.0, U16) % 36000 if math.isfinite(yaw) else 65535
    return mavlink2.MAVLink_global_position_int_message(
        s.time_boot_ms, saturate(s.lat_deg * 1e7, I32), saturate(s.lon_deg * 1e7, I32),
        saturate(s.alt_m * 1000.0, I32), saturate((s.alt_m - home.alt_m) * 1000.0, I32),
        saturate(vx * 100.0, I16), saturate(vy * 100.0, I16), saturate(vz * 100.0, I16), hdg)


# --- the battery (docs/model.md section 15; only with the battery on) ---------------------------

U16_UNKNOWN = 65535
I8 = (-128, 127)


class BatteryReading:
    """The pack at t_k in MAVLink's units: terminal voltage mV, current cA, consumed mAh, remaining
    % and the per-cell voltage mV (all cells taken equal), whether it is at or below its cutoff."""

    __slots__ = ("volts_v", "amps_a", "soc", "consumed_mah", "left_mah", "remaining_pct", "cells", "below_cutoff")

    def __init__(self, sim):
        self.volts_v, self.amps_a, self.soc = (float(x) for x in sim.battery)
        b = sim.params.battery
        self.consumed_mah = float(sim.battery_consumed_mah)
        self.left_mah = max(0.0, self.soc) * b.capacity_mah
        self.remaining_pct = min(100.0, max(0.0, 100.0 * self.soc))
        self.cells = b.cells
        self.below_cutoff = self.volts_v <= b.cutoff_cell_v * b.cells


def battery_reading(sim) -> BatteryReading | None:
    return None if sim.battery is None else BatteryReading(sim)


def sys_status_battery(r: BatteryReading | None) -> tuple[int, int, int]:
    """SYS_STATUS (voltage_battery mV, current_battery cA, battery_remaining %); unknown without a battery."""
    if r is None:
        return U16_UNKNOWN, -1, -1
    return (saturate(r.volts_v * 1000.0, (0, U16_UNKNOWN - 1)), saturate(r.amps_a * 100.0, I16),
            saturate(r.remaining_pct, I8))


def battery_status(r: BatteryReading):
    """BATTERY_STATUS of the pack: per-cell voltages (cells 1-10, then voltages_ext for 11-14),
    current cA, consumed mAh, remaining %, time remaining at the present current, charge state."""
    cell_mv = saturate(r.volts_v / r.cells * 1000.0, (0, U16_UNKNOWN - 1))
    cells = [cell_mv] * min(r.cells, 10) + [U16_UNKNOWN] * (10 - min(r.cells, 10))
    ext = [cell_mv] * max(0, r.cells - 10) + [0] * (4 - max(0, r.cells - 10))
    time_s = saturate(r.left_mah * 3.6 / r.amps_a, I32) if r.amps_a > 0.0 and r.left_mah > 0.0 else 0
    state = (mavlink2.MAV_BATTERY_CHARGE_STATE_CRITICAL if r.below_cutoff
             else mavlink2.MAV_BATTERY_CHARGE_STATE_LOW if r.remaining_pct < 20.0
             else mavlink2.MAV_BATTERY_CHARGE_STATE_OK)
    return mavlink2.MAVLink_battery_status_message(
        0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO, 32767, cells,
        saturate(r.amps_a * 100.0, I16), saturate(r.consumed_mah, I32), -1, saturate(r.remaining_pct, I8),
        time_s, state, ext)
