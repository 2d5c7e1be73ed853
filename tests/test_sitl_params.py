"""The MAVLink parameter protocol against the real process, and the table behind it."""
from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from wire import params as wire_params
from support.sitl import Client, running_sitl
from vehicle import ParamError, Params

REQUIRED = ("SIM_MASS SIM_IXX SIM_IYY SIM_IZZ SIM_ARM_L SIM_KT SIM_KD SIM_JR SIM_MOT_AM2 SIM_MOT_BM SIM_VMIN "
            "SIM_VMAX SIM_WMAX SIM_GRAVITY SIM_DT SIM_H SIM_FRAME SIM_ATT_EULER SIM_GROUND WIND_ENABLE WIND_SEED "
            "WIND_SIGMA WIND_TAU WIND_GUST_T0 WIND_GUST_T1 WIND_GUST_X WIND_GUST_Y WIND_GUST_Z INIT_X INIT_Y INIT_Z "
            "INIT_VX INIT_VY INIT_VZ INIT_ROLL INIT_PITCH INIT_YAW INIT_P INIT_Q INIT_R "
            "INIT_W1 INIT_W2 INIT_W3 INIT_W4").split()
DT_US = 10_000
M, G, B = 0.468, 9.81, 2.98e-6
W_H = math.sqrt(M * G / (4 * B))
C_H = 0.005 * W_H ** 2 / 900.0 / 16.8


def test_table_covers_every_model_wind_and_initial_field():
    covered = {(s.section, s.field, s.index) for s in wire_params.TABLE}
    p = Params()
    for section in ("airframe", "ground", "wind", "integration", "initial"):
        sec = getattr(p, section)
        for f in dataclasses.fields(sec):
            v = getattr(sec, f.name)
            for index in (range(len(v)) if isinstance(v, tuple) else (None,)):
                assert (section, f.name, index) in covered, (section, f.name, index)
    assert len(covered) == len(wire_params.TABLE)
    assert set(REQUIRED) <= set(wire_params.BY_NAME)


def test_table_defaults_and_codes():
    v = wire_params.values(Params())
    assert (v["SIM_FRAME"], v["SIM_ATT_EULER"], v["SIM_GROUND"], v["WIND_ENABLE"]) == (0.0, 0.0, 1.0, 0.0)
    assert v["SIM_MASS"] == 0.468 and v["INIT_Z"] == 0.0 and v["INIT_W1"] == 0.0
    p = wire_params.with_value(Params(), "SIM_FRAME", 1.0)
    assert p.airframe.frame == "x"
    with pytest.raises(ParamError):
        wire_params.with_value(Params(), "SIM_FRAME", 0.5)
    with pytest.raises(ParamError):
        wire_params.with_value(Params(), "SIM_DT", 0.0)


def test_float32_values_read_as_their_shortest_decimal():
    import numpy as np
    assert wire_params.from_float32(float(np.float32(0.468))) == 0.468


@pytest.fixture(scope="module")
def sitl():
    with running_sitl("--param", "INIT_Z=1", *(a for i in range(1, 5) for a in ("--param", f"INIT_W{i}={W_H!r}"))) as s:
        yield s


def _read(client, name: str):
    client.send(mavlink2.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    return client.wait("PARAM_VALUE", pred=lambda m: m.param_id == name)


def test_param_list_complete_with_index_and_count(client):
    client.send(mavlink2.MAVLink_param_request_list_message(1, 1))
    got = {}
    for m in client.messages(3.0):
        if m.get_type() == "PARAM_VALUE":
            got[m.param_index] = m
            if len(got) == len(wire_params.TABLE):
                break
    n = len(wire_params.TABLE)
    assert sorted(got) == list(range(n))
    assert all(m.param_count == n and m.param_type == mavlink2.MAV_PARAM_TYPE_REAL32 for m in got.values())
    names = {m.param_id: m.param_value for m in got.values()}
    assert set(REQUIRED) <= set(names)
    assert names["SIM_MASS"] == pytest.approx(0.468) and names["INIT_Z"] == 1.0 and names["SIM_DT"] == pytest.approx(0.01)


def test_param_read_by_index_and_name(client):
    i = wire_params.INDEX["SIM_KT"]
    client.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"", i))
    by_index = client.wait("PARAM_VALUE")
    assert by_index.param_id == "SIM_KT" and by_index.param_index == i
    assert _read(client, "SIM_KT").param_value == pytest.approx(2.98e-6)


