"""The models beyond the paper (docs/model.md sections 13-16) generated as unrolled code: the
derivative, one whole RK4 substep with the constraint, and the battery's status.

`vehicle.model.make_reference_derivative` is the same derivative written plainly, over calls to
vehicle/drag.py, vehicle/battery.py and vehicle/ground_effect.py; this module emits its
expressions, with the models chosen and every parameter inlined as a constant of the build, into
one Python function, for the reason the paper's stepper unrolls its tuple operations: in CPython
each call, tuple and unpacking of a stage costs as much as its arithmetic. The result equals the
reference to float rounding (tests/test_physics_fast.py), and is the same code for floats (min and
max as conditional expressions, ~4x cheaper than the builtins) and for (N,) numpy arrays (numpy's
maximum/minimum), so a batch member equals its single run bit for bit.

Shared subexpressions are computed once per stage: the rotor speeds' squares (thrust, torques and
the battery's power W^3 = W^2 W) and sum (rotor drag), the quaternion's products (the rotation's
nine entries, whose third column is also the thrust direction), the relative air's body components
and the in-plane drag factor (body and rotor drag).

For arrays the same operations run in the same order, but each line's expression writes its
results into its own first temporary (numpy's out=, `_in_place`), so that an expression allocates
one array, not one per operation; at ~1e4 vehicles that is a third of the operations' time.

Names: state entries e*, commands c* (duty cycles with the battery, else drives Bm V_i [rad/s^2]),
the air's velocity or the wind force (x0, x1, x2) [m/s or N, ENU]; world ENU, body FLU.
"""
from __future__ import annotations

import ast
import bisect
import functools
import math
import re

import numpy as np

from . import battery as battery_model
from .ground_effect import z_cap_m
from .mixer import mixer_matrix, rotor_layout
from .params import Params
from .state import state_layout


def _r(x: float) -> str:
    """A float constant as source text that reads back to the same float."""
    return f"({float(x)!r})"


class _Source:
    def __init__(self, is_float: bool):
        self.is_float = is_float
        self.lines: list[str] = []

    def emit(self, line: str, indent: int = 1) -> None:
        self.lines.append("    " * indent + line)

    def lo(self, out: str, x: str, bound: str, indent: int = 1) -> None:
        """out = max(x, bound), x a name (out == x: a temporary of this function, clamped in place)."""
        if self.is_float:
            self.emit(f"{out} = {bound} if {bound} > {x} else {x}", indent)
        else:
            self.emit(f"maximum({x}, {bound}, out={x})" if out == x else f"{out} = maximum({x}, {bound})", indent)

    def hi(self, out: str, x: str, bound: str, indent: int = 1) -> None:
        """out = min(x, bound), x a name (out == x: a temporary of this function, clamped in place)."""
        if self.is_float:
            self.emit(f"{out} = {bound} if {bound} < {x} else {x}", indent)
        else:
            self.emit(f"minimum({x}, {bound}, out={x})" if out == x else f"{out} = minimum({x}, {bound})", indent)


