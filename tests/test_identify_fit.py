"""Identification of synthetic logs made by the batch core (vehicle.Simulation) with known
parameters, written as the SITL's bundles (sitl.bundle) into a tlog: the groups and the physical
parameters to the targets, the alignment, gaps and resets, bad input, the TOML round trip."""
import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.client import State
from gcs_scripts.identify import cli, fit, log, report
from gcs_scripts.identify.excitation import Excitation, ExcitationController, initial_params
from sitl.bundle import VehicleState, state_bundle
from sitl.geo import Home
from sitl.tlog import Tlog
from vehicle import Params, Simulation, load_params
from wire.controls import controls_from_volts, volts_from_controls

SECONDS = 12.0


def truth_params() -> Params:
    """A vehicle off the paper's: mass 0.6 kg, Izz +20 %, Bm -10 %, at the excitation's start."""
    a = Params().airframe
    p = Params().replace("airframe", mass_kg=0.6, izz_kgm2=1.2 * a.izz_kgm2, motor_bm_radps2_per_v=0.9 * a.motor_bm_radps2_per_v)
    return dataclasses.replace(p, initial=initial_params(Params()).initial)


def write_log(path, truth: Params, seconds: float = SECONDS, drop=(), reset_at=None, volts=None):
    """Fly the excitation on vehicle.Simulation and record it as the SITL would: the controls in,
    each bundle out. drop: frames whose bundle is lost; reset_at: frame at which the vehicle is
    reset to t = 0 (and the excitation restarted); volts: fixed voltages instead of the controller."""
    home, veh, gcs = Home(), mavlink2.MAVLink(None, srcSystem=1, srcComponent=1), mavlink2.MAVLink(None, srcSystem=255)
    ex = Excitation(duration_s=seconds)
    ctl = ExcitationController(initial_params(Params()), ex)
    ctl.reset()
    sim = Simulation(truth)
    tlog = Tlog(str(path))
    for msg in state_bundle(VehicleState(sim, home, home.projection)):
        tlog.write(msg.pack(veh))
    for n in range(ex.n_frames):
        if n == reset_at:
            sim.reset()
            ctl.reset()
        s = State(sim.t_us, sim.pos_enu_m, sim.vel_enu_mps, sim.quat_wxyz_enu_flu, sim.rates_radps_flu, sim.volts_v,
                  sim.rotor_radps)
        c = [float(x) for x in controls_from_volts(volts or ctl.update(sim.t_s, s), truth.airframe)]
        tlog.write(gcs.hil_actuator_controls_encode(sim.t_us, c + [0.0] * 12, 0, 0).pack(gcs))
        sim.step(volts_from_controls(c, truth.airframe))
        if n not in drop:
            for msg in state_bundle(VehicleState(sim, home, home.projection)):
                tlog.write(msg.pack(veh))
    tlog.close()
    return path


def groups_of(a) -> dict:
    """The groups motion determines, from an airframe (plus frame)."""
    lb = a.arm_length_m * a.thrust_coeff_b
    return {"am2": a.motor_am2_per_rad, "bm": a.motor_bm_radps2_per_v, "b_over_m": a.thrust_coeff_b / a.mass_kg,
            "lb_ixx": lb / a.ixx_kgm2, "lb_iyy": lb / a.iyy_kgm2, "d_izz": a.drag_coeff_d / a.izz_kgm2,
            "jr_ixx": a.rotor_inertia_kgm2 / a.ixx_kgm2, "jr_iyy": a.rotor_inertia_kgm2 / a.iyy_kgm2,
            "iyz_ixx": (a.iyy_kgm2 - a.izz_kgm2) / a.ixx_kgm2, "izx_iyy": (a.izz_kgm2 - a.ixx_kgm2) / a.iyy_kgm2,
            "ixy_izz": (a.ixx_kgm2 - a.iyy_kgm2) / a.izz_kgm2}


def error(value: float, true: float) -> float:
    """Relative error; absolute for a true value of zero (the coupling (Ixx - Iyy) / Izz here)."""
    return abs(value - true) / (abs(true) or 1.0)


TIGHT = ("am2", "bm", "b_over_m", "lb_ixx", "lb_iyy", "d_izz")


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory):
    return write_log(tmp_path_factory.mktemp("identify") / "clean.tlog", truth_params())


