"""The fits: the motor, the rotation groups and b/m, each on the one-frame map of `dynamics`
(docs/identification.md section 3), with 95 % confidence intervals and identifiability checks.

Order: the motor (Am2, Bm) from the rotor speeds alone; the rotation groups from the body rates,
the rotor speeds inside each frame coming from the fitted motor; b/m from the velocities (and,
separately, from the int16 accelerations), the attitude and rotor speeds inside each frame from
the two fits before. Motor and rotation are nonlinear least squares (Gauss-Newton started from a
linear equation-error guess); b/m is linear. Frames are pairs (t_k, t_k+1) of one segment with the
vehicle airborne; the voltages of a pair are those its t_k+1 bundle reports (`shift` moves them
to test the alignment).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dynamics
from .log import Log, LogError

AIRBORNE_M = 0.05
"""Frames with the centre of mass below this height (ENU z, m) at either end are left out: ground
contact (docs/model.md section 9) is not part of the identified model."""
Z95 = 1.959964
NOT_IDENTIFIABLE = 1e-2
"""A group whose 95 % half-interval exceeds this (relative; absolute for the dimensionless
inertia-coupling groups) is reported as not identifiable from the log."""
COUPLINGS = ("iyz_ixx", "izx_iyy", "ixy_izz")
LACKING = {
    "am2": "the rotor speeds barely vary, so Am2 W^2 and Bm V move together (vary the voltages: collective, pulses)",
    "bm": "the rotor speeds barely vary, so Am2 W^2 and Bm V move together (vary the voltages: collective, pulses)",
    "lb_ixx": "the roll torque sum y_i W_i^2 hardly varies (no roll excitation)",
    "lb_iyy": "the pitch torque -sum x_i W_i^2 hardly varies (no pitch excitation)",
    "d_izz": "the yaw torque -sum s_i W_i^2 hardly varies (no yaw excitation)",
    "jr_ixx": "q Wr (pitch rate times the net rotor speed) stays near zero (pitch with a yaw torque on)",
    "jr_iyy": "p Wr (roll rate times the net rotor speed) stays near zero (roll with a yaw torque on)",
    "iyz_ixx": "q r (pitch rate times yaw rate) stays near zero (pitch while yawing)",
    "izx_iyy": "p r (roll rate times yaw rate) stays near zero (roll while yawing)",
    "ixy_izz": "p q (roll rate times pitch rate) stays near zero (roll and pitch together)",
    "b_over_m": "the thrust impulse hardly varies",
}


class IdentificationError(ValueError):
    """What cannot be identified from a log, and why."""


@dataclass(frozen=True)
class Pairs:
    """The frames used: state of t_k (suffix 0), of t_k+1 (suffix 1), the voltages held in between;
    components first, frames last (N of them)."""

    w0: np.ndarray       # (4, N) rad/s
    w1: np.ndarray
    volts: np.ndarray    # (4, N) V
    quat0: np.ndarray    # (4, N)
    quat1: np.ndarray
    omega0: np.ndarray   # (3, N) rad/s FLU
    omega1: np.ndarray
    vel0: np.ndarray     # (3, N) m/s ENU
    vel1: np.ndarray
    accel1: np.ndarray   # (3, N) m/s^2 FLU, the frame's average specific force (int16 mG)
    t_s: np.ndarray      # (N,) t_k
    dropped_ground: int


def pairs(log: Log, shift: int = 0) -> Pairs:
    """The airborne frame pairs of every segment; voltages from the bundle of t_(k+1+shift)."""
    parts, ground = [], 0
    for s in log.segments:
        n = len(s.t_us)
        k = np.arange(max(0, -1 - shift), min(n - 1, n - 1 - shift))
        up = (s.pos_enu_m[k, 2] > AIRBORNE_M) & (s.pos_enu_m[k + 1, 2] > AIRBORNE_M)
        ground += int((~up).sum())
        k = k[up]
        parts.append((s.rotor_radps[k].T, s.rotor_radps[k + 1].T, s.volts_v[k + 1 + shift].T, s.quat_wxyz[k].T,
                      s.quat_wxyz[k + 1].T, s.rates_flu[k].T, s.rates_flu[k + 1].T, s.vel_enu_mps[k].T,
                      s.vel_enu_mps[k + 1].T, s.accel_flu_mps2[k + 1].T, s.t_us[k] * 1e-6))
    cols = [np.concatenate(c, axis=-1) for c in zip(*parts)]
    if cols[-1].size == 0:
        raise IdentificationError(f"{log.path}: the vehicle is on the ground (below {AIRBORNE_M} m) in every "
                                  "frame: nothing can be identified (contact forces hide the rotors' effect)")
    return Pairs(*cols, dropped_ground=ground)


@dataclass(frozen=True)
class Estimate:
    """Parameters of one fit with their 95 % half-intervals and residuals (model - log)."""

    names: tuple[str, ...]
    value: np.ndarray
    half95: np.ndarray
    residuals: np.ndarray      # (outputs, N)
    rms: float

    def __getitem__(self, name: str) -> float:
        return float(self.value[self.names.index(name)])

    def ci(self, name: str) -> float:
        return float(self.half95[self.names.index(name)])


def _half_intervals(jac: np.ndarray, resid: np.ndarray) -> np.ndarray:
    """95 % half-intervals from the linearisation: 1.96 sqrt(diag(s^2 (J^T J)^-1)); inf where the
    columns are (nearly) dependent or zero."""
    n, p = jac.shape
    s2 = float(resid @ resid) / max(n - p, 1)
    norms = np.linalg.norm(jac, axis=0)
    half = np.full(p, np.inf)
    ok = norms > 0
    if not ok.any():
        return half
    js = jac[:, ok] / norms[ok]
    lam, vec = np.linalg.eigh(js.T @ js)
    small = lam <= 1e-13 * lam.max()
    inv = (vec[:, ~small] / lam[~small]) @ vec[:, ~small].T
    var = np.diag(inv) * s2 / norms[ok] ** 2
    var[np.abs(vec[:, small]).max(axis=1, initial=0.0) > 1e-3] = np.inf
    half[ok] = Z95 * np.sqrt(var)
    return half


def _gauss_newton(residual, x0: np.ndarray, iterations: int = 6):
    """Minimise |residual(x)|^2 (residual flat) by Gauss-Newton, the Jacobian by central differences
    in the parameters (of the model, not of the data); returns (x, jacobian, residual)."""
    x = np.array(x0, dtype=float)
    for _ in range(iterations):
        r = residual(x)
        step = 1e-6 * np.maximum(np.abs(x), 1e-3)
        jac = np.column_stack([(residual(x + e) - residual(x - e)) / (2 * e[i])
                               for i, e in enumerate(np.diag(step))])
        dx = np.linalg.lstsq(jac, -r, rcond=None)[0]
        x = x + dx
        if np.all(np.abs(dx) <= 1e-13 * np.maximum(np.abs(x), 1e-6)):
            break
    return x, jac, residual(x)


def _estimate(names, x, jac, r, outputs: int) -> Estimate:
    return Estimate(tuple(names), x, _half_intervals(jac, r), r.reshape(outputs, -1), float(np.sqrt(np.mean(r * r))))


def fit_motor(p: Pairs, dt: float, substeps: int = 1) -> Estimate:
    """Am2 [1/rad], Bm [rad/(s^2 V)] of dW/dt = -Am2 W^2 + Bm V, all rotors pooled."""
    guess = np.linalg.lstsq(np.column_stack([-(p.w0 * p.w1).ravel(), p.volts.ravel()]),
                            ((p.w1 - p.w0) / dt).ravel(), rcond=None)[0]
    res = lambda x: (dynamics.motor_frame(p.w0, p.volts, x[0], x[1], dt, substeps) - p.w1).ravel()
    return _estimate(("am2", "bm"), *_gauss_newton(res, guess), outputs=4)


def fit_rotation(p: Pairs, motor: Estimate, geo: dynamics.Geometry, dt: float, substeps: int = 1) -> Estimate:
    """The rotation groups (dynamics.ROTATION) from the body rates."""
    mid = lambda a, b: 0.5 * (a + b)
    (pp, qq, rr), w = mid(p.omega0, p.omega1), mid(p.w0, p.w1)
    sq, wr = p.w0 * p.w1, geo.spin @ w
    z = np.zeros_like(pp)
    rows = [np.column_stack([geo.roll @ sq, z, z, -qq * wr, z, qq * rr, z, z]),
            np.column_stack([z, geo.pitch @ sq, z, z, pp * wr, z, pp * rr, z]),
            np.column_stack([z, z, geo.yaw @ sq, z, z, z, z, pp * qq])]
    guess = np.linalg.lstsq(np.vstack(rows), ((p.omega1 - p.omega0) / dt).ravel(), rcond=None)[0]
    m = (motor["am2"], motor["bm"])
    res = lambda th: (dynamics.body_frame(p.quat0, p.omega0, p.w0, p.volts, m, th, geo, dt, substeps)[1]
                      - p.omega1).ravel()
    return _estimate(dynamics.ROTATION, *_gauss_newton(res, guess, iterations=4), outputs=3)


def _rotate_to_body(quat, v):
    """R^T v for unit quaternions (4, N) ENU<-FLU and world vectors (3, N)."""
    w, x, y, z = quat
    rows = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)],
                     [2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)],
                     [2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)]])
    return np.einsum("ijn,jn->in", rows, v)


def _linear(names, phi: np.ndarray, y: np.ndarray, blocks: int = 20) -> Estimate:
    """One coefficient of y = beta phi (both (3, N)), its interval the larger of the white-residual
    one and the spread over `blocks` contiguous blocks (residuals coloured by the wind)."""
    beta = float((phi * y).sum() / (phi * phi).sum())
    r = beta * phi - y
    half = _half_intervals(phi.reshape(-1, 1), r.ravel())
    parts = [float((a * b).sum() / (a * a).sum()) for a, b in
             zip(np.array_split(phi, blocks, axis=1), np.array_split(y, blocks, axis=1))]
    half = np.maximum(half, Z95 * np.std(parts, ddof=1) / np.sqrt(blocks))
    return Estimate(tuple(names), np.array([beta]), half, r, float(np.sqrt(np.mean(r * r))))


def fit_thrust(p: Pairs, motor: Estimate, rotation: Estimate, geo: dynamics.Geometry, dt: float,
               gravity_mps2: float, substeps: int = 1) -> tuple[Estimate, Estimate]:
    """b/m [N/(kg (rad/s)^2)] twice: from the velocities (delta v + g dt e3 = (b/m) Phi) and from the
    int16 accelerations alone (f = (b/m) R_mid^T Phi / dt, R_mid at the normalised mean attitude)."""
    phi = dynamics.body_frame(p.quat0, p.omega0, p.w0, p.volts, (motor["am2"], motor["bm"]), rotation.value,
                              geo, dt, substeps)[3]
    dv = p.vel1 - p.vel0
    dv[2] += gravity_mps2 * dt
    q_mid = p.quat0 + p.quat1
    q_mid = q_mid / np.sqrt((q_mid * q_mid).sum(axis=0))
    return (_linear(("b_over_m",), phi, dv),
            _linear(("b_over_m",), _rotate_to_body(q_mid, phi) / dt, p.accel1))


def unidentifiable(est: Estimate) -> list[str]:
    """'name: why' for each parameter of est whose 95 % half-interval is too wide."""
    out = []
    for name, v, h in zip(est.names, est.value, est.half95):
        width = h if name in COUPLINGS else h / max(abs(v), 1e-300)
        if not width <= NOT_IDENTIFIABLE:
            out.append(f"{name}: {LACKING[name]} (95 % interval {'+-%.3g' % h if np.isfinite(h) else 'unbounded'})")
    return out


def check_alignment(log: Log, dt: float, substeps: int = 1) -> dict[int, float]:
    """The motor fit's RMS residual [rad/s] with the voltages shifted by -1, 0, +1 frames;
    LogError when a shift other than 0 fits clearly (twice) better: a log whose voltages are misaligned."""
    rms = {s: fit_motor(pairs(log, s), dt, substeps).rms for s in (-1, 0, 1)}
    best = min(rms, key=rms.get)
    if rms[best] < 0.5 * rms[0]:
        raise LogError(f"{log.path}: the rotor speeds follow the voltages reported {abs(best)} frame "
                       f"{'later' if best > 0 else 'earlier'} (RMS {rms[best]:.3g} rad/s against {rms[0]:.3g} "
                       "as logged): the voltages of a bundle must be those held over the frame that ends at its time")
    return rms
