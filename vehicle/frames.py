"""Every frame conversion of the project (docs/model.md section 1) and the quaternion helpers.

World frames: ENU (the model's, z up) and NED (MAVLink's). Body frames: FLU (the model's) and FRD
(MAVLink's). Quaternions are (w, x, y, z) and rotate body vectors into the world frame. Euler
angles are Z-Y-X (roll, pitch, yaw), radians.

Each function works component-wise on floats or on numpy arrays of equal shape, and returns
tuples of components; `*_arr` helpers take and return stacked numpy arrays (..., 3) or (..., 4).
Nothing else in the project converts frames by hand.
"""
from __future__ import annotations

import math

import numpy as np

_S = math.sqrt(0.5)


class _FloatMath:
    """The few numpy functions used here, for plain floats (numpy's cost ~1 us a call on a float)."""

    sin, cos, sqrt, arctan2, arcsin = math.sin, math.cos, math.sqrt, math.atan2, math.asin

    @staticmethod
    def clip(x, lo, hi):
        return min(max(x, lo), hi)


def _lib(x):
    """math for a float, numpy for an array."""
    return _FloatMath if isinstance(x, (float, int)) else np


# --- quaternion helpers ------------------------------------------------------------------------

def quat_mul(a, b):
    """Hamilton product a * b of two (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_conj(q):
    w, x, y, z = q
    return (w, -x, -y, -z)


def quat_normalise(q):
    """q / |q|."""
    w, x, y, z = q
    n = _lib(w).sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def quat_rotate(q, v):
    """R(q) v: a body vector expressed in the world frame."""
    w, x, y, z = q
    vx, vy, vz = v
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    cx = y * vz - z * vy
    cy = z * vx - x * vz
    cz = x * vy - y * vx
    return (vx + 2.0 * (w * cx + y * cz - z * cy),
            vy + 2.0 * (w * cy + z * cx - x * cz),
            vz + 2.0 * (w * cz + x * cy - y * cx))


def quat_rotate_inverse(q, v):
    """R(q)^T v: a world vector expressed in the body frame."""
    return quat_rotate(quat_conj(q), v)


def euler_to_quat(roll, pitch, yaw):
    """Z-Y-X Euler angles (rad) to the quaternion Rz(yaw) Ry(pitch) Rx(roll)."""
    m = _lib(roll)
    cr, sr = m.cos(0.5 * roll), m.sin(0.5 * roll)
    cp, sp = m.cos(0.5 * pitch), m.sin(0.5 * pitch)
    cy, sy = m.cos(0.5 * yaw), m.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quat_to_euler(q):
    """Quaternion to Z-Y-X Euler angles (roll, pitch, yaw), rad; pitch in [-pi/2, pi/2]."""
    w, x, y, z = q
    m = _lib(w)
    roll = m.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = m.arcsin(m.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = m.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def wrap_pi(angle):
    """Angle wrapped into [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


# --- ENU/FLU <-> NED/FRD ------------------------------------------------------------------------

def enu_to_ned(v):
    """Position, velocity or acceleration: ENU (e, n, u) -> NED (n, e, d)."""
    e, n, u = v
    return (n, e, -u)


def ned_to_enu(v):
    n, e, d = v
    return (e, n, -d)


def flu_to_frd(v):
    """Body rates, specific force or any body vector: FLU -> FRD."""
    f, l, u = v
    return (f, -l, -u)


frd_to_flu = flu_to_frd  # the map is its own inverse


def quat_enu_flu_to_ned_frd(q):
    """q_NED<-FRD = q_NED<-ENU * q * q_FLU<-FRD, q_NED<-ENU = (0, s, s, 0), q_FLU<-FRD = (0, 1, 0, 0),
    s = 1/sqrt(2); written out (the sign of a quaternion is immaterial, the result has w >= 0 for
    the level vehicle)."""
    w, x, y, z = q
    return (_S * (w + z), _S * (x + y), _S * (x - y), _S * (w - z))


quat_ned_frd_to_enu_flu = quat_enu_flu_to_ned_frd  # also its own inverse


def euler_enu_to_ned(roll, pitch, yaw):
    """roll_NED = roll, pitch_NED = -pitch, yaw_NED = pi/2 - yaw (wrapped to [-pi, pi))."""
    return roll, -pitch, wrap_pi(0.5 * np.pi - yaw)


euler_ned_to_enu = euler_enu_to_ned  # also its own inverse (up to the wrap)


# --- compass bearings ---------------------------------------------------------------------------

def wind_from_bearing_to_enu(speed, from_deg):
    """The air's velocity (ENU, same unit as speed) of a wind of `speed` that comes FROM the bearing
    from_deg (clockwise from north, as ArduPilot's SIM_WIND_DIR): it blows towards from_deg + 180,
    so 0 deg (from the north) is (0, -speed, 0) and 90 deg (from the east) is (-speed, 0, 0)."""
    b = math.radians(from_deg)
    return (-speed * math.sin(b), -speed * math.cos(b), 0.0)
