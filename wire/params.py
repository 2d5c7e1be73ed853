"""The MAVLink parameter table (SIM_*, GND_*, WIND_*, AGUST_*, AIR_*, DRAG_*, BAT_*, INIT_*): the one place that maps the names
to `vehicle.Params` fields, with units and when a change acts; each range is the field's one range,
`vehicle.params.RANGES`, which the parameter files are checked against too. Also the parameter
files in ArduPilot/MAVProxy's NAME VALUE form (`parse_parm`, `to_parm`, `load_file`).

They are the SITL's MAVLink parameters and its `--param NAME=VALUE` names, and what its clients
set and check. Values are floats: booleans and enumerations 0/1; WIND_SEED an integer in
[0, 2^24] (exact in float32, as MAVLink carries every value). A float32 value is read as the
shortest decimal that rounds to the same float32 (`from_float32`: 0.468f sets 0.468, not
0.46799999475...), then checked against its range and against `params.validate`.

`apply` says when a change acts: 'step' (from the next frame) or 'reset' (at the next reset).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vehicle.mixer import rotor_layout
from vehicle.params import (ATTITUDE_FORMS, FRAMES, RANGES, WIND_MODELS, WIND_PROFILES, ParamError, Params,
                            load_params, params_to_toml, read_text_file, shown, validate)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    section: str
    field: str
    index: int | None
    """Component of a tuple field (initial state), None for a scalar field."""
    unit: str
    lo: float
    hi: float
    kind: str
    """'float', 'int', 'bool' or 'enum' (see `codes`)."""
    apply: str
    doc: str
    codes: tuple[str, ...] = ()


def _f(name, section, field, unit, apply, doc, index=None):
    lo, hi = RANGES[(section, field)]
    return ParamSpec(name, section, field, index, unit, lo, hi, "float", apply, doc)


def _i(name, section, field, apply, doc):
    lo, hi = RANGES[(section, field)]
    return ParamSpec(name, section, field, None, "1", lo, hi, "int", apply, doc)


def _b(name, section, field, apply, doc):
    return ParamSpec(name, section, field, None, "0/1", 0, 1, "bool", apply, doc)


MAX_ROTORS = max(len(rotor_layout(frame, 1.0)) for frame in FRAMES)
"""INIT_W1.. are one per rotor of the largest frame vehicle.mixer lays out; a smaller frame reads 0
for the rotors it lacks and refuses a value for them."""
_INIT = [
    *(_f(f"INIT_{a}", "initial", "pos_enu_m", "m", "reset", f"initial position {a.lower()}, ENU", i)
      for i, a in enumerate("XYZ")),
    *(_f(f"INIT_V{a}", "initial", "vel_enu_mps", "m/s", "reset", f"initial velocity {a.lower()}, ENU", i)
      for i, a in enumerate("XYZ")),
    *(_f(f"INIT_{a}", "initial", "euler_rad", "rad", "reset",
         f"initial {a.lower()} (Z-Y-X Euler, ENU/FLU)", i) for i, a in enumerate(("ROLL", "PITCH", "YAW"))),
    *(_f(f"INIT_{a}", "initial", "rates_radps_flu", "rad/s", "reset", f"initial body rate {a.lower()}, FLU", i)
      for i, a in enumerate("PQR")),
    *(_f(f"INIT_W{i + 1}", "initial", "rotor_radps", "rad/s", "reset", f"initial speed of rotor {i + 1}", i)
      for i in range(MAX_ROTORS)),
]

TABLE: tuple[ParamSpec, ...] = (
    _f("SIM_MASS", "airframe", "mass_kg", "kg", "step", "mass m"),
    _f("SIM_IXX", "airframe", "ixx_kgm2", "kg m^2", "step", "inertia Ixx"),
    _f("SIM_IYY", "airframe", "iyy_kgm2", "kg m^2", "step", "inertia Iyy"),
    _f("SIM_IZZ", "airframe", "izz_kgm2", "kg m^2", "step", "inertia Izz"),
    _f("SIM_ARM_L", "airframe", "arm_length_m", "m", "step", "arm length l"),
    _f("SIM_KT", "airframe", "thrust_coeff_b", "N/(rad/s)^2", "step", "thrust coefficient b"),
    _f("SIM_KD", "airframe", "drag_coeff_d", "N m/(rad/s)^2", "step", "drag coefficient d"),
    _f("SIM_JR", "airframe", "rotor_inertia_kgm2", "kg m^2", "step", "rotor inertia Jr"),
    _f("SIM_MOT_AM2", "airframe", "motor_am2_per_rad", "1/rad", "step", "motor Am2"),
    _f("SIM_MOT_BM", "airframe", "motor_bm_radps2_per_v", "rad/(s^2 V)", "step", "motor Bm"),
    _f("SIM_VMIN", "airframe", "vmin_v", "V", "step", "lowest motor voltage Vmin"),
    _f("SIM_VMAX", "airframe", "vmax_v", "V", "step", "highest motor voltage Vmax"),
    _f("SIM_WMAX", "airframe", "wmax_radps", "rad/s", "step", "highest rotor speed Wmax"),
    _f("SIM_GRAVITY", "airframe", "gravity_mps2", "m/s^2", "step", "gravity g"),
    _f("SIM_DT", "integration", "dt_s", "s", "reset", "frame dt (one lock-step)"),
    _f("SIM_H", "integration", "h_s", "s", "reset", "RK4 step h, at most SIM_DT"),
    ParamSpec("SIM_FRAME", "airframe", "frame", None, "0/1", 0, 1, "enum", "reset",
              "rotor layout: 0 plus (paper), 1 X (PX4 quad-x)", FRAMES),
    ParamSpec("SIM_ATT_EULER", "integration", "attitude", None, "0/1", 0, 1, "enum", "reset",
              "attitude kinematics: 0 quaternion, 1 the paper's Euler rates", ATTITUDE_FORMS),
    _b("SIM_GROUND", "ground", "enabled", "step", "ground contact with z = 0 on"),
    _f("GND_STIFF", "ground", "stiffness_npm", "N/m", "step", "ground spring stiffness"),
    _f("GND_DAMP", "ground", "damping_nspm", "N s/m", "step", "ground damping"),
    _f("GND_MU", "ground", "friction_mu", "1", "step", "ground Coulomb friction coefficient"),
    _f("GND_VISC", "ground", "friction_viscous_nspm", "N s/m", "step", "friction per unit slip speed below slip"),
    _f("GND_ROT_DAMP", "ground", "rot_damping_nms", "N m s", "step", "body-rate damping torque while touching"),
    _b("WIND_ENABLE", "wind", "enabled", "step", "wind on"),
    _b("WIND_RAND_EN", "wind", "random_enabled", "step", "random (Gauss-Markov) part on"),
    _b("WIND_GUST_EN", "wind", "gust_enabled", "step", "gust part on"),
    _i("WIND_SEED", "wind", "seed", "reset", "seed of the random wind"),
    _f("WIND_SIGMA", "wind", "sigma_n", "N", "step", "random force standard deviation per axis"),
    _f("WIND_TAU", "wind", "tau_s", "s", "step", "random force time constant"),
    _f("WIND_GUST_T0", "wind", "gust_t0_s", "s", "step", "gust start time"),
    _f("WIND_GUST_T1", "wind", "gust_t1_s", "s", "step", "gust end time"),
    _f("WIND_GUST_X", "wind", "gust_x_n", "N", "step", "gust peak force x, ENU"),
    _f("WIND_GUST_Y", "wind", "gust_y_n", "N", "step", "gust peak force y, ENU"),
    _f("WIND_GUST_Z", "wind", "gust_z_n", "N", "step", "gust peak force z, ENU"),
    ParamSpec("WIND_MODEL", "air", "model", None, "0/1", 0, 1, "enum", "reset",
              "wind model: 0 the paper's force (WIND_ENABLE...), 1 air velocity (WIND_SPD...) with drag",
              WIND_MODELS),
    _f("WIND_SPD", "air", "speed_mps", "m/s", "step", "mean wind speed at WIND_REF_ALT (air model)"),
    _f("WIND_DIR", "air", "dir_deg", "deg", "step",
       "where the wind comes from, clockwise from north (air model)"),
    ParamSpec("WIND_PROFILE", "air", "profile", None, "0/1/2", 0, 2, "enum", "step",
              "mean wind over altitude: 0 uniform, 1 power law, 2 log law", WIND_PROFILES),
    _f("WIND_REF_ALT", "air", "ref_alt_m", "m", "step", "reference altitude of WIND_SPD for the profiles"),
    _f("WIND_PROF_EXP", "air", "power_exp", "1", "step", "power-law exponent alpha"),
    _f("WIND_Z0", "air", "roughness_m", "m", "step", "log-law roughness length z0"),
    _f("WIND_TURB", "air", "turb_sigma_mps", "m/s", "step",
       "Dryden vertical intensity sigma_w at WIND_TURB_ALT, 0 off"),
    _f("WIND_TURB_ALT", "air", "turb_alt_m", "m", "step", "altitude of the Dryden scales"),
    _f("AIR_DENSITY", "air", "density_kgpm3", "kg/m^3", "step", "air density rho (drag)"),
    _b("AGUST_ENABLE", "air", "gust_enabled", "step", "1-cosine air gust on (air model)"),
    _f("AGUST_T0", "air", "gust_t0_s", "s", "step", "1-cosine gust start time"),
    _f("AGUST_RISE", "air", "gust_rise_s", "s", "step", "1-cosine gust rise time to its peak"),
    _f("AGUST_HOLD", "air", "gust_hold_s", "s", "step", "time the gust holds its peak"),
    _f("AGUST_X", "air", "gust_x_mps", "m/s", "step", "gust peak air velocity x, ENU"),
    _f("AGUST_Y", "air", "gust_y_mps", "m/s", "step", "gust peak air velocity y, ENU"),
    _f("AGUST_Z", "air", "gust_z_mps", "m/s", "step", "gust peak air velocity z, ENU"),
    _f("DRAG_CDA_X", "drag", "cda_x_m2", "m^2", "step", "body drag C_d A along body x (FLU)"),
    _f("DRAG_CDA_Y", "drag", "cda_y_m2", "m^2", "step", "body drag C_d A along body y (FLU)"),
    _f("DRAG_CDA_Z", "drag", "cda_z_m2", "m^2", "step", "body drag C_d A along body z (FLU)"),
    _f("DRAG_ROTOR", "drag", "rotor_coeff", "N s/m/(rad/s)", "step",
       "rotor drag k_r: F = k_r (sum W_i) in-plane v_rel"),
    _i("SIM_ENGINE_FAIL", "engine", "fail_mask", "step",
       "bitmask of the motors whose thrust and torque are times SIM_ENGINE_MUL (bit 0: motor 1), ArduPilot's"),
    _f("SIM_ENGINE_MUL", "engine", "mul", "1", "step", "thrust and torque factor of the SIM_ENGINE_FAIL motors"),
    _b("BAT_ENABLE", "battery", "enabled", "reset", "LiPo battery on: controls become duty cycles"),
    _i("BAT_CELLS", "battery", "cells", "step", "cells in series"),
    _f("BAT_CAPACITY", "battery", "capacity_mah", "mAh", "step", "pack capacity"),
    _f("BAT_R_INT", "battery", "r_int_ohm", "ohm", "step", "pack internal resistance"),
    _f("BAT_EFF", "battery", "efficiency", "1", "step", "motor and ESC efficiency"),
    _f("BAT_SOC_INIT", "battery", "soc_init", "1", "reset", "state of charge at reset"),
    _f("BAT_CUTOFF_V", "battery", "cutoff_cell_v", "V", "step", "cutoff voltage per cell (reported)"),
    _b("GND_EFFECT", "ground_effect", "enabled", "step", "ground effect (Cheeseman-Bennett) on"),
    _f("ROTOR_RADIUS", "ground_effect", "rotor_radius_m", "m", "step", "rotor radius R"),
    _f("GND_EFF_MAX", "ground_effect", "max_gain", "1", "step", "cap of the ground-effect thrust gain"),
    _f("GND_EFF_HGT", "ground_effect", "rotor_height_m", "m", "step",
       "rotor plane above the centre of mass"),
    *_INIT,
)

BY_NAME: dict[str, ParamSpec] = {s.name: s for s in TABLE}
INDEX: dict[str, int] = {s.name: i for i, s in enumerate(TABLE)}
PARAM_ID_LEN = 16
"""MAVLink's param_id is 16 characters at most."""
assert all(len(s.name) <= PARAM_ID_LEN for s in TABLE)


