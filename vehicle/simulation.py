"""A running simulation of one vehicle or of a batch of N, one frame per `step`.

Time is t_k = k dt_s, k counted as an integer so that it never drifts. The state is a tuple laid
out by `layout` (vehicle/state.py); views read it by component name and return tuples of entries
(floats for one vehicle, (N,) arrays for a batch), in ENU/FLU unless named otherwise.
"""
from __future__ import annotations

import dataclasses
import math
import operator

import numpy as np

from . import frames
from .integrator import make_frame_stepper
from .mixer import about_centre, mixer_matrix, rotor_layout
from .air import AirField
from .extended import build as build_extended
from .faults import NO_EFFECT, Timeline, with_engine
from .inflow import disc_area_m2, thrust_change_n
from .model import FLOAT, NUMPY, quat_rotation
from .params import InitialState, Params, validate
from .state import initial_state, state_layout
from .wind import WindField

IN_PLACE_MIN_N = 64
"""The smallest batch that runs the generated code's in-place form (vehicle.extended.build): below,
numpy's out= costs more than the temporaries it saves (1.6x the time at N = 1)."""


class Simulation:
    def __init__(self, params: Params, n: int | None = None, seeds=None, faults=()):
        """n None: one vehicle (float components); n an int: a batch of n vehicles.

        seeds: the wind seed of each vehicle (default, read at each reset: params.wind.seed for one
        vehicle, params.wind.seed + i for vehicle i of a batch). faults: vehicle.faults.Fault
        records on the sim-time clock (vehicle/faults.py), the same for every member of a batch;
        a fault that does not apply to these parameters is a vehicle.faults.FaultError.
        """
        validate(params)
        self.n = n
        self.params = params
        self._be = FLOAT if n is None else NUMPY
        self._seeds = seeds
        self._canonical = (None, None)
        """(these parameters, the one object of their value) for `batch_key`."""
        self.faults = Timeline(faults, params)
        self.reset()

    # --- running -----------------------------------------------------------------------------

    def reset(self, params: Params | None = None) -> None:
        """Back to the initial state at t = 0, the wind generators reseeded."""
        if params is not None:
            validate(params)
            self.faults = Timeline(self.faults.faults, params)
            self.params = params
        p = self.params
        self._effect = NO_EFFECT
        self._changes = list(self.faults.changes)
        self._next_fault_k = self._changes.pop(0) if self._changes else -1
        self._build(p)
        self.layout = state_layout(p)
        self._slices = self.layout.slices
        seeds = self._seeds
        if seeds is None:
            seeds = p.wind.seed if self.n is None else [p.wind.seed + i for i in range(self.n)]
        if seeds is _ONE_STREAM:   # an engine of step_together: its wind is off, nothing reads its draws
            rngs = [np.random.default_rng(0)] * self.n
        else:
            rngs = np.random.default_rng(seeds) if self.n is None else [np.random.default_rng(s) for s in seeds]
        h = p.integration.dt_s / p.integration.substeps
        self.wind = WindField(self._force_wind(p), h, rngs)
        """The paper's wind force (switched off under the air model)."""
        self.air = AirField(p.air, h, rngs) if p.air.model == "air" else None
        """The air's velocity (vehicle.air) under the air model, else None."""
        self.k = 0
        self.state = self._broadcast(initial_state(p))
        self.volts_v = self._broadcast((p.airframe.vmin_v,) * p.airframe.rotor_count)
        self._before = None
        self.external_air_enu = None
        """An air velocity from outside the vehicle (another's downwash), m/s, ENU, or None: set by
        set_external_air_ned, held until set again; a reset clears it."""

    def set_params(self, params: Params) -> None:
        """Airframe, ground and wind parameters from the next step on (integration ones need a reset)."""
        validate(params)
        old = self.params
        if (params.integration != old.integration or params.airframe.frame != old.airframe.frame
                or params.air.model != old.air.model or params.battery.enabled != old.battery.enabled):
            raise ValueError("frame, dt, h, attitude form, wind model and battery on/off change only with reset(params)")
        self.faults = Timeline(self.faults.faults, params)
        self.params = params
        self._build(params)
        h = params.integration.dt_s / params.integration.substeps
        self.wind.set_params(self._force_wind(params), h)
        if self.air is not None:
            self.air.set_params(params.air, h)

    @staticmethod
    def _force_wind(p: Params):
        return dataclasses.replace(p.wind, enabled=False) if p.air.model == "air" and p.wind.enabled else p.wind

    def set_faults(self, faults) -> None:
        """Replace the fault timeline (vehicle.faults.Fault records, sim time) from frame k on: the
        faults acting at t_k act from this frame; a FaultError changes nothing."""
        timeline = Timeline(faults, self.params)
        self.faults = timeline
        self._changes = [k for k in timeline.changes if k > self.k]
        self._next_fault_k = self._changes.pop(0) if self._changes else -1
        self._apply_faults(self.k)

    def _apply_faults(self, k: int) -> None:
        """The faults' effect at frame k: the model rebuilt with it, stuck rotors set to their speed,
        and where a payload moves the centre of mass by dc [m FLU], the state's position and
        velocity (those of the centre of mass) moved with it: by R dc and R (w x dc), the airframe
        where it was, the payload moving with it."""
        before = self._effect.com_m_flu
        self._effect = self.faults.effect(k)
        self._build(self.params)
        rotor0 = self._slices["rotor_radps"].start
        dc = tuple(a - b for a, b in zip(self._effect.com_m_flu, before))
        if any(dc):
            p, q, r = self.rates_radps_flu
            moved = (frames.quat_rotate(self.quat_wxyz_enu_flu, dc),
                     frames.quat_rotate(self.quat_wxyz_enu_flu, (q * dc[2] - r * dc[1], r * dc[0] - p * dc[2],
                                                                 p * dc[1] - q * dc[0])))
            s = list(self.state)
            for name, shift in zip(("pos_enu_m", "vel_enu_mps"), moved):
                i0 = self._slices[name].start
                for i in range(3):
                    s[i0 + i] = s[i0 + i] + shift[i]
            self.state = tuple(s)
        if self._effect.stuck:
            s = list(self.state)
            for i, speed in self._effect.stuck:
                if speed is not None:
                    s[rotor0 + i] = speed if self.n is None else np.full(self.n, float(speed))
            self.state = tuple(s)

    def _build(self, params: Params) -> None:
        p = self._effect.params(params)
        a = p.airframe
        rotors = with_engine(self._effect.rotors, p)
        in_place = self.n is not None and self.n >= IN_PLACE_MIN_N
        self._stepper = make_frame_stepper(p, self._be, in_place, rotors)
        _, self._battery, self._applied = build_extended(p, self._be is FLOAT, in_place, rotors)   # None, None: battery off
        self._pack = (None, None)  # (a state, the battery's status at it)
        self._batch_id = _UNKNOWN
        """`batch_key`'s part besides k, found at its next call."""
        if rotors is None:
            self._mixer = mixer_matrix(rotor_layout(a.frame, a.arm_length_m), a.thrust_coeff_b, a.drag_coeff_d).tolist()
        else:
            layout = about_centre(rotor_layout(a.frame, a.arm_length_m), rotors.com_m_flu)
            self._mixer = (mixer_matrix(layout, a.thrust_coeff_b, a.drag_coeff_d) * np.array(rotors.thrust)).tolist()
        self._inflow = (p.air.density_kgpm3, disc_area_m2(p.ground_effect.rotor_radius_m, len(self._mixer[0])),
                        p.integration.dt_s / a.mass_kg)
        """The external air's constants: rho [kg/m^3], the rotors' disc area [m^2], dt / m [s/kg]."""

    def step(self, volts_v) -> None:
        """Advance one frame with one motor voltage per rotor (each clamped to [Vmin, Vmax]), held over it.
        A non-finite voltage is a ValueError and changes nothing."""
        if not (all(map(math.isfinite, volts_v)) if self.n is None else np.all(np.isfinite(volts_v))):
            raise ValueError(f"motor voltages must be finite, got {volts_v}")
        a = self.params.airframe
        vmin, vmax = a.vmin_v, a.vmax_v
        if self.n is None:   # min(max(v, vmin), vmax) written out: the same value, 4x faster
            volts = tuple([vmin if v < vmin else vmax if v > vmax else v for v in volts_v])
        else:
            volts = tuple(self._be.minimum(self._be.maximum(v, vmin), vmax) for v in volts_v)
        if self.k == self._next_fault_k:   # faults off: this comparison is all they cost
            self._apply_faults(self.k)
            self._next_fault_k = self._changes.pop(0) if self._changes else -1
        self._before = self.state
        field = self.air or self.wind
        if self.external_air_enu is not None:   # off: this comparison is all it costs
            force_enu = self.inflow_force_enu()
            if self.air is not None:
                field = _AirWith(self.air, self.external_air_enu)
        if self._battery is None:
            self.state = self._stepper(self.state, volts, self.t_s, field)
            self.volts_v = volts
        else:  # the pack's status at the state, sampled by the step, then at t_k for the voltages applied
            self.state = self._stepper(self.state, volts, self.t_s, field, self.battery)
            self.volts_v = self._applied(volts, self.battery)
        if self.external_air_enu is not None:
            self._push(force_enu)
        self.k += 1

    def batch_key(self):
        """For a single vehicle whose next frame can be integrated on the batch core together
        with others' (`step_together`): what must be equal among them (the parameters a frame
        reads, and k; not the initial state or the wind seed, which only a reset reads).
        None where it cannot: a batch itself, a fault timeline, the battery or the air model on,
        wind on (its random part is drawn per vehicle), or external air. The part besides k is
        found again only after what it reads changed (`_build`, external air)."""
        if self._batch_id is _UNKNOWN:
            self._batch_id = self._batch_identity()
        return None if self._batch_id is None else (self._batch_id, self.k)

    def _batch_identity(self):
        p = self.params
        if (self.n is not None or self.faults.faults or self._battery is not None or self.air is not None
                or p.wind.enabled or self.external_air_enu is not None):
            return None
        if self._canonical[0] is not p:   # equal parameters of other vehicles: one object, compared by identity
            if len(_CANONICAL) >= MAX_CANONICAL:
                _CANONICAL.clear()
            framed = dataclasses.replace(p, initial=_INITIAL, wind=dataclasses.replace(p.wind, seed=0))
            self._canonical = (p, _CANONICAL.setdefault(framed, framed))
        return id(self._canonical[1])

    @staticmethod
    def step_together(sims, volts) -> Simulation:
        """One frame of each of `sims` (single vehicles of one `batch_key`) with volts[i], on the
        batch core at once: each ends as its own step(volts[i]) would, bit for bit. A non-finite
        voltage is a ValueError and changes nothing. Returns the batch simulation, whose views
        (pos_enu_m, specific_force_flu, ...) are those of every vehicle in order, as (n,) arrays,
        until the next step_together. The batch runs on an engine of one of a few sizes
        (`_engine_size`; the rows beyond n repeat the first vehicle's), so that batches of varying
        sizes reuse a few engines. Each vehicle then keeps its state as its row of the batch's
        arrays (`state`), where its next batch takes it from."""
        first, n = sims[0], len(sims)
        size = _engine_size(n)
        key = first.batch_key()[0], size
        engine = _engines.get(key)
        if engine is None:
            if len(_engines) >= MAX_ENGINES:
                _engines.clear()
            engine = _engines[key] = Simulation(first.params, n=size, seeds=_ONE_STREAM)
        before = _gather(sims, size)
        engine.state = tuple(before)
        engine.k = first.k
        engine.step(_columns(volts, size))
        after = np.stack(engine.state)
        applied = list(zip(*(c[:n].tolist() for c in engine.volts_v)))
        pad = size - n
        for i, (s, v) in enumerate(zip(sims, applied)):   # each keeps its rows until they are read
            s._before_state, s._before_row = None, (before, i)
            s._state, s._state_row = None, (after, i)
            s.volts_v = v
            s.k += 1
        if not pad:
            return engine
        view = _shallow_copy(engine)
        view.n = n
        view.state, view._before, view.volts_v = (tuple(c[:n] for c in x) for x in (engine.state, engine._before,
                                                                                   engine.volts_v))
        return view

    # --- the state: a tuple, or a vehicle's row of a batch's arrays until it is read --------------

    @property
    def state(self) -> tuple:
        """The state of t_k, a tuple laid out by `layout` (floats; (n,) arrays for a batch). A
        vehicle stepped on the batch core (`step_together`) keeps it as its row of the batch's
        arrays until it is read (then once as a tuple), so that the next batch takes it from there."""
        if self._state is None:
            self._state = _row_of(self._state_row)
        return self._state

    @state.setter
    def state(self, value) -> None:
        self._state, self._state_row = value, None

    @property
    def _before(self):
        """The state before the last step, as `state` (None before the first and after a reset)."""
        if self._before_state is None and self._before_row is not None:
            self._before_state = _row_of(self._before_row)
        return self._before_state

    @_before.setter
    def _before(self, value) -> None:
        self._before_state, self._before_row = value, None

    @property
    def t_s(self) -> float:
        return self.k * self.params.integration.dt_s

    @property
    def t_us(self) -> int:
        return round(self.k * self.params.integration.dt_s * 1e6)

    # --- from outside the vehicle (other vehicles: vehicle/interactions.py) --------------------------

    def add_velocity_ned(self, dv_ned) -> None:
        """Add the velocity change dv_ned [m/s, NED] to the state now (a contact's impulse over the
        mass). It shows in the next frame's specific force, as a knock does on an accelerometer."""
        vel = self._slices["vel_enu_mps"]
        s = list(self.state)
        s[vel] = map(operator.add, s[vel], self._broadcast(frames.ned_to_enu(dv_ned)))
        self.state = tuple(s)

    def set_external_air_ned(self, air_ned) -> None:
        """The air velocity [m/s, NED] the vehicle feels from outside (another vehicle's downwash)
        from the next frame on, held until set again; None or zero: none (the step is then unchanged).
        It acts (docs/model.md section 18) through the rotors' thrust, T_h = b sum W_i^2 changed
        by momentum theory for air crossing the discs along their axis (vehicle/inflow.py), and
        under the air model also as air velocity added to the wind's, which the drag sees."""
        air = None if air_ned is None else self._broadcast(frames.ned_to_enu(air_ned))
        self.external_air_enu = air if air is not None and any(np.any(c != 0.0) for c in air) else None
        self._batch_id = _UNKNOWN

    def inflow_force_enu(self):
        """The thrust change the external air makes at this state [N, ENU]: (T - T_h) along the
        rotors' axis, T_h the thrust U1 of the rotor speeds, T of vehicle.inflow for the air's
        component crossing the discs downwards (rotors of the ground effect's radius); zero with
        no external air."""
        if self.external_air_enu is None:
            return self._broadcast((0.0, 0.0, 0.0))
        rho, area, _ = self._inflow
        ax, ay, az = frames.quat_rotate(self.quat_wxyz_enu_flu, (0.0, 0.0, 1.0))
        wx, wy, wz = self.external_air_enu
        thrust = sum(map(operator.mul, self._mixer[0], (w * w for w in self.rotor_radps)))
        change = thrust_change_n(thrust, -(wx * ax + wy * ay + wz * az), rho, area)   # along -axis: into the wake
        return (change * ax, change * ay, change * az)

    def _push(self, force_enu) -> None:
        """The constant force_enu [N, ENU] over the frame just stepped: velocity + F dt / m, position
        + F dt^2 / (2 m). Exact (to rounding) where the translational acceleration does not depend
        on position or velocity (the paper's model off the ground), the frame's RK4 of v' = a + F/m
        adding just these; first order in dt with drag or ground contact."""
        dt_per_m = self._inflow[2]
        dt = self.params.integration.dt_s
        s = list(self.state)
        i, j = self._slices["pos_enu_m"].start, self._slices["vel_enu_mps"].start
        for k, f in enumerate(force_enu):
            dv = f * dt_per_m
            s[i + k] += 0.5 * dt * dv
            s[j + k] += dv
        self.state = tuple(s)

    # --- a frame as plain data ------------------------------------------------------------------

    def frame(self) -> tuple:
        """Frame k as plain, picklable tuples: (k, state, state before the last step or None,
        volts_v, random wind force in N ENU). With the parameters, that is all the views read."""
        return (self.k, self.state, self._before, self.volts_v, self.wind.random_enu)

    def showing(self, frame: tuple) -> Simulation:
        """A copy whose views show `frame` (of `frame()`, from a simulation with these parameters);
        this one is untouched. Only for reading: its wind generators are this one's."""
        view = _shallow_copy(self)
        view.k, view.state, view._before, view.volts_v, random_enu = frame
        view.wind = _shallow_copy(self.wind)
        view.wind.random_enu = random_enu
        return view

    # --- views -----------------------------------------------------------------------------------

    @property
    def pos_enu_m(self):
        return self.state[self._slices["pos_enu_m"]]

    @property
    def vel_enu_mps(self):
        return self.state[self._slices["vel_enu_mps"]]

    @property
    def quat_wxyz_enu_flu(self):
        return self.state_quat(self.state)

    @property
    def euler_rad(self):
        """(roll, pitch, yaw) Z-Y-X, ENU/FLU."""
        att = self.state[self._slices["attitude"]]
        return att if self.layout.attitude == "euler" else frames.quat_to_euler(att)

    @property
    def rates_radps_flu(self):
        return self.state[self._slices["rates_radps_flu"]]

    @property
    def rotor_radps(self):
        return self.state[self._slices["rotor_radps"]]

    @property
    def specific_force_flu(self):
        """Body specific force averaged over the last frame, m/s^2, FLU: (delta v / dt + g e3)
        rotated into the body at the frame's mid attitude. Before the first frame: the vehicle
        taken as at rest (g e3)."""
        g = self.params.airframe.gravity_mps2
        q_after = self.quat_wxyz_enu_flu
        if self._before is None:
            return self._broadcast(frames.quat_rotate_inverse(q_after, (0.0, 0.0, g)))
        dt = self.params.integration.dt_s
        vel = self._slices["vel_enu_mps"]
        v0, v1 = self._before[vel], self.state[vel]
        f_world = ((v1[0] - v0[0]) / dt, (v1[1] - v0[1]) / dt, (v1[2] - v0[2]) / dt + g)
        q_mid = frames.quat_normalise(tuple(map(operator.add, self.state_quat(self._before), q_after)))
        f_body = frames.quat_rotate_inverse(q_mid, f_world)
        return f_body if self.n is None else self._broadcast(f_body)   # floats of floats already

    @property
    def battery(self):
        """(terminal voltage [V], current [A], state of charge 0..1) at t_k; None with the battery off.
        Computed once per state (a state is a tuple, replaced, never changed in place)."""
        if self._battery is None:
            return None
        if self._pack[0] is not self.state:
            self._pack = (self.state, self._battery(self.state))
        return self._pack[1]

    @property
    def battery_consumed_mah(self):
        """Charge drawn since the reset, mAh (None with the battery off)."""
        if self._battery is None:
            return None
        b = self.params.battery
        return (b.soc_init - self.state[self._slices["battery_soc"].start]) * b.capacity_mah

    def aero_enu(self):
        """(air velocity [m/s, ENU] at the vehicle from t_k on, aerodynamic force [N, ENU]: body and
        rotor drag of the relative air at the state of t_k, docs/model.md sections 13-14). The air
        velocity is zero under the paper's force model (the relative air is then -v); under the air
        model it includes the external air (set_external_air_ned). The force is zero with drag off.
        Floats or (N,) arrays."""
        from .drag import make_drag
        zero = self._broadcast((0.0, 0.0, 0.0))
        air = self.air.update(self.t_s, self.pos_enu_m) if self.air is not None else zero
        if self.air is not None and self.external_air_enu is not None:
            air = tuple(map(operator.add, air, self.external_air_enu))
        if not self.params.drag.enabled:
            return self._broadcast(air), zero
        vx, vy, vz = self.vel_enu_mps
        ax, ay, az = air
        rot = quat_rotation(self.quat_wxyz_enu_flu, self._be)
        force = make_drag(self.params, self._be)(rot, (ax - vx, ay - vy, az - vz), sum(self.rotor_radps))
        return self._broadcast(air), self._broadcast(force)

    def rotor_inputs(self):
        """(U1 [N], U2, U3, U4 [N m]) of the current rotor speeds (docs/model.md section 2), each
        propeller's thrust and torque times its fault's factor (vehicle/faults.py)."""
        sq = [w * w for w in self.rotor_radps]
        return tuple(sum(map(operator.mul, row, sq)) for row in self._mixer)

    def state_quat(self, state):
        """The attitude quaternion (w, x, y, z), ENU/FLU, of a state tuple."""
        att = state[self._slices["attitude"]]
        return att if self.layout.attitude == "quaternion" else frames.euler_to_quat(*att)

    # --- helpers -------------------------------------------------------------------------------

    def _broadcast(self, comps):
        if self.n is None:
            return tuple(map(float, comps))
        return tuple(np.full(self.n, c, dtype=float) if np.ndim(c) == 0 else np.array(c, dtype=float)
                     for c in comps)

    def set_state(self, state) -> None:
        """Replace the state tuple (laid out by `layout`, e.g. built with `layout.pack`; floats or arrays)."""
        if len(state) != self.layout.size:
            raise ValueError(f"state has {len(state)} entries, expected {self.layout.size} ({self.layout})")
        self.state = self._broadcast(state)