def _stage(src: _Source, params: Params, e: list[str], cmd: list[str], ext: list[str], k: list[str]) -> None:
    """Emit the derivative's lines: state names e, command names cmd, ext names -> outputs k."""
    a, g = params.airframe, params.ground
    air_model = params.air.model == "air"
    drag_on, battery_on, ge_on = params.drag.enabled, params.battery.enabled, params.ground_effect.enabled
    layout = state_layout(params)
    sl = layout.slices
    quat = layout.attitude == "quaternion"
    em = src.emit
    w = [e[i] for i in range(sl["rotor_radps"].start, sl["rotor_radps"].stop)]
    z = e[sl["pos_enu_m"].start + 2]
    vx, vy, vz = (e[i] for i in range(sl["vel_enu_mps"].start, sl["vel_enu_mps"].stop))
    p, q, r = (e[i] for i in range(sl["rates_radps_flu"].start, sl["rates_radps_flu"].stop))
    att = [e[i] for i in range(sl["attitude"].start, sl["attitude"].stop)]

    # rotor speeds' squares and sum (rotor drag), the battery's drives
    rotors = rotor_layout(a.frame, a.arm_length_m)
    nr = len(rotors)
    em(", ".join(f"sq{i}" for i in range(nr)) + " = " + ", ".join(f"{x} * {x}" for x in w))
    if drag_on:
        em(f"w_sum = {' + '.join(w)}")
    if battery_on:
        bat = params.battery
        soc = e[sl["battery_soc"].start]
        _ocv(src, bat, soc, "ocv_v")
        em(f"power = {_r(a.drag_coeff_d)} * ({' + '.join(f'sq{i} * {x}' for i, x in enumerate(w))}) * {_r(1.0 / bat.efficiency)}")
        _current(src, bat, "ocv_v", "power", "current_a")
        em(f"vt = ocv_v - current_a * {_r(bat.r_int_ohm)}")
        drive = []
        for i, c in enumerate(cmd):
            em(f"dv{i} = {c} * vt")
            src.lo(f"dv{i}", f"dv{i}", _r(a.vmin_v))
            src.hi(f"dv{i}", f"dv{i}", _r(a.vmax_v))
            drive.append(f"{_r(a.motor_bm_radps2_per_v)} * dv{i}")
    else:
        drive = list(cmd)

    # rotor terms: U1..U4, Wr, the motor rates (as vehicle.model._rotor_functions)
    mix = mixer_matrix(rotors, a.thrust_coeff_b, a.drag_coeff_d).tolist()
    em(f"u1 = {_r(a.thrust_coeff_b)} * ({' + '.join(f'sq{i}' for i in range(nr))})")
    for name, row in zip(("u2", "u3", "u4"), mix[1:]):
        em(f"{name} = " + (" + ".join(f"{_r(c)} * sq{i}" for i, c in enumerate(row) if c != 0.0) or "0.0 * sq0"))
    em("wr = " + " ".join(f"{'+' if ro.spin > 0 else '-'} {x}" for x, ro in zip(w, rotors)).removeprefix("+ "))
    if ge_on:
        ge = params.ground_effect
        if ge.rotor_height_m != 0.0:  # z + 0.0 only turns -0.0 into 0.0, below the cap either way
            em(f"gk = {z} + {_r(ge.rotor_height_m)}")
            src.lo("gk", "gk", _r(z_cap_m(params)))
        else:
            src.lo("gk", z, _r(z_cap_m(params)))
        em(f"gk = {_r(0.25 * ge.rotor_radius_m)} / gk")
        em("gk = 1.0 / (1.0 - gk * gk)")
        em("u1, u2, u3 = u1 * gk, u2 * gk, u3 * gk")

    # attitude: the rotation's entries (body FLU to world ENU) and the attitude's rate
    if quat:
        qw, qx, qy, qz = att
        em(f"qxx, qyy, qzz = {qx} * {qx}, {qy} * {qy}, {qz} * {qz}")
        em(f"qxy, qxz, qyz = {qx} * {qy}, {qx} * {qz}, {qy} * {qz}")
        em(f"qwx, qwy, qwz = {qw} * {qx}, {qw} * {qy}, {qw} * {qz}")
        em("c13, c23, c33 = 2.0 * (qxz + qwy), 2.0 * (qyz - qwx), 1.0 - 2.0 * (qxx + qyy)")
        if drag_on:
            em("c11, c12, c21 = 1.0 - 2.0 * (qyy + qzz), 2.0 * (qxy - qwz), 2.0 * (qxy + qwz)")
            em("c22, c31, c32 = 1.0 - 2.0 * (qxx + qzz), 2.0 * (qxz - qwy), 2.0 * (qyz + qwx)")
        rate = (f"-0.5 * ({qx} * {p} + {qy} * {q} + {qz} * {r})",
                f"0.5 * ({qw} * {p} + {qy} * {r} - {qz} * {q})",
                f"0.5 * ({qw} * {q} + {qz} * {p} - {qx} * {r})",
                f"0.5 * ({qw} * {r} + {qx} * {q} - {qy} * {p})")
    else:
        ph, th, ps = att
        em(f"cph, sph, cth, sth, cps, sps = cos({ph}), sin({ph}), cos({th}), sin({th}), cos({ps}), sin({ps})")
        em("c13, c23, c33 = cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth")
        if drag_on:
            em("c11, c12, c21 = cps * cth, cps * sth * sph - sps * cph, sps * cth")
            em("c22, c31, c32 = sps * sth * sph + cps * cph, -sth, cth * sph")
        em(f"qs_rc = {q} * sph + {r} * cph")
        rate = (f"{p} + qs_rc * sth / cth", f"{q} * cph - {r} * sph", "qs_rc / cth")

    # external force: the paper's wind force, or none under the air model; drag from the relative air
    forces = ["0.0", "0.0", "0.0"] if air_model else list(ext)
    if drag_on:
        d = params.drag
        half_rho = 0.5 * params.air.density_kgpm3
        if air_model:
            em(f"rx, ry, rz = {ext[0]} - {vx}, {ext[1]} - {vy}, {ext[2]} - {vz}")
        else:
            em(f"rx, ry, rz = -{vx}, -{vy}, -{vz}")
        em("bx = c11 * rx + c21 * ry + c31 * rz")
        em("by = c12 * rx + c22 * ry + c32 * rz")
        em("bz = c13 * rx + c23 * ry + c33 * rz")
        em("speed = sqrt(rx * rx + ry * ry + rz * rz)")
        # the in-plane drag per m/s of relative air [kg/s], once when C_d A is the same along x and y
        kx, ky = _r(half_rho * d.cda_x_m2), _r(half_rho * d.cda_y_m2)
        rotor = " + kw" if d.rotor_coeff != 0.0 else ""
        if rotor:
            em(f"kw = {_r(d.rotor_coeff)} * w_sum")
        em(f"drag_x = {kx} * speed{rotor}")
        if kx != ky:
            em(f"drag_y = {ky} * speed{rotor}")
        em("fbx = drag_x * bx")
        em(f"fby = {'drag_x' if kx == ky else 'drag_y'} * by")
        em(f"fbz = {_r(half_rho * d.cda_z_m2)} * speed * bz")
        for i, row in enumerate((("c11", "c12", "c13"), ("c21", "c22", "c23"), ("c31", "c32", "c33"))):
            dragged = f"{row[0]} * fbx + {row[1]} * fby + {row[2]} * fbz"
            forces[i] = f"({dragged})" if forces[i] == "0.0" else f"{forces[i]} + ({dragged})"
    fx, fy, fz = forces
    u2, u3, u4 = "u2", "u3", "u4"
    if g.enabled:
        em(f"pen = -{z}")
        src.lo("pen", "pen", "0.0")
        em("touching = pen > 0.0")
        em(f"fn = {_r(g.stiffness_npm)} * pen - {_r(g.damping_nspm)} * {vz} * touching")
        src.lo("fn", "fn", "0.0")
        em(f"fr = {_r(g.friction_mu)} * fn / sqrt({vx} * {vx} + {vy} * {vy} + 1e-12)")
        em(f"fc = {_r(g.friction_viscous_nspm)} * touching")
        src.hi("fr", "fr", "fc")
        em(f"fx = ({fx}) - fr * {vx}")
        em(f"fy = ({fy}) - fr * {vy}")
        em(f"fz = ({fz}) + fn")
        fx, fy, fz = "fx", "fy", "fz"
        em(f"damp = {_r(g.rot_damping_nms)} * touching")
        em(f"u2, u3, u4 = u2 - damp * {p}, u3 - damp * {q}, u4 - damp * {r}")

    # the derivative, in the state's order
    ixx, iyy, izz, jr = a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2, a.rotor_inertia_kgm2
    inv_m = _r(1.0 / a.mass_kg)
    out = {
        "pos_enu_m": [vx, vy, vz],
        "vel_enu_mps": [f"(c13 * u1 + {fx}) * {inv_m}" if fx != "0.0" else f"(c13 * u1) * {inv_m}",
                        f"(c23 * u1 + {fy}) * {inv_m}" if fy != "0.0" else f"(c23 * u1) * {inv_m}",
                        (f"(c33 * u1 + {fz}) * {inv_m}" if fz != "0.0" else f"(c33 * u1) * {inv_m}")
                        + f" - {_r(a.gravity_mps2)}"],
        "attitude": list(rate),
        "rates_radps_flu": [f"{_r((iyy - izz) / ixx)} * {q} * {r} + ({u2} - {_r(jr)} * {q} * wr) / {_r(ixx)}",
                            f"{_r((izz - ixx) / iyy)} * {p} * {r} + ({u3} + {_r(jr)} * {p} * wr) / {_r(iyy)}",
                            f"{_r((ixx - iyy) / izz)} * {p} * {q} + {u4} / {_r(izz)}"],
        "rotor_radps": [f"{drive[i]} - {_r(a.motor_am2_per_rad)} * sq{i}" for i in range(nr)],
    }
    if battery_on:
        out["battery_soc"] = [f"{_r(battery_model.soc_rate_per_a(params.battery))} * current_a"]
    exprs = [x for name in layout.names for x in out[name]]
    for kk, x in zip(k, exprs):
        em(f"{kk} = {x}")


