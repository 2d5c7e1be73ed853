"""The lock-step state bundle: which messages, in which order, what ACTUATOR_OUTPUT_STATUS carries,
and when four messages form one bundle (docs/sitl.md section 3).

The bundle of t_k is LOCAL_POSITION_NED, ATTITUDE_QUATERNION, ACTUATOR_OUTPUT_STATUS, then
HIL_STATE_QUATERNION (the last one closes it). time_boot_ms fields carry t_k in ms (truncated),
time_usec fields t_k in us: `same_time` is the rule that the four messages are of one t_k.

ACTUATOR_OUTPUT_STATUS.actuator carries the motor voltages [V] of the frame that ended at t_k in
[0:n] and the rotor speeds [rad/s] at t_k in [n:2n], n the airframe's rotor count, the rest 0;
its `active` bitmask has the 2n lowest bits set, so a reader learns n from the message
(`rotor_count`). HIL_STATE_QUATERNION's accelerations are the body specific force in mG
(1 mG = G0_MPS2 / 1000 m/s^2).

`decode` gives a bundle back in the model's frames (world ENU, body FLU, vehicle.frames), float64
of the float32/int16 values. The SITL encodes with `actuator_outputs`, its clients decode here.
"""
from __future__ import annotations

from dataclasses import dataclass

from vehicle import frames

G0_MPS2 = 9.80665
"""Standard gravity: 1 mG = G0_MPS2 / 1000 m/s^2."""
MG_MPS2 = G0_MPS2 / 1000.0
"""1 mG of HIL_STATE_QUATERNION's accelerations, m/s^2."""
PARTS = ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ACTUATOR_OUTPUT_STATUS")
"""The messages before the one that closes a bundle, in order."""
CLOSING = "HIL_STATE_QUATERNION"
MESSAGES = (*PARTS, CLOSING)
ACTUATOR_SLOTS = 32
"""ACTUATOR_OUTPUT_STATUS.actuator's length: at most 16 rotors."""


def actuator_outputs(volts_v, rotor_radps) -> tuple[int, list[float]]:
    """(active bitmask, the 32 actuator values) of ACTUATOR_OUTPUT_STATUS: volts then speeds."""
    values = [*volts_v, *rotor_radps]
    return (1 << len(values)) - 1, values + [0.0] * (ACTUATOR_SLOTS - len(values))


def rotor_count(active: int) -> int:
    """The rotor count an ACTUATOR_OUTPUT_STATUS's `active` bitmask says (half its set bits)."""
    return bin(active & 0xFFFFFFFF).count("1") // 2


def split_actuators(aos) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(volts_v, rotor_radps) of an ACTUATOR_OUTPUT_STATUS, as floats."""
    n = rotor_count(aos.active)
    values = [float(v) for v in aos.actuator[:2 * n]]
    return tuple(values[:n]), tuple(values[n:])


def same_time(lpn, att, aos, hsq) -> bool:
    """Whether the three parts (any may be None) are of the closing message's time."""
    t_ms = hsq.time_usec // 1000
    return (lpn is not None and att is not None and aos is not None and lpn.time_boot_ms == t_ms
            and att.time_boot_ms == t_ms and aos.time_usec == hsq.time_usec)


@dataclass(frozen=True)
class Bundle:
    """One decoded bundle of t_k: world ENU, body FLU, SI units."""

    t_us: int
    pos_enu_m: tuple[float, float, float]
    vel_enu_mps: tuple[float, float, float]
    quat_wxyz_enu_flu: tuple[float, float, float, float]
    """As sent (float32 components, not renormalised)."""
    rates_radps_flu: tuple[float, float, float]
    volts_v: tuple[float, ...]
    """The voltages of the frame that ended at t_k, one per rotor, V."""
    rotor_radps: tuple[float, ...]
    accel_flu_mps2: tuple[float, float, float]
    """The specific force averaged over the frame that ended at t_k (from the int16 mG fields)."""


def decode(parts: dict, hsq) -> Bundle | None:
    """The bundle closed by `hsq` (HIL_STATE_QUATERNION) from `parts` ({type name: message} of the
    PARTS received before it); None unless all three are there and of its time."""
    lpn, att, aos = (parts.get(k) for k in PARTS)
    if not same_time(lpn, att, aos, hsq):
        return None
    volts_v, rotor_radps = split_actuators(aos)
    return Bundle(
        t_us=hsq.time_usec,
        pos_enu_m=frames.ned_to_enu((float(lpn.x), float(lpn.y), float(lpn.z))),
        vel_enu_mps=frames.ned_to_enu((float(lpn.vx), float(lpn.vy), float(lpn.vz))),
        quat_wxyz_enu_flu=frames.quat_ned_frd_to_enu_flu(tuple(float(q) for q in (att.q1, att.q2, att.q3, att.q4))),
        rates_radps_flu=frames.frd_to_flu((float(att.rollspeed), float(att.pitchspeed), float(att.yawspeed))),
        volts_v=volts_v, rotor_radps=rotor_radps,
        accel_flu_mps2=frames.frd_to_flu(tuple(MG_MPS2 * a for a in (hsq.xacc, hsq.yacc, hsq.zacc))))
