"""Every parameter of the model (docs/model.md sections 6 and 7), typed, with units in the names.

The defaults are the paper's values (Tables 1-4 and 6); `vehicle/params/paper.toml` holds the same
numbers for users to copy and edit. `load_params(path)` reads such a file and validates it: an
unknown key, a wrong type, a non-finite or out-of-range value is a `ParamError` naming the key and
the file.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .mixer import rotor_layout

FRAMES = ("plus", "x")
ATTITUDE_FORMS = ("quaternion", "euler")
WIND_MODELS = ("force", "air")
WIND_PROFILES = ("uniform", "power", "log")


class ParamError(ValueError):
    """A parameter file or value that cannot be used; the message names the key and the file."""


@dataclass(frozen=True)
class Airframe:
    """Rigid body, rotors and motors (paper Tables 1-3). Body frame FLU."""

    mass_kg: float = 0.468
    gravity_mps2: float = 9.81
    ixx_kgm2: float = 4.856e-3
    iyy_kgm2: float = 4.856e-3
    izz_kgm2: float = 8.801e-3
    arm_length_m: float = 0.225
    thrust_coeff_b: float = 2.98e-6
    """b: rotor thrust F = b W^2, N/(rad/s)^2."""
    drag_coeff_d: float = 1.14e-7
    """d: rotor drag torque d W^2, N m/(rad/s)^2."""
    rotor_inertia_kgm2: float = 3.36e-5
    """Jr: rotor inertia about its axis, for the gyroscopic torque."""
    motor_am2_per_rad: float = 0.005
    """Am2 of dW/dt = -Am2 W^2 + Bm V, 1/rad."""
    motor_bm_radps2_per_v: float = 900.0
    """Bm of dW/dt = -Am2 W^2 + Bm V, rad/(s^2 V)."""
    vmin_v: float = 0.0
    vmax_v: float = 16.8
    wmax_radps: float = 1300.0
    frame: str = "plus"
    """'plus' (the paper's rotors 1..4) or 'x' (PX4 quad-x rotors 0..3)."""

    @property
    def rotor_count(self) -> int:
        """The number of rotors of the frame's rotor layout (vehicle/mixer.py)."""
        return len(rotor_layout(self.frame, self.arm_length_m))


@dataclass(frozen=True)
class Ground:
    """Ground contact with the plane z = 0 of ENU, at the centre of mass: a spring-damper normal
    force, horizontal friction and a body-rate damping torque while touching.

    Nothing acts while z >= 0, so a vehicle flying above the plane is untouched. At rest the
    vehicle sinks m g / k (0.46 mm with the defaults); the default damping is 0.7 of critical
    (2 sqrt(k m) = 137 N s/m), and the natural frequency sqrt(k / m) = 146 rad/s keeps RK4 stable
    for h <= 0.01 s. A touchdown at 1 m/s sinks about 3 mm.
    """

    enabled: bool = True
    stiffness_npm: float = 10000.0
    damping_nspm: float = 96.0
    friction_mu: float = 0.5
    """Coulomb coefficient of the horizontal friction."""
    friction_viscous_nspm: float = 20.0
    """Friction per unit slip speed below the slip speed mu F_n / this (0.11 m/s at rest), N s/m."""
    rot_damping_nms: float = 0.02
    """Damping torque per unit body rate while touching, N m s (0.24 s for roll at the paper's inertia)."""


@dataclass(frozen=True)
class Wind:
    """Wind as a force the air applies to the vehicle, in ENU (paper Table 6, docs/model.md section 7)."""

    enabled: bool = False
    random_enabled: bool = True
    gust_enabled: bool = True
    seed: int = 0
    sigma_n: float = 0.04
    """Stationary standard deviation of each axis of the Gauss-Markov force, N."""
    tau_s: float = 0.7
    gust_t0_s: float = 6.0
    gust_t1_s: float = 10.0
    gust_x_n: float = 0.18
    gust_y_n: float = -0.08
    gust_z_n: float = 0.03


@dataclass(frozen=True)
class Air:
    """Wind as air velocity (docs/model.md section 13), used when `model` is "air"; the paper's
    force wind ([wind]) is used when it is "force" (the default). The air's velocity is
    v_air = mean(z) + turbulence + gust, ENU, m/s; the vehicle feels v_rel = v_air - v through
    [drag]. `density_kgpm3` also serves the drag with still air."""

    model: str = "force"
    """'force': the paper's wind force ([wind]); 'air': wind as air velocity (this section)."""
    density_kgpm3: float = 1.225
    speed_mps: float = 0.0
    """Mean wind speed at ref_alt_m (the whole column with profile 'uniform'), m/s."""
    dir_deg: float = 0.0
    """Where the wind comes from, clockwise from north, deg (0: from the north, blowing south)."""
    profile: str = "uniform"
    """'uniform', 'power' (speed (z / ref_alt_m)^power_exp) or 'log' (speed ln(z / z0) / ln(ref / z0))."""
    ref_alt_m: float = 10.0
    power_exp: float = 0.143
    """Power-law exponent alpha (1/7 for open terrain)."""
    roughness_m: float = 0.03
    """Log-profile roughness length z0, m (0.03 m: open flat terrain)."""
    turb_sigma_mps: float = 0.0
    """Dryden vertical intensity sigma_w at turb_alt_m, m/s; 0: no turbulence."""
    turb_alt_m: float = 10.0
    """Altitude of the low-altitude Dryden scales and intensity ratios, m (within 10..1000 ft)."""
    gust_enabled: bool = False
    gust_t0_s: float = 5.0
    gust_rise_s: float = 1.0
    """1-cosine rise time to the peak (d_m / V of MIL-F-8785C), s."""
    gust_hold_s: float = 0.0
    """Time held at the peak before the mirrored 1-cosine fall, s (0: a single 1-cosine bump)."""
    gust_x_mps: float = 2.0
    gust_y_mps: float = 0.0
    gust_z_mps: float = 0.0


@dataclass(frozen=True)
class Drag:
    """Drag from the air relative to the vehicle (docs/model.md section 14); all zero: none."""

    cda_x_m2: float = 0.0
    """C_d A along the body x (FLU forward), m^2."""
    cda_y_m2: float = 0.0
    cda_z_m2: float = 0.0
    rotor_coeff: float = 0.0
    """k_r of the rotor drag F = k_r (sum W_i) v_rel in the rotor plane, N s/m per rad/s (kg/rad)."""

    @property
    def enabled(self) -> bool:
        return any((self.cda_x_m2, self.cda_y_m2, self.cda_z_m2, self.rotor_coeff))


@dataclass(frozen=True)
class Battery:
    """A LiPo pack feeding the motors (docs/model.md section 15); off: voltages are ideal."""

    enabled: bool = False
    cells: int = 4
    capacity_mah: float = 2200.0
    r_int_ohm: float = 0.04
    """Internal resistance of the whole pack, ohm."""
    efficiency: float = 0.8
    """Electrical to mechanical efficiency of motor and ESC, 0..1."""
    soc_init: float = 1.0
    """State of charge at reset, 0..1."""
    cutoff_cell_v: float = 3.3
    """Terminal voltage per cell at which the pack counts as empty, V (reported, never enforced)."""


@dataclass(frozen=True)
class GroundEffect:
    """Thrust gain near the ground, Cheeseman-Bennett (docs/model.md section 16)."""

    enabled: bool = False
    rotor_radius_m: float = 0.127
    max_gain: float = 1.5
    """Cap of T / T_inf (reached at z = R / (4 sqrt(1 - 1/max_gain)))."""
    rotor_height_m: float = 0.0
    """Height of the rotor plane above the centre of mass, m (z_rotor = z + this)."""


@dataclass(frozen=True)
class Integration:
    """A frame of dt_s is integrated in ceil(dt_s / h_s) equal RK4 substeps (one when h_s >= dt_s)."""

    dt_s: float = 0.01
    h_s: float = 0.01
    attitude: str = "quaternion"
    """'quaternion' (default) or 'euler' (the paper's Euler-rate kinematics, singular at 90 deg)."""

    @property
    def substeps(self) -> int:
        return max(1, math.ceil(self.dt_s / self.h_s - 1e-9))


@dataclass(frozen=True)
class InitialState:
    """State at t = 0 in ENU/FLU: m, m/s, rad (Z-Y-X Euler roll, pitch, yaw), rad/s, rotor rad/s."""

    pos_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_enu_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rates_radps_flu: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotor_radps: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Params:
    airframe: Airframe = field(default_factory=Airframe)
    ground: Ground = field(default_factory=Ground)
    wind: Wind = field(default_factory=Wind)
    air: Air = field(default_factory=Air)
    drag: Drag = field(default_factory=Drag)
    battery: Battery = field(default_factory=Battery)
    ground_effect: GroundEffect = field(default_factory=GroundEffect)
    integration: Integration = field(default_factory=Integration)
    initial: InitialState = field(default_factory=InitialState)

    def replace(self, section: str, **changes) -> "Params":
        """A copy with some fields of one section changed, validated."""
        new = dataclasses.replace(self, **{section: dataclasses.replace(getattr(self, section), **changes)})
        validate(new)
        return new


def hover_rotor_speed_radps(a: Airframe) -> float:
    """W_h = sqrt(m g / (n b)), n rotors: each rotor's speed when thrust equals weight (620.61 rad/s)."""
    return math.sqrt(a.mass_kg * a.gravity_mps2 / (a.rotor_count * a.thrust_coeff_b))


def hover_voltage_v(a: Airframe) -> float:
    """V_h = Am2 W_h^2 / Bm: the steady voltage holding W_h (2.1398 V)."""
    return a.motor_am2_per_rad * hover_rotor_speed_radps(a) ** 2 / a.motor_bm_radps2_per_v


# --- validation -------------------------------------------------------------------------------

_POSITIVE = {
    "airframe": ("mass_kg", "gravity_mps2", "ixx_kgm2", "iyy_kgm2", "izz_kgm2", "arm_length_m",
                 "thrust_coeff_b", "wmax_radps"),
    "ground": ("stiffness_npm",),
    "wind": ("tau_s",),
    "air": ("ref_alt_m", "roughness_m", "gust_rise_s"),
    "battery": ("capacity_mah", "efficiency"),
    "ground_effect": ("rotor_radius_m",),
    "integration": ("dt_s", "h_s"),
}
_NON_NEGATIVE = {
    "airframe": ("drag_coeff_d", "rotor_inertia_kgm2", "vmin_v", "motor_am2_per_rad", "motor_bm_radps2_per_v"),
    "ground": ("damping_nspm", "friction_mu", "friction_viscous_nspm", "rot_damping_nms"),
    "wind": ("sigma_n", "gust_t0_s"),
    "air": ("density_kgpm3", "speed_mps", "power_exp", "turb_sigma_mps", "gust_t0_s", "gust_hold_s"),
    "drag": ("cda_x_m2", "cda_y_m2", "cda_z_m2", "rotor_coeff"),
    "battery": ("r_int_ohm", "soc_init", "cutoff_cell_v"),
    "ground_effect": ("rotor_height_m",),
}
_RANGES = {  # (section, key): (lo, hi), inclusive
    ("air", "dir_deg"): (-360.0, 360.0),
    ("air", "power_exp"): (0.0, 1.0),
    ("air", "turb_alt_m"): (3.048, 304.8),
    ("battery", "cells"): (1, 14),
    ("battery", "efficiency"): (0.0, 1.0),
    ("battery", "soc_init"): (0.0, 1.0),
    ("ground_effect", "max_gain"): (1.01, 3.0),
}


def validate(p: Params, source: str = "<params>") -> None:
    """Raise ParamError for the first value that is non-finite or out of its range."""
    for section in dataclasses.fields(p):
        sec = getattr(p, section.name)
        for f in dataclasses.fields(sec):
            value = getattr(sec, f.name)
            for v in (value if isinstance(value, tuple) else (value,)):
                if isinstance(v, float) and not math.isfinite(v):
                    raise ParamError(f"{source}: {section.name}.{f.name} must be finite, got {v}")
    for sec_name, names in _POSITIVE.items():
        for n in names:
            if not getattr(getattr(p, sec_name), n) > 0:
                raise ParamError(f"{source}: {sec_name}.{n} must be > 0, got {getattr(getattr(p, sec_name), n)}")
    for sec_name, names in _NON_NEGATIVE.items():
        for n in names:
            if not getattr(getattr(p, sec_name), n) >= 0:
                raise ParamError(f"{source}: {sec_name}.{n} must be >= 0, got {getattr(getattr(p, sec_name), n)}")
    for (sec_name, n), (lo, hi) in _RANGES.items():
        v = getattr(getattr(p, sec_name), n)
        if not lo <= v <= hi:
            raise ParamError(f"{source}: {sec_name}.{n} must be in [{lo}, {hi}], got {v}")
    if p.air.model not in WIND_MODELS:
        raise ParamError(f"{source}: air.model must be one of {WIND_MODELS}, got {p.air.model!r}")
    if p.air.profile not in WIND_PROFILES:
        raise ParamError(f"{source}: air.profile must be one of {WIND_PROFILES}, got {p.air.profile!r}")
    if p.air.profile == "log" and not p.air.roughness_m < p.air.ref_alt_m:
        raise ParamError(f"{source}: air.roughness_m ({p.air.roughness_m}) must be < air.ref_alt_m "
                         f"({p.air.ref_alt_m}) for the log profile")
    a, w, i = p.airframe, p.wind, p.integration
    if not a.vmin_v < a.vmax_v:
        raise ParamError(f"{source}: airframe.vmin_v ({a.vmin_v}) must be < airframe.vmax_v ({a.vmax_v})")
    if a.frame not in FRAMES:
        raise ParamError(f"{source}: airframe.frame must be one of {FRAMES}, got {a.frame!r}")
    if i.attitude not in ATTITUDE_FORMS:
        raise ParamError(f"{source}: integration.attitude must be one of {ATTITUDE_FORMS}, got {i.attitude!r}")
    if not w.gust_t0_s < w.gust_t1_s:
        raise ParamError(f"{source}: wind.gust_t0_s ({w.gust_t0_s}) must be < wind.gust_t1_s ({w.gust_t1_s})")
    if not 0 <= w.seed < 2**32:
        raise ParamError(f"{source}: wind.seed must be in [0, 2^32), got {w.seed}")
    if len(p.initial.rotor_radps) != a.rotor_count:
        raise ParamError(f"{source}: initial.rotor_radps must have {a.rotor_count} entries (one per rotor)")
    if any(r < 0 or r > a.wmax_radps for r in p.initial.rotor_radps):
        raise ParamError(f"{source}: initial.rotor_radps must lie in [0, airframe.wmax_radps]")


def _coerce(value, default, where: str):
    """Value of a TOML entry, checked against the type of the field's default."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParamError(f"{where} must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f"{where} must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{where} must be a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ParamError(f"{where} must be a string, got {value!r}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list) or len(value) != len(default):
            raise ParamError(f"{where} must be a list of {len(default)} numbers, got {value!r}")
        return tuple(_coerce(v, d, f"{where}[{k}]") for k, (v, d) in enumerate(zip(value, default)))
    raise AssertionError(f"unhandled field type at {where}")


def params_from_dict(data: dict, source: str = "<dict>", base: Params | None = None) -> Params:
    """Params from nested {section: {key: value}}, starting from `base` (the paper's by default)."""
    base = base or Params()
    sections = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    for sec_name, entries in data.items():
        if sec_name not in sections:
            raise ParamError(f"{source}: unknown section [{sec_name}] (known: {', '.join(sections)})")
        if not isinstance(entries, dict):
            raise ParamError(f"{source}: [{sec_name}] must be a table")
        sec = sections[sec_name]
        known = {f.name: getattr(sec, f.name) for f in dataclasses.fields(sec)}
        changes = {}
        for key, value in entries.items():
            if key not in known:
                raise ParamError(f"{source}: unknown key {sec_name}.{key} (known: {', '.join(known)})")
            changes[key] = _coerce(value, known[key], f"{source}: {sec_name}.{key}")
        sections[sec_name] = dataclasses.replace(sec, **changes)
    p = Params(**sections)
    validate(p, source)
    return p


def load_params(path: str | Path) -> Params:
    """Read and validate a TOML parameter file (see vehicle/params/paper.toml)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise ParamError(f"{path}: cannot read: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise ParamError(f"{path}: not valid TOML: {e}") from None
    return params_from_dict(data, str(path))


PAPER_TOML = Path(__file__).with_name("params") / "paper.toml"