def _ocv(src: _Source, bat, soc: str, out: str) -> None:
    """out = the pack's open-circuit voltage at soc (vehicle.battery.make_ocv's expressions)."""
    if src.is_float:
        em = src.emit
        em(f"if {soc} <= 0.0:")
        em(f"{out} = OCV_Y[0]", 2)
        em(f"elif {soc} >= 1.0:")
        em(f"{out} = OCV_Y[-1]", 2)
        em("else:")
        em(f"j = bisect_right(OCV_X, {soc}) - 1", 2)
        em(f"j = OCV_LAST if OCV_LAST < j else j", 2)
        em(f"{out} = OCV_Y[j] + OCV_S[j] * ({soc} - OCV_X[j])", 2)
    else:
        src.emit(f"{out} = interp({soc}, OCV_XA, OCV_YA)")


def _current(src: _Source, bat, ocv: str, power: str, out: str) -> None:
    """out = the current drawn by the power (vehicle.battery.make_current's expressions)."""
    r = bat.r_int_ohm
    if r == 0.0:
        src.emit(f"{out} = {power} / {ocv}")
        return
    src.emit(f"pmax = {_r(0.25 / r)} * {ocv} * {ocv}")
    src.hi(power, power, "pmax")
    src.emit(f"root = {ocv} * {ocv} - {_r(4.0 * r)} * {power}")  # 4 r: exact (a power of two)
    src.lo("root", "root", "0.0")
    src.emit(f"{out} = 2.0 * {power} / ({ocv} + sqrt(root))")


