"""Every parameter of the model (docs/model.md sections 6 and 7), typed, with units in the names.

The defaults are the paper's values (Tables 1-4 and 6); `vehicle/params/paper.toml` holds the same
numbers for users to copy and edit. `load_params(path)` reads such a file and validates it: an
unknown key, a wrong type, a non-finite or out-of-range value is a `ParamError` naming the key and
the file.
"""
from __future__ import annotations

import dataclasses
import math
import reprlib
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
class Engine:
    """ArduPilot's SIM_ENGINE_FAIL and SIM_ENGINE_MUL (docs/faults.md): the motors of `fail_mask`
    (bit i: rotor i + 1 in the wire order) give `mul` times their thrust and reaction torque."""

    fail_mask: int = 0
    mul: float = 1.0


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
    engine: Engine = field(default_factory=Engine)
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

RANGES: dict[tuple[str, str], tuple[float, float]] = {
    # (section, field): (lo, hi), inclusive, the one range of each numeric parameter: the file
    # loaders and the wire (wire/params.py) check against it. Units as the field's name says.
    ("airframe", "mass_kg"): (1e-3, 1e3),
    ("airframe", "gravity_mps2"): (1e-6, 100.0),
    ("airframe", "ixx_kgm2"): (1e-7, 1e3),
    ("airframe", "iyy_kgm2"): (1e-7, 1e3),
    ("airframe", "izz_kgm2"): (1e-7, 1e3),
    ("airframe", "arm_length_m"): (1e-3, 10.0),
    ("airframe", "thrust_coeff_b"): (1e-12, 1.0),
    ("airframe", "drag_coeff_d"): (0.0, 1.0),
    ("airframe", "rotor_inertia_kgm2"): (0.0, 1.0),
    ("airframe", "motor_am2_per_rad"): (0.0, 10.0),
    ("airframe", "motor_bm_radps2_per_v"): (0.0, 1e6),
    ("airframe", "vmin_v"): (0.0, 1e3),
    ("airframe", "vmax_v"): (0.0, 1e3),
    ("airframe", "wmax_radps"): (1.0, 1e5),
    ("ground", "stiffness_npm"): (1e-3, 1e7),
    ("ground", "damping_nspm"): (0.0, 1e6),
    ("ground", "friction_mu"): (0.0, 10.0),
    ("ground", "friction_viscous_nspm"): (1e-6, 1e6),
    ("ground", "rot_damping_nms"): (0.0, 10.0),
    ("wind", "seed"): (0, 2 ** 24),
    ("wind", "sigma_n"): (0.0, 1e3),
    ("wind", "tau_s"): (1e-3, 1e4),
    ("wind", "gust_t0_s"): (0.0, 1e6),
    ("wind", "gust_t1_s"): (0.0, 1e6),
    ("wind", "gust_x_n"): (-1e3, 1e3),
    ("wind", "gust_y_n"): (-1e3, 1e3),
    ("wind", "gust_z_n"): (-1e3, 1e3),
    ("air", "density_kgpm3"): (0.0, 10.0),
    ("air", "speed_mps"): (0.0, 100.0),
    ("air", "dir_deg"): (-360.0, 360.0),
    ("air", "ref_alt_m"): (0.1, 1e3),
    ("air", "power_exp"): (0.0, 1.0),
    ("air", "roughness_m"): (1e-4, 10.0),
    ("air", "turb_sigma_mps"): (0.0, 20.0),
    ("air", "turb_alt_m"): (3.048, 304.8),
    ("air", "gust_t0_s"): (0.0, 1e6),
    ("air", "gust_rise_s"): (1e-3, 1e4),
    ("air", "gust_hold_s"): (0.0, 1e6),
    ("air", "gust_x_mps"): (-100.0, 100.0),
    ("air", "gust_y_mps"): (-100.0, 100.0),
    ("air", "gust_z_mps"): (-100.0, 100.0),
    ("drag", "cda_x_m2"): (0.0, 10.0),
    ("drag", "cda_y_m2"): (0.0, 10.0),
    ("drag", "cda_z_m2"): (0.0, 10.0),
    ("drag", "rotor_coeff"): (0.0, 1.0),
    ("battery", "cells"): (1, 14),
    ("battery", "capacity_mah"): (1.0, 1e6),
    ("battery", "r_int_ohm"): (0.0, 10.0),
    ("battery", "efficiency"): (0.01, 1.0),
    ("battery", "soc_init"): (0.0, 1.0),
    ("battery", "cutoff_cell_v"): (0.0, 5.0),
    ("ground_effect", "rotor_radius_m"): (1e-3, 5.0),
    ("ground_effect", "max_gain"): (1.01, 3.0),
    ("ground_effect", "rotor_height_m"): (0.0, 10.0),
    ("engine", "fail_mask"): (0, 2 ** max(len(rotor_layout(f, 1.0)) for f in FRAMES) - 1),
    ("engine", "mul"): (0.0, 2.0),
    ("integration", "dt_s"): (1e-4, 1.0),
    ("integration", "h_s"): (1e-5, 1.0),
    ("initial", "pos_enu_m"): (-1e6, 1e6),          # each component
    ("initial", "vel_enu_mps"): (-1e3, 1e3),
    ("initial", "euler_rad"): (-6.2832, 6.2832),    # 2 pi rounded up to what float32 carries back
    ("initial", "rates_radps_flu"): (-100.0, 100.0),
    ("initial", "rotor_radps"): (0.0, 1e4),
}
MAX_SUBSTEPS = 1000
"""The most RK4 substeps of a frame (integration.dt_s / h_s): about 30 ms of a frame at 30 us per
substep, so that no parameter makes one frame cost seconds."""


