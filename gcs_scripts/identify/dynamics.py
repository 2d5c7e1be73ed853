"""The frame map the SITL integrates (docs/model.md sections 2-5), vectorised over K frames: the
vehicle's own model (vehicle.model.make_derivative under vehicle.integrator.rk4_step, K logged
states as one batch), driven by the groups the fits estimate instead of the airframe's values.

Above the ground and with the paper's model, the rotor speeds W (rad/s) obey dW/dt = -Am2 W^2 +
Bm V by themselves, the body rates omega = (p, q, r) (rad/s, FLU) depend only on omega and W, the
attitude q (w, x, y, z, ENU<-FLU) on q and omega, and the velocity (m/s, ENU) on q and W through
b/m. So one RK4 frame of the subsystem (q, omega, W) started from a logged state is exactly the
SITL's step of those components, and the velocity's increment over the frame is affine in b/m:

    v(t_k+1) - v(t_k) = (b/m) Phi_k - g dt e3 (+ the wind's impulse / m),

Phi_k the RK4 sum of R e3 sum_i W_i^2 over the frame's stages: the model's velocity increment
with b/m = 1 and g = 0. Nothing here is a finite difference. Parameters are the groups motion can
see (`ROTATION`); the rotor geometry is the frame's with a unit arm (vehicle.mixer), so that l b
appears as one group.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import Params
from vehicle.integrator import rk4_step
from vehicle.mixer import rotor_layout
from vehicle.model import NUMPY, RigidBody, make_constraint, make_derivative
from vehicle.params import RANGES

ROTATION = ("lb_ixx", "lb_iyy", "d_izz", "jr_ixx", "jr_iyy", "iyz_ixx", "izx_iyy", "ixy_izz")
"""The rotation groups: l b / Ixx, l b / Iyy, d / Izz [rad/s^2 per (rad/s)^2], Jr / Ixx, Jr / Iyy [1],
(Iyy - Izz) / Ixx, (Izz - Ixx) / Iyy, (Ixx - Iyy) / Izz [1]; l b and d in a unit-arm geometry."""


@dataclass(frozen=True)
class Geometry:
    """Per rotor (wire order): roll arm y_i / l, pitch arm -x_i / l, yaw sign -s_i, spin s_i."""

    frame: str
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    spin: np.ndarray


def geometry(frame: str) -> Geometry:
    rotors = rotor_layout(frame, 1.0)
    arr = lambda f: np.array([f(r) for r in rotors], dtype=float)
    return Geometry(frame, arr(lambda r: r.y_m), arr(lambda r: -r.x_m), arr(lambda r: -r.spin), arr(lambda r: r.spin))


def _subsystem(frame: str) -> Params:
    """The model's switches for the frame map: above the ground, the paper's model, rotor speeds
    kept only >= 0 (Wmax at the top of its range: the fits may try speeds beyond the airframe's)."""
    return (Params().replace("ground", enabled=False)
            .replace("airframe", frame=frame, wmax_radps=RANGES[("airframe", "wmax_radps")][1]))


def body_frame(quat, omega, w, volts, motor: tuple[float, float], theta, geo: Geometry, dt: float,
               substeps: int = 1):
    """One frame of RK4 of (q, omega, W) from the logged state of t_k (quat (4, K), omega (3, K),
    w (4, K)) under the held voltages (4, K): (quat, omega, W) of t_k+1 and Phi (3, K) [(rad/s)^2 s],
    the thrust direction times sum W^2 integrated by the same RK4 (so that delta v = (b/m) Phi - g dt e3)."""
    am2, bm = motor
    c1, c2, c3, j1, j2, a1, a2, a3 = theta
    params = _subsystem(geo.frame)
    body = RigidBody(thrust_per_mass=1.0, torque_rows=(tuple(c1 * geo.roll), tuple(c2 * geo.pitch), tuple(c3 * geo.yaw)),
                     spins=tuple(int(s) for s in geo.spin), gyro=(j1, j2), inertia_ratios=(a1, a2, a3),
                     inv_mass_per_kg=1.0, inv_inertia=(1.0, 1.0, 1.0), gravity_mps2=0.0, motor_am2_per_rad=am2)
    f, constrain = make_derivative(params, NUMPY, body), make_constraint(params, NUMPY)
    zeros = np.zeros(quat.shape[1])
    s = (zeros,) * 6 + tuple(quat) + tuple(omega) + tuple(w)
    drive = tuple(bm * volts)
    h = dt / substeps
    for _ in range(substeps):
        s = constrain(rk4_step(f, s, h, drive, (0.0, 0.0, 0.0)))
    return np.array(s[6:10]), np.array(s[10:13]), np.array(s[13:]), np.array(s[3:6])


def motor_frame(w, volts, am2: float, bm: float, dt: float, substeps: int = 1):
    """Rotor speeds after one frame of RK4 (substeps equal steps, each followed by W >= 0), from
    speeds w (4, K) [rad/s] and held voltages (4, K) [V]: the rotors' part of `body_frame`, which
    depends on nothing else."""
    k = w.shape[1]
    quat = np.zeros((4, k))
    quat[0] = 1.0
    return body_frame(quat, np.zeros((3, k)), w, volts, (am2, bm), np.zeros(len(ROTATION)), geometry("plus"),
                      dt, substeps)[2]