def value_of(params: Params, spec: ParamSpec) -> float:
    """The parameter's MAVLink value (a float; 0/1 for booleans and enumerations)."""
    v = getattr(getattr(params, spec.section), spec.field)
    if spec.index is not None:
        v = v[spec.index] if spec.index < len(v) else 0.0
    if spec.kind == "enum":
        return float(spec.codes.index(v))
    return float(v)


def values(params: Params) -> dict[str, float]:
    """Every parameter, name -> value, in table order."""
    return {s.name: value_of(params, s) for s in TABLE}


def from_float32(x: float) -> float:
    """The shortest decimal that rounds to the same float32 as x (x a float32 from the wire)."""
    return float(str(np.float32(x))) if math.isfinite(x) else x


def as_param_set(values) -> tuple[float, ...]:
    """Each value as a PARAM_SET delivers it: the shortest decimal of its float32, read as float64."""
    return tuple(from_float32(float(v)) for v in np.asarray(values, dtype=float))


def typed_value(spec: ParamSpec, value: float):
    """The field value of a MAVLink value, checked against the parameter's range and kind; ParamError
    "NAME: why" otherwise."""
    if not math.isfinite(value):
        raise ParamError(f"{spec.name}: must be finite, got {value}")
    if not spec.lo <= value <= spec.hi:
        raise ParamError(f"{spec.name}: {value:g} outside [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
    if spec.kind != "float" and value != int(value):
        raise ParamError(f"{spec.name}: must be an integer, got {value:g}")
    if spec.kind == "bool":
        return bool(value)
    if spec.kind == "int":
        return int(value)
    if spec.kind == "enum":
        return spec.codes[int(value)]
    return float(value)


def with_values(params: Params, assignments: dict[str, float], source: str) -> Params:
    """A copy of `params` with several parameters set together, then validated once (so that, say,
    SIM_VMIN may rise above the old SIM_VMAX in the same file); ParamError names the refusal."""
    sections: dict[str, dict] = {}
    for name, value in assignments.items():
        spec = BY_NAME.get(name)
        if spec is None:
            raise ParamError(f"{source}: unknown parameter {shown(name)}")
        typed = typed_value(spec, value)
        changes = sections.setdefault(spec.section, {})
        if spec.index is not None:
            old = changes.get(spec.field, getattr(getattr(params, spec.section), spec.field))
            if spec.index >= len(old):
                raise ParamError(f"{name}: this airframe has {len(old)} rotors, not {spec.index + 1}")
            typed = tuple(typed if i == spec.index else c for i, c in enumerate(old))
        changes[spec.field] = typed
    new = dataclasses.replace(params, **{s: dataclasses.replace(getattr(params, s), **c) for s, c in sections.items()})
    validate(new, source)
    return new


def with_value(params: Params, name: str, value: float) -> Params:
    """A validated copy of `params` with one parameter set; ParamError names the refusal."""
    if name not in BY_NAME:
        raise ParamError(f"unknown parameter {shown(name)}")
    try:
        return with_values(params, {name: value}, name)
    except ParamError as e:
        message = str(e)
        raise ParamError(message if message.startswith(f"{name}: ") else f"{name}: {message}") from None


def split_active(requested: Params, active: Params) -> Params:
    """What acts from the next step: `requested` with its reset-time parts taken from `active`
    (integration, initial state, frame, wind seed, wind model, battery on/off and initial charge).
    Raises ParamError if that mix is invalid."""
    mixed = dataclasses.replace(
        requested,
        integration=active.integration,
        initial=active.initial,
        airframe=dataclasses.replace(requested.airframe, frame=active.airframe.frame),
        wind=dataclasses.replace(requested.wind, seed=active.wind.seed),
        air=dataclasses.replace(requested.air, model=active.air.model),
        battery=dataclasses.replace(requested.battery, enabled=active.battery.enabled,
                                    soc_init=active.battery.soc_init))
    validate(mixed, "active parameters")
    return mixed


def parse_assignment(text: str) -> tuple[str, float]:
    """'NAME=VALUE' of the command line -> (NAME, value); ParamError if malformed."""
    name, sep, raw = text.partition("=")
    name = name.strip().upper()
    if not sep or name not in BY_NAME:
        raise ParamError(f"--param {text!r}: expected NAME=VALUE with NAME one of the parameter names")
    try:
        return name, float(raw)
    except ValueError:
        raise ParamError(f"--param {text!r}: {raw!r} is not a number") from None


# --- parameter files ---------------------------------------------------------------------------

PARM_SUFFIXES = (".parm", ".param")
"""Files in ArduPilot/MAVProxy's NAME VALUE form; any other suffix is read as TOML (vehicle.params)."""


def parse_parm(text: str, source: str, base: Params | None = None) -> Params:
    """Params from ArduPilot/MAVProxy's parameter file form: one `NAME VALUE` a line (MAVLink names
    of `TABLE`), a comma allowed between them (`NAME,VALUE`, as Mission Planner writes), `#` to the
    end of a line a comment, blank lines ignored, a value in hex as `0x...`; a name given twice
    takes its last value, as MAVProxy's `param load` does. The values are set together on `base` (the paper's by default)
    and validated once; ParamError "source:line: why" otherwise."""
    assignments: dict[str, float] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split("#", 1)[0].replace(",", " ").split()
        if not words:
            continue
        where = f"{source}:{number}"
        if len(words) != 2:
            raise ParamError(f"{where}: expected NAME VALUE, got {shown(line.strip())}")
        name, raw = words
        spec = BY_NAME.get(name.upper())
        if spec is None:
            raise ParamError(f"{where}: unknown parameter {shown(name)} (the names: docs/sitl.md, parameters)")
        try:
            value = float(int(raw[2:], 16)) if raw.lower().startswith("0x") else float(raw)
        except (ValueError, OverflowError):
            raise ParamError(f"{where}: {spec.name}: {shown(raw)} is not a number") from None
        try:
            typed_value(spec, value)
        except ParamError as e:
            raise ParamError(f"{where}: {e}") from None
        assignments[spec.name] = value
    return with_values(base or Params(), assignments, source)


def load_file(path: str | Path) -> Params:
    """A parameter file: `.parm`/`.param` in the NAME VALUE form (`parse_parm`), anything else TOML
    (`vehicle.params.load_params`); whatever the file holds, a ParamError of one line is the only
    error."""
    path = Path(path)
    if path.suffix.lower() not in PARM_SUFFIXES:
        return load_params(path)
    return parse_parm(read_text_file(path), str(path))


def to_parm(params: Params) -> str:
    """Every parameter in the NAME VALUE form, in table order, that `parse_parm` reads back to
    `params` (values in their shortest round-trip decimal; integers, booleans and enumerations as
    integers)."""
    lines = ["# quadsitl parameters (NAME VALUE, MAVLink names; docs/sitl.md)"]
    for spec in TABLE:
        v = value_of(params, spec)
        lines.append(f"{spec.name} {int(v) if spec.kind != 'float' else repr(v)}")
    return "\n".join(lines) + "\n"


def dump_text(params: Params, path: str | Path) -> str:
    """The parameter file text for `path`: the NAME VALUE form for `.parm`/`.param`, else TOML."""
    return to_parm(params) if Path(path).suffix.lower() in PARM_SUFFIXES else params_to_toml(params)