_CANONICAL: dict[Params, Params] = {}
"""One object for equal parameters of a frame (`batch_key`): vehicles whose parameters are equal
but for their initial states and wind seeds share a key without comparing them field by field
every frame."""
_INITIAL = InitialState()
_UNKNOWN = object()
_ONE_STREAM = object()
"""The seeds of an engine of `step_together`: its vehicles' wind is off (their batch key says so),
so its rows share one generator (building a thousand takes ~14 ms)."""
_engines: dict[tuple[int, int], Simulation] = {}
"""The batch simulations of `step_together`, by (canonical parameters' id, size)."""
MAX_ENGINES = 64


def _engine_size(n: int) -> int:
    """The engine size for a batch of n: n rounded up to a quarter of its power of two (at least 8),
    so that four engines serve each octave of sizes (building one costs 3-6 ms, a flight's first
    frames see many sizes) and a spare row costs only its arithmetic (~0.3 us a frame, against
    ~600 us for the engine's numpy calls, whatever its size)."""
    step = max(8, (1 << (n - 1).bit_length()) // 4)
    return -(-n // step) * step


def _row_of(row) -> tuple:
    """A vehicle's state from its row (batch array (entries, size), column) as a tuple of floats."""
    array, i = row
    return tuple(array[:, i].tolist())


def _gather(sims, size: int) -> np.ndarray:
    """The states of single vehicles as one (entries, size) float array, column j that of sims[j]
    (taken from its batch row where it has one, else from its tuple), the columns beyond len(sims)
    repeating the first (a row's arithmetic is its own)."""
    n = len(sims)
    sources: dict[int, tuple] = {}   # id(batch array) -> (the array, columns here, its columns there)
    loose = []
    for j, s in enumerate(sims):
        row = s._state_row
        if row is None:
            loose.append(j)
            continue
        source = sources.get(id(row[0]))
        if source is None:
            sources[id(row[0])] = (row[0], [j], [row[1]])
        else:
            source[1].append(j)
            source[2].append(row[1])
    out = np.empty((sims[0].layout.size, size))
    for array, here, there in sources.values():
        out[:, here] = array[:, there]
    if loose:
        out[:, loose] = np.array([sims[j].state for j in loose], dtype=float).T
    out[:, n:] = out[:, :1]
    return out


def _columns(rows, size: int) -> tuple:
    """Rows (one tuple of floats per vehicle) as a batch's components: one (size,) float array per
    entry, the rows beyond len(rows) repeating the first (a row's arithmetic is its own)."""
    n = len(rows)
    columns = np.empty((len(rows[0]), size))
    columns[:, :n] = np.array(rows, dtype=float).T
    columns[:, n:] = columns[:, :1]
    return tuple(columns)


MAX_CANONICAL = 1024


class _AirWith:
    """An AirField's velocity plus a constant one [m/s, ENU] (the external air), for the stepper."""

    def __init__(self, air: AirField, extra_enu):
        self._air, self._extra = air, extra_enu

    def update(self, t_s, pos_enu_m):
        return tuple(map(operator.add, self._air.update(t_s, pos_enu_m), self._extra))

    def advance(self) -> None:
        self._air.advance()


def _shallow_copy(obj):
    """A new object of obj's class sharing obj's attribute values (4x faster than copy.copy)."""
    clone = object.__new__(type(obj))
    clone.__dict__.update(obj.__dict__)
    return clone