def _namespace(params: Params, is_float: bool) -> dict:
    xs, n = battery_model.SOC_POINTS, float(params.battery.cells)
    ys = tuple(n * v for v in battery_model.OCV_CELL_V)
    ns = {"OCV_X": xs, "OCV_Y": ys, "OCV_S": battery_model._segments(xs, ys), "OCV_LAST": len(xs) - 2,
          "bisect_right": bisect.bisect_right}
    if is_float:
        ns.update(sqrt=math.sqrt, sin=math.sin, cos=math.cos)
    else:
        ns.update(sqrt=np.sqrt, sin=np.sin, cos=np.cos, maximum=np.maximum, minimum=np.minimum, add=np.add,
                  subtract=np.subtract, multiply=np.multiply, divide=np.divide, negative=np.negative,
                  interp=np.interp, OCV_XA=np.array(xs), OCV_YA=np.array(ys))
    return ns


_UFUNCS = {ast.Add: ("add", "+"), ast.Sub: ("subtract", "-"), ast.Mult: ("multiply", "*"), ast.Div: ("divide", "/")}
_MAYBE_SCALAR = re.compile(r"[cx]\d+")


def _in_place(line: str) -> list[str]:
    """An assignment of array expressions as the same operations in the same order, each one's
    result written into an operand that is a temporary of the line (out=), so that an expression
    allocates one array, not one per operation (for arrays of ~1e4 vehicles, a third of an
    operation's time). Operands that may be scalars (constants, the command c*, the air x*) never
    take a result; any other name is an array (the state e*, a* and what follows from them).
    Other lines are kept."""
    indent = line[:len(line) - len(line.lstrip())]
    try:
        node = ast.parse(line.strip()).body[0]
    except SyntaxError:  # a def or an if header
        return [line]
    if not isinstance(node, ast.Assign) or len(node.targets) != 1:
        return [line]
    out: list[str] = []

    def visit(x):  # -> (source of the value, an array temporary of this line?, an array?)
        if isinstance(x, ast.BinOp) and type(x.op) in _UFUNCS:
            (a, ta, aa), (b, tb, ab) = visit(x.left), visit(x.right)
            ufunc, op = _UFUNCS[type(x.op)]
            if ta or tb:
                t = a if ta else b
                out.append(f"{ufunc}({a}, {b}, out={t})")
                return t, True, True
            t = f"_t{len(out)}"
            out.append(f"{t} = {a} {op} {b}")
            return t, aa or ab, aa or ab
        if isinstance(x, ast.UnaryOp) and isinstance(x.op, ast.USub) and not isinstance(x.operand, ast.Constant):
            a, ta, aa = visit(x.operand)
            if ta:
                out.append(f"negative({a}, out={a})")
                return a, True, True
            t = f"_t{len(out)}"
            out.append(f"{t} = -{a}")
            return t, aa, aa
        src = ast.unparse(x)
        scalar = isinstance(x, (ast.Constant, ast.UnaryOp)) or (isinstance(x, ast.Name) and _MAYBE_SCALAR.fullmatch(src))
        return src, False, not scalar

    target, value = node.targets[0], node.value
    if isinstance(target, ast.Tuple):
        if not isinstance(value, ast.Tuple) or len(value.elts) != len(target.elts):
            return [line]
        pairs = list(zip(target.elts, value.elts))
    else:
        pairs = [(target, value)]
    results = [visit(v)[0] for _, v in pairs]
    names = ", ".join(ast.unparse(t) for t, _ in pairs) + ","
    return [indent + x for x in out] + [f"{indent}{names} = {', '.join(results)},"]