def validate(p: Params, source: str = "<params>") -> None:
    """Raise ParamError for the first value that is non-finite or out of its range."""
    for section in dataclasses.fields(p):
        sec = getattr(p, section.name)
        for f in dataclasses.fields(sec):
            value = getattr(sec, f.name)
            for v in (value if isinstance(value, tuple) else (value,)):
                if isinstance(v, float) and not math.isfinite(v):
                    raise ParamError(f"{source}: {section.name}.{f.name} must be finite, got {v}")
    for (sec_name, n), (lo, hi) in RANGES.items():
        value = getattr(getattr(p, sec_name), n)
        for v in (value if isinstance(value, tuple) else (value,)):
            if not lo <= v <= hi:
                raise ParamError(f"{source}: {sec_name}.{n} must be in [{lo:g}, {hi:g}], got {v!r}")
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
    if i.substeps > MAX_SUBSTEPS:
        raise ParamError(f"{source}: {i.substeps} RK4 substeps a frame, at most {MAX_SUBSTEPS} "
                         f"(integration.dt_s / integration.h_s = {i.dt_s:g} / {i.h_s:g})")
    if len(p.initial.rotor_radps) != a.rotor_count:
        raise ParamError(f"{source}: initial.rotor_radps must have {a.rotor_count} entries (one per rotor)")
    if any(r < 0 or r > a.wmax_radps for r in p.initial.rotor_radps):
        raise ParamError(f"{source}: initial.rotor_radps must lie in [0, airframe.wmax_radps]")


def shown(value) -> str:
    """A file's value or key for a one-line message: a plain name as it is, anything else as a repr
    cut to a few dozen characters (a key may hold newlines, a value be nested thousands deep)."""
    if isinstance(value, str) and value.isidentifier() and len(value) <= 40:
        return value
    return reprlib.repr(value)


def _coerce(value, default, where: str):
    """Value of a TOML entry, checked against the type of the field's default."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParamError(f"{where} must be true or false, got {shown(value)}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f"{where} must be an integer, got {shown(value)}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{where} must be a number, got {shown(value)}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ParamError(f"{where} must be a string, got {shown(value)}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list) or len(value) != len(default):
            raise ParamError(f"{where} must be a list of {len(default)} numbers, got {shown(value)}")
        return tuple(_coerce(v, d, f"{where}[{k}]") for k, (v, d) in enumerate(zip(value, default)))
    raise AssertionError(f"unhandled field type at {where}")


def params_from_dict(data: dict, source: str = "<dict>", base: Params | None = None) -> Params:
    """Params from nested {section: {key: value}}, starting from `base` (the paper's by default)."""
    base = base or Params()
    sections = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    for sec_name, entries in data.items():
        if sec_name not in sections:
            raise ParamError(f"{source}: unknown section [{shown(sec_name)}] (known: {', '.join(sections)})")
        if not isinstance(entries, dict):
            raise ParamError(f"{source}: [{sec_name}] must be a table")
        sec = sections[sec_name]
        known = {f.name: getattr(sec, f.name) for f in dataclasses.fields(sec)}
        changes = {}
        for key, value in entries.items():
            if key not in known:
                raise ParamError(f"{source}: unknown key {sec_name}.{shown(key)} (known: {', '.join(known)})")
            changes[key] = _coerce(value, known[key], f"{source}: {sec_name}.{key}")
        sections[sec_name] = dataclasses.replace(sec, **changes)
    p = Params(**sections)
    validate(p, source)
    return p


MAX_FILE_BYTES = 1 << 20
"""The largest parameter file read (the paper's is 4 kB): /dev/zero is refused, not read forever."""


def read_text_file(path: Path) -> str:
    """A parameter file's text, UTF-8, at most MAX_FILE_BYTES; ParamError of one line otherwise."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise ParamError(f"{path}: cannot read: {e.strerror}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ParamError(f"{path}: larger than {MAX_FILE_BYTES} bytes: not a parameter file")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ParamError(f"{path}: not UTF-8 text (byte {e.start}): a parameter file is UTF-8 text") from None


def load_params(path: str | Path) -> Params:
    """Read and validate a TOML parameter file (see vehicle/params/paper.toml). Whatever the file
    holds (binary, UTF-16, nesting thousands deep, unknown keys, wrong types), a ParamError of one
    line naming the file is the only error."""
    path = Path(path)
    try:
        data = tomllib.loads(read_text_file(path))
    except tomllib.TOMLDecodeError as e:
        raise ParamError(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise ParamError(f"{path}: not a parameter file: nested too deeply") from None
    return params_from_dict(data, str(path))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v + '"'   # the string fields are enumeration names: no quote or backslash
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml_value(c) for c in v) + "]"
    return repr(v)             # an int, or a float's shortest round-trip form (TOML reads it back)


def params_to_toml(p: Params) -> str:
    """Every parameter as a TOML file that `load_params` reads back to `p`, one section a table."""
    lines = []
    for section in dataclasses.fields(p):
        sec = getattr(p, section.name)
        lines.append(f"[{section.name}]")
        lines.extend(f"{f.name} = {_toml_value(getattr(sec, f.name))}" for f in dataclasses.fields(sec))
        lines.append("")
    return "\n".join(lines)


PAPER_TOML = Path(__file__).with_name("params") / "paper.toml"