def test_param_set_mass_acts_from_next_step(client):
    """Hover commands for 0.468 kg holding 0.5 kg: a = m0 g / m - g = -0.628 m/s^2, so after 0.1 s
    the vehicle has sunk 0.5 a t^2 = 3.14 mm (rotors already at speed, so thrust is constant)."""
    client.step(0, [C_H] * 4)
    client.param_set("SIM_MASS", 0.5)
    assert client.wait("PARAM_VALUE").param_value == 0.5
    z0 = client.step(DT_US, [C_H] * 4)[0].z
    z = z0
    for k in range(2, 12):
        z = client.step(k * DT_US, [C_H] * 4)[0].z
    a = M * G / 0.5 - G
    t = 0.1
    assert z - z0 == pytest.approx(-0.5 * a * t * t - a * 0.01 * t, rel=0.05)   # NED z grows downwards
    client.param_set("SIM_MASS", M)
    client.wait("PARAM_VALUE")


@pytest.mark.parametrize("name,value", [("SIM_MASS", -1.0), ("SIM_MASS", float("nan")), ("SIM_MASS", float("inf")),
                                        ("SIM_FRAME", 2.0), ("SIM_GROUND", 0.5), ("SIM_VMIN", 20.0),
                                        ("WIND_SEED", 1e9)])
def test_param_set_refused_keeps_value(client, name, value):
    before = _read(client, name).param_value
    client.param_set(name, value)
    msgs = client.wait_datagram("PARAM_VALUE", pred=lambda m: m.param_id == name)
    pv = [m for m in msgs if m.get_type() == "PARAM_VALUE"][0]
    assert pv.param_value == before or (math.isnan(pv.param_value) and math.isnan(before))
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert texts and texts[0].startswith("refused") and name in texts[0]
    assert _read(client, name).param_value == before
    assert client.step(0, [C_H] * 4)[3].time_usec == DT_US   # and the vehicle steps on as before


def test_param_set_unknown_name(client):
    client.param_set("NO_SUCH", 1.0)
    assert "unknown" in client.wait("STATUSTEXT").text


def test_reset_time_params_wait_for_reset(client):
    client.param_set("SIM_DT", 0.02)
    assert client.wait("PARAM_VALUE").param_value == pytest.approx(0.02)
    client.param_set("INIT_Z", 2.0)
    client.wait("PARAM_VALUE")
    assert client.step(0, [C_H] * 4)[3].time_usec == DT_US   # still 10 ms frames
    lpn, _, _, _ = client.reset()
    assert lpn.z == -2.0
    assert client.step(0, [C_H] * 4, dt_us=20_000)[3].time_usec == 20_000
    for name, value in (("SIM_DT", 0.01), ("INIT_Z", 1.0)):
        client.param_set(name, value)
        client.wait("PARAM_VALUE")
    client.reset()


def test_params_file_and_cli_param(tmp_path):
    f = tmp_path / "v.toml"
    f.write_text("[airframe]\nmass_kg = 0.6\n[wind]\nenabled = true\n")
    with running_sitl("--params", str(f), "--param", "SIM_IXX=0.005") as s:
        c = Client(s.addr)
        try:
            assert _read(c, "SIM_MASS").param_value == pytest.approx(0.6)
            assert _read(c, "WIND_ENABLE").param_value == 1.0
            assert _read(c, "SIM_IXX").param_value == pytest.approx(0.005)
        finally:
            c.close()


def test_param_set_refused_where_a_frame_would_take_too_many_substeps(client):
    """SIM_H = 2e-5 s alone is 500 RK4 substeps of the 10 ms frame (taken); then SIM_DT = 1 s would
    be 50,000 a frame (refused: at most vehicle.params.MAX_SUBSTEPS), and the step goes on."""
    client.param_set("SIM_H", 2e-5)
    assert client.wait("PARAM_VALUE", pred=lambda m: m.param_id == "SIM_H").param_value == pytest.approx(2e-5)
    client.param_set("SIM_DT", 1.0)
    msgs = client.wait_datagram("PARAM_VALUE", pred=lambda m: m.param_id == "SIM_DT")
    assert [m.param_value for m in msgs if m.get_type() == "PARAM_VALUE"][0] == pytest.approx(0.01)
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert texts and texts[0].startswith("refused") and "substeps" in texts[0]
    client.param_set("SIM_H", 0.01)
    assert client.wait("PARAM_VALUE", pred=lambda m: m.param_id == "SIM_H").param_value == pytest.approx(0.01)
    assert client.step(0, [C_H] * 4)[3].time_usec == DT_US