def _rk4_floats(src: _Source, params: Params, e, cmd, ext, steps, h6: float) -> None:
    """The substep's body for floats: the four stages (steps: the offsets c of each next stage's
    state s + c k, h / 6 the weight of the sum), each RK4 combination and the constraint written
    per component."""
    em, n = src.emit, len(e)
    tup = lambda names: ", ".join(names) + ","  # noqa: E731
    stage_in = e
    for j, c in enumerate(steps, start=1):
        ks = [f"k{j}_{i}" for i in range(n)]
        _stage(src, params, stage_in, cmd, ext, ks)
        if c is not None:
            stage_in = [f"a{j}_{i}" for i in range(n)]
            em(f"{tup(stage_in)} = {tup(f'e{i} + {_r(c)} * {x}' for i, x in enumerate(ks))}")
    res = [f"y{i}" for i in range(n)]
    em(f"{tup(res)} = {tup(f'e{i} + {_r(h6)} * (k1_{i} + 2.0 * k2_{i} + 2.0 * k3_{i} + k4_{i})' for i in range(n))}")
    layout = state_layout(params)
    sl = layout.slices
    for i in range(sl["rotor_radps"].start, sl["rotor_radps"].stop):
        src.lo(f"y{i}", f"y{i}", "0.0")
        src.hi(f"y{i}", f"y{i}", _r(params.airframe.wmax_radps))
    if layout.attitude == "quaternion":
        qa = [f"y{i}" for i in range(sl["attitude"].start, sl["attitude"].stop)]
        em(f"norm = sqrt({' + '.join(f'{x} * {x}' for x in qa)})")
        em(f"{tup(qa)} = {tup(f'{x} / norm' for x in qa)}")
    em(f"return ({tup(res)})")


def _rk4_arrays(src: _Source, params: Params, e, cmd, ext, steps, h6: float) -> None:
    """The substep's body for (N,) arrays: the operations of `_rk4_floats`, in the same order (a
    member's bits are its float run's), each combination's first product taking the rest of it in
    place (out=): no temporary per operation."""
    em, n = src.emit, len(e)
    tup = lambda names: ", ".join(names) + ","  # noqa: E731
    stage_in = e
    for j, c in enumerate(steps, start=1):
        ks = [f"k{j}_{i}" for i in range(n)]
        _stage(src, params, stage_in, cmd, ext, ks)
        if c is not None:  # e + c k
            stage_in = [f"a{j}_{i}" for i in range(n)]
            for i, (a, x) in enumerate(zip(stage_in, ks)):
                em(f"{a} = {_r(c)} * {x}")
                em(f"add(e{i}, {a}, out={a})")
    res = [f"y{i}" for i in range(n)]
    for i, y in enumerate(res):  # e + h6 (k1 + 2 k2 + 2 k3 + k4), left to right
        em(f"{y} = 2.0 * k2_{i}")
        em(f"add(k1_{i}, {y}, out={y})")
        em(f"add({y}, 2.0 * k3_{i}, out={y})")
        em(f"add({y}, k4_{i}, out={y})")
        em(f"multiply({_r(h6)}, {y}, out={y})")
        em(f"add(e{i}, {y}, out={y})")
    layout = state_layout(params)
    sl = layout.slices
    for y in res[sl["rotor_radps"]]:
        src.lo(y, y, "0.0")
        src.hi(y, y, _r(params.airframe.wmax_radps))
    if layout.attitude == "quaternion":
        qa = res[sl["attitude"]]
        em(f"norm = sqrt({' + '.join(f'{x} * {x}' for x in qa)})")
        for x in qa:
            em(f"divide({x}, norm, out={x})")
    em(f"return ({tup(res)})")


