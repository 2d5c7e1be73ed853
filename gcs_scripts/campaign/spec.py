"""A campaign's spec: a TOML file read into a `Spec`, every part checked before any flight.

    [scenario]   name = "line" | "circle" | "takeoff" | "hover" | "FILE.toml" (a reference file),
                 loop = "open" | "closed", frames = N (optional: the first N frames only)
    [controller] class = "MODULE:CLASS", params = "FILE.toml", wire_state = true   (closed loop)
    [params]     NAME = VALUE ...   the nominal vehicle (what the plan and the controller assume,
                                    and what is flown where no axis says otherwise)
    [[axis]]     name = "NAME" and one of values = [...], range = {start, stop, num},
                 draw = {dist, n, seed, ...}   (dist: uniform low/high, normal mean/std,
                 lognormal mean/sigma)
    [seeds]      per_cell = N, entropy = N, common = false
    [metrics]    names = [...], crash_tilt_deg, crash_error_m, crash_depth_m
    [report]     heatmap = ["NAME", "NAME"], metric = "rms_m"

docs/campaigns.md is the reference. Any refusal is a SpecError whose message starts with the spec's
path and names the part.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vehicle import ParamError, Params

from .. import references
from ..control import loader
from . import families

SCENARIOS = ("line", "circle", "takeoff", "hover")
LOOPS = ("open", "closed")
METRICS = ("rms_m", "max_m", "final_m", "crashed", "min_alt_m", "peak_tilt_deg", "energy_j")
"""Every metric of a flight (gcs_scripts.campaign.measures says how each is computed)."""
DISTRIBUTIONS = {"uniform": {"low": "low", "high": "high"}, "normal": {"mean": "loc", "std": "scale"},
                 "lognormal": {"mean": "mean", "sigma": "sigma"}}
"""Named distributions of a drawn axis: their arguments, each with numpy.random.Generator's name
(lognormal: the mean and sigma of the underlying normal)."""
REFERENCE_KINDS = {"line": references.Line, "circle": references.Circle, "takeoff": references.Takeoff}
"""What a reference file's `kind` may name; its other keys are the reference's fields."""
HOVER = references.Line(start_enu_m=(0.0, 0.0, 1.0), end_enu_m=(0.0, 0.0, 1.0), duration_s=10.0)
"""The hover scenario: 10 s at (0, 0, 1) m ENU, a line whose two ends coincide."""


class SpecError(ValueError):
    """A spec that cannot be run; the message names the file and the part."""


@dataclass(frozen=True)
class Axis:
    """One swept parameter and its values, in the order the spec gives or draws them."""

    name: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class Spec:
    source: str
    scenario: str
    """line, circle, takeoff, hover, or the path of a reference file."""
    reference: object | None
    """The reference of hover or of a reference file (gcs_scripts.references); None for the others."""
    loop: str
    frames: int | None
    nominal: Params
    """The vehicle the plan and the controller assume ([params] on the paper's)."""
    fixed: tuple[tuple[str, float], ...]
    controller: str | None
    believed: Params | None
    """The controller's model ([controller] params), None: the nominal vehicle's."""
    wire_state: bool
    axes: tuple[Axis, ...]
    per_cell: int
    entropy: int
    common_seeds: bool
    metrics: tuple[str, ...]
    crash_tilt_deg: float
    crash_error_m: float
    crash_depth_m: float
    heatmap: tuple[str, str] | None
    report_metric: str

    @property
    def n_cells(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    @property
    def n_flights(self) -> int:
        return self.n_cells * self.per_cell

    def fingerprint(self) -> str:
        """sha256 of everything that decides the table (not the report's choices, not the path)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                  if f.name not in ("source", "heatmap", "report_metric")}
        return hashlib.sha256(repr(sorted(fields.items())).encode()).hexdigest()


_TABLES = {
    "scenario": ("name", "loop", "frames"),
    "controller": ("class", "params", "wire_state"),
    "params": None,
    "axis": None,
    "seeds": ("per_cell", "entropy", "common"),
    "metrics": ("names", "crash_tilt_deg", "crash_error_m", "crash_depth_m"),
    "report": ("heatmap", "metric"),
}


def load_spec(path: str | Path) -> Spec:
    """Read and check the spec at path; SpecError on the first refusal."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise SpecError(f"{path}: cannot read: {e.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"{path}: not valid TOML: {e}") from None
    return parse_spec(data, path)


def parse_spec(data: dict, path: Path) -> Spec:
    """A Spec from the TOML's tables; path names the file in errors and anchors relative paths."""
    where = str(path)

    def fail(message: str):
        raise SpecError(f"{where}: {message}")

    for key, value in data.items():
        if key not in _TABLES:
            fail(f"unknown table [{key}] (known: {', '.join(_TABLES)})")
        if key != "axis" and not isinstance(value, dict):
            fail(f"[{key}] must be a table")
        if _TABLES[key] is not None:
            for k in value:
                if k not in _TABLES[key]:
                    fail(f"unknown key {key}.{k} (known: {', '.join(_TABLES[key])})")
    sc = data.get("scenario", {})
    name = _typed(sc.get("name"), str, "scenario.name", fail, required=True)
    loop = _typed(sc.get("loop", "open"), str, "scenario.loop", fail)
    if loop not in LOOPS:
        fail(f"scenario.loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    frames = _typed(sc.get("frames"), int, "scenario.frames", fail)
    if frames is not None and frames < 1:
        fail(f"scenario.frames must be at least 1, got {frames}")
    reference = None
    if name not in SCENARIOS:
        if not name.endswith(".toml"):
            fail(f"scenario.name must be one of {', '.join(SCENARIOS)} or a reference file (.toml), got {name!r}")
        reference = _reference_file(path.parent / name, fail)
    elif name == "hover":
        reference = HOVER
    if loop == "open" and (name == "takeoff" or getattr(reference, "__class__", None) is references.Takeoff):
        fail("a take-off starts on the ground with its rotors stopped: it flies closed loop only (loop = \"closed\")")

    fixed, nominal = [], Params()
    for pname, value in data.get("params", {}).items():
        pname = pname.upper()
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(f"params.{pname} must be a number, got {value!r}")
        try:
            nominal = families.set_value(nominal, pname, float(value))
        except ParamError as e:
            fail(f"params: {e}")
        fixed.append((pname, float(value)))

    ctl = data.get("controller", {})
    if ctl and loop == "open":
        fail("[controller] needs scenario.loop = \"closed\"")
    controller = believed = None
    if loop == "closed":
        controller = _typed(ctl.get("class", loader.DEFAULT), str, "controller.class", fail)
        where_file, sep, cls_name = controller.rpartition(":")
        if sep and where_file.endswith(".py"):  # a file beside the spec, found from any folder and worker
            controller = f"{(path.parent / where_file).resolve()}:{cls_name}"
        try:
            loader.controller_class(controller)
        except loader.LoadError as e:
            fail(f"controller.class: {e}")
        believed_path = _typed(ctl.get("params"), str, "controller.params", fail)
        if believed_path is not None:
            try:
                believed = loader.believed_params(path.parent / believed_path, nominal)
            except ParamError as e:
                fail(f"controller.params: {e}")
    wire_state = _typed(ctl.get("wire_state", True), bool, "controller.wire_state", fail)

    axes_data = data.get("axis", [])
    if not isinstance(axes_data, list):
        fail("axes are [[axis]] tables")
    raw_names = [str(a.get("name", "")).upper() for a in axes_data if isinstance(a, dict)]
    for n in raw_names:
        if n and raw_names.count(n) > 1:
            fail(f"axis {n} is given twice")
    axes = tuple(_axis(a, i, fail) for i, a in enumerate(axes_data))
    names = [a.name for a in axes]

    seeds = data.get("seeds", {})
    per_cell = _typed(seeds.get("per_cell", 1), int, "seeds.per_cell", fail)
    if per_cell < 1:
        fail(f"seeds.per_cell must be at least 1, got {per_cell}")
    entropy = _typed(seeds.get("entropy", 0), int, "seeds.entropy", fail)
    if entropy < 0:
        fail(f"seeds.entropy must be >= 0, got {entropy}")
    common = _typed(seeds.get("common", False), bool, "seeds.common", fail)

    m = data.get("metrics", {})
    metrics = m.get("names", list(METRICS))
    if not isinstance(metrics, list) or not metrics or not all(isinstance(x, str) for x in metrics):
        fail(f"metrics.names must be a non-empty list of names among {', '.join(METRICS)}")
    for x in metrics:
        if x not in METRICS:
            fail(f"unknown metric {x!r} (known: {', '.join(METRICS)})")
    limits = {}
    for key, default in (("crash_tilt_deg", 90.0), ("crash_error_m", math.inf), ("crash_depth_m", 0.01)):
        v = m.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            fail(f"metrics.{key} must be a positive number, got {v!r}")
        limits[key] = float(v)

    r = data.get("report", {})
    heatmap = r.get("heatmap")
    if heatmap is not None:
        if not (isinstance(heatmap, list) and len(heatmap) == 2 and all(h in names for h in heatmap)
                and heatmap[0] != heatmap[1]):
            fail(f"report.heatmap must name two different axes of the spec (axes: {', '.join(names) or 'none'})")
        heatmap = tuple(heatmap)
    elif len(axes) >= 2:
        heatmap = (names[0], names[1])
    report_metric = _typed(r.get("metric", "rms_m"), str, "report.metric", fail)
    if report_metric not in metrics or report_metric == "crashed":
        fail(f"report.metric must be one of the spec's metrics other than crashed, got {report_metric!r}")

    return Spec(where, name, reference, loop, frames, nominal, tuple(fixed), controller, believed, wire_state,
                axes, per_cell, entropy, common, tuple(metrics), limits["crash_tilt_deg"], limits["crash_error_m"],
                limits["crash_depth_m"], heatmap, report_metric)


def _typed(value, kind, key: str, fail, required: bool = False):
    """value if it is of `kind` (None stays None unless required)."""
    if value is None:
        if required:
            fail(f"{key} is missing")
        return None
    if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        fail(f"{key} must be an integer, got {value!r}")
    if not isinstance(value, kind):
        fail(f"{key} must be {'a string' if kind is str else 'true or false' if kind is bool else kind.__name__}, "
             f"got {value!r}")
    return value


def _axis(data, i: int, fail) -> Axis:
    if not isinstance(data, dict):
        fail(f"axis {i + 1} must be a table")
    name = _typed(data.get("name"), str, f"axis {i + 1} name", fail, required=True).upper()
    kinds = [k for k in ("values", "range", "draw") if k in data]
    extra = set(data) - {"name", "values", "range", "draw"}
    if extra:
        fail(f"axis {name}: unknown key {sorted(extra)[0]} (known: name, values, range, draw)")
    if len(kinds) != 1:
        fail(f"axis {name} needs exactly one of values, range, draw")
    try:
        family = families.family_of(name)
    except ParamError as e:
        fail(f"axis {name}: {e}")
    if name in families.NOT_SWEPT:
        fail(f"axis {name}: not swept: {families.NOT_SWEPT[name]}")
    values = _axis_values(name, kinds[0], data[kinds[0]], fail)
    if not values:
        fail(f"axis {name} is empty")
    lo, hi, unit = family.limits(name)
    for v in values:
        if not math.isfinite(v) or not lo <= v <= hi:
            fail(f"axis {name}: {v:g} outside the parameter's limits [{lo:g}, {hi:g}] {unit}")
    return Axis(name, values)


def _axis_values(name: str, kind: str, data, fail) -> tuple[float, ...]:
    if kind == "values":
        if not isinstance(data, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in data):
            fail(f"axis {name}: values must be a list of numbers")
        return tuple(float(v) for v in data)
    if not isinstance(data, dict):
        fail(f"axis {name}: {kind} must be an inline table")
    if kind == "range":
        if set(data) != {"start", "stop", "num"}:
            fail(f"axis {name}: range takes start, stop and num (num values from start to stop, both included)")
        start, stop = (_number(data[k], f"axis {name}: range {k}", fail) for k in ("start", "stop"))
        num = _typed(data["num"], int, f"axis {name}: range num", fail)
        if num < 0:
            fail(f"axis {name}: range num must be >= 0, got {num}")
        return tuple(float(v) for v in np.linspace(start, stop, num))
    dist = data.get("dist")
    if dist not in DISTRIBUTIONS:
        fail(f"axis {name}: draw dist must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    wanted = {"dist", "n", "seed", *DISTRIBUTIONS[dist]}
    if set(data) != wanted:
        fail(f"axis {name}: a {dist} draw takes {', '.join(sorted(wanted))}")
    n = _typed(data["n"], int, f"axis {name}: draw n", fail)
    seed = _typed(data["seed"], int, f"axis {name}: draw seed", fail)
    if n < 0 or seed < 0:
        fail(f"axis {name}: draw n and seed must be >= 0")
    kw = {np_name: _number(data[k], f"axis {name}: draw {k}", fail) for k, np_name in DISTRIBUTIONS[dist].items()}
    spread = list(kw.values())
    if not spread[0] < spread[1] if dist == "uniform" else not spread[1] >= 0:
        fail(f"axis {name}: a uniform draw needs low < high" if dist == "uniform"
             else f"axis {name}: the spread of a {dist} draw must be >= 0")
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    return tuple(float(v) for v in np.sort(getattr(rng, dist)(size=n, **kw)))  # sorted: the axis reads in order


def _number(value, key: str, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        fail(f"{key} must be a finite number, got {value!r}")
    return float(value)


def _reference_file(path: Path, fail):
    """The reference a reference file describes: kind = line|circle|takeoff and its fields."""
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        fail(f"scenario.name: cannot read the reference file {path}: {e.strerror}")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        fail(f"scenario.name: {path} is not valid TOML: {e}")
    kind = data.pop("kind", None)
    if kind not in REFERENCE_KINDS:
        fail(f"reference file {path}: kind must be one of {', '.join(REFERENCE_KINDS)}, got {kind!r}")
    cls = REFERENCE_KINDS[kind]
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    out = {}
    for key, value in data.items():
        if key not in defaults:
            fail(f"reference file {path}: unknown key {key} of a {kind} (known: {', '.join(defaults)})")
        d = defaults[key]
        if isinstance(d, tuple):
            if not isinstance(value, list) or len(value) != len(d):
                fail(f"reference file {path}: {key} must be a list of {len(d)} numbers")
            out[key] = tuple(_number(v, f"reference file {path}: {key}", fail) for v in value)
        else:
            out[key] = _number(value, f"reference file {path}: {key}", fail)
    ref = cls(**out)
    if not ref.duration_s > 0:
        fail(f"reference file {path}: duration_s must be > 0")
    return ref