def test_groups_and_physical_parameters_to_the_targets(clean_log):
    truth = truth_params().airframe
    ident, est, _ = cli.identify(clean_log, truth.mass_kg, truth.arm_length_m)
    for name, true in groups_of(truth).items():
        assert error(ident.groups[name][0], true) < (1e-5 if name in TIGHT else 1e-4), name
        assert abs(ident.groups[name][0] - true) < ident.groups[name][1] * 5 + 1e-12, name   # the interval covers it
    for key in ("izz_kgm2", "rotor_inertia_kgm2", "drag_coeff_d"):
        assert error(ident.physical[key][0], getattr(truth, key)) < 1e-4, key
    for key in ("thrust_coeff_b", "ixx_kgm2", "iyy_kgm2", "motor_am2_per_rad", "motor_bm_radps2_per_v"):
        assert error(ident.physical[key][0], getattr(truth, key)) < 1e-5, key
    assert error(ident.b_over_m_accel[0], groups_of(truth)["b_over_m"]) < 1e-4   # int16 mG alone


def test_a_one_frame_voltage_shift_is_detected_and_costs_am2(clean_log):
    lg = log.read(str(clean_log))
    assert fit.check_alignment(lg, lg.dt_s)[0] < 1e-3
    shifted = fit.fit_motor(fit.pairs(lg, shift=-1), lg.dt_s)
    assert error(shifted["am2"], truth_params().airframe.motor_am2_per_rad) > 1e-2
    rolled = dataclasses.replace(lg, segments=tuple(dataclasses.replace(s, volts_v=np.roll(s.volts_v, 1, axis=0))
                                                    for s in lg.segments))
    with pytest.raises(log.LogError, match="1 frame later"):
        fit.check_alignment(rolled, lg.dt_s)


def test_gaps_and_a_reset_are_skipped_not_bridged(tmp_path):
    truth = truth_params()
    path = write_log(tmp_path / "gaps.tlog", truth, drop=(300, 301, 302, 650), reset_at=800)
    lg = log.read(str(path))
    assert (lg.gaps, lg.resets, len(lg.segments)) == (2, 1, 4)
    # lost: the 4 frames touching the bundles of t_301..t_303, the 2 touching t_651, the one across the reset
    assert lg.n_frames == 1200 - 4 - 2 - 1
    ident, _, _ = cli.identify(path, truth.airframe.mass_kg, truth.airframe.arm_length_m)
    for name in TIGHT:
        assert error(ident.groups[name][0], groups_of(truth.airframe)[name]) < 1e-5, name


def test_a_log_without_bundles_says_so(tmp_path):
    mav = mavlink2.MAVLink(None, srcSystem=1)
    tlog = Tlog(str(tmp_path / "hb.tlog"))
    for _ in range(3):
        tlog.write(mav.heartbeat_encode(2, 0, 0, 0, 0).pack(mav))
    tlog.close()
    with pytest.raises(log.LogError, match="no lock-step bundle"):
        log.read(str(tmp_path / "hb.tlog"))


def test_on_the_ground_nothing_is_identified(tmp_path):
    truth = truth_params()
    grounded = dataclasses.replace(truth, initial=Params().initial)
    path = write_log(tmp_path / "ground.tlog", grounded, seconds=2.0, volts=(0.5,) * 4)
    with pytest.raises(fit.IdentificationError, match="on the ground"):
        cli.identify(path, 0.6, 0.225)


def test_too_little_excitation_names_the_parameters(tmp_path):
    truth = truth_params()
    hover = dataclasses.replace(truth, initial=initial_params(truth).initial)
    from vehicle import hover_voltage_v
    path = write_log(tmp_path / "hover.tlog", hover, seconds=2.0, volts=(hover_voltage_v(truth.airframe),) * 4)
    with pytest.raises(fit.IdentificationError) as e:
        cli.identify(path, 0.6, 0.225)
    text = str(e.value)
    assert "am2:" in text and "iyz_ixx:" in text and "q r (pitch rate times yaw rate)" in text


def test_toml_round_trip(clean_log, tmp_path):
    truth = truth_params().airframe
    ident, _, _ = cli.identify(clean_log, truth.mass_kg, truth.arm_length_m)
    params = report.params_of(ident, Params(), truth.arm_length_m)
    loaded = report.write_toml(tmp_path / "id.toml", ident, params, "test")
    assert loaded == load_params(tmp_path / "id.toml") == params
    assert loaded.airframe.mass_kg == truth.mass_kg and loaded.integration.dt_s == 0.01