@functools.lru_cache(maxsize=32)
def build(params: Params, is_float: bool):
    """(derivative(s, command, ext) -> ds/dt, substep(s, command, ext) -> the state after one RK4
    step of h = dt_s / substeps and the constraint, status(s) -> (terminal voltage [V], current [A],
    soc), applied(volts, s) -> the voltages c_i V_terminal applied at s, clamped, for the voltages
    asked (read as duty cycles); the last two None with the battery off), for floats (is_float) or
    (N,) arrays."""
    layout = state_layout(params)
    n = layout.size
    nr = params.airframe.rotor_count
    e = [f"e{i}" for i in range(n)]
    cmd = [f"c{i}" for i in range(nr)]
    ext = ["x0", "x1", "x2"]
    tup = lambda names: ", ".join(names) + ","  # noqa: E731
    src = _Source(is_float)
    em = src.emit

    em("def derivative(s, command, ext):", 0)
    em(f"{tup(e)} = s")
    em(f"{tup(cmd)} = command")
    em(f"{tup(ext)} = ext")
    _stage(src, params, e, cmd, ext, [f"k{i}" for i in range(n)])
    em(f"return ({tup(f'k{i}' for i in range(n))})")

    # one RK4 step as vehicle.integrator.rk4_step, then vehicle.model.make_constraint
    h = params.integration.dt_s / params.integration.substeps
    hh, h6 = 0.5 * h, h / 6.0
    em("def substep(s, command, ext):", 0)
    em(f"{tup(e)} = s")
    em(f"{tup(cmd)} = command")
    em(f"{tup(ext)} = ext")
    (_rk4_floats if is_float else _rk4_arrays)(src, params, e, cmd, ext, (hh, hh, h, None), h6)
    sl = layout.slices

    if params.battery.enabled:
        bat, a = params.battery, params.airframe
        w = [f"e{i}" for i in range(sl["rotor_radps"].start, sl["rotor_radps"].stop)]
        soc = f"e{sl['battery_soc'].start}"
        em("def status(s):", 0)
        em(f"{tup(e)} = s")
        _ocv(src, bat, soc, "ocv_v")
        em(f"power = {_r(a.drag_coeff_d)} * ({' + '.join(f'{x} * {x} * {x}' for x in w)}) * {_r(1.0 / bat.efficiency)}")
        _current(src, bat, "ocv_v", "power", "current_a")
        em(f"return (ocv_v - current_a * {_r(bat.r_int_ohm)}, current_a, {soc})")
        # the voltages applied at a state for the voltages asked: c_i V_terminal, clamped
        span = a.vmax_v - a.vmin_v
        em("def applied(volts, s):", 0)
        em("vt = status(s)[0]")
        em(f"{tup(cmd)} = volts")
        for i, c in enumerate(cmd):
            em(f"{c} = ({c} - {_r(a.vmin_v)}) / {_r(span)} * vt")
            src.lo(c, c, _r(a.vmin_v))
            src.hi(c, c, _r(a.vmax_v))
        em(f"return ({tup(cmd)})")
    ns = _namespace(params, is_float)
    lines = src.lines if is_float else [y for x in src.lines for y in _in_place(x)]
    exec("\n".join(lines) + "\n", ns)  # generated from the templates above only
    return ns["derivative"], ns["substep"], ns.get("status"), ns.get("applied")
