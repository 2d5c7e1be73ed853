"""The Zenoh publisher driven directly with a vehicle.Simulation: samples, snapshots, order, get."""
import argparse
import json
import threading
import time

import pytest
import zenoh

from test_sitl_support import free_tcp_port
from sitl.zenoh_samples import SCHEMA_VERSION, motors_sample, state_sample, wind_sample
from sitl.zenoh_session import open_session, session_config
from sitl import zenoh_telemetry
from sitl.zenoh_telemetry import ZenohTelemetry, snapshot
from vehicle import Params, Simulation, frames, hover_voltage_v

REQUIRED_STATE = ("t_us", "t_s", "pos_enu_m", "vel_enu_mps", "quat_wxyz_enu_flu", "euler_rad_enu",
                  "rates_radps_flu", "pos_ned_m", "vel_ned_mps", "quat_wxyz_ned_frd")
DEADLINE_S = 20.0


def windy_tilted_sim() -> Simulation:
    """A vehicle in the air, tilted, moving, in random wind with a gust from t = 0."""
    p = Params()
    p = p.replace("initial", pos_enu_m=(1.0, 2.0, 3.0), vel_enu_mps=(0.5, -0.2, 0.1),
                  euler_rad=(0.1, -0.2, 0.3), rates_radps_flu=(0.2, 0.1, -0.3), rotor_radps=(600.0,) * 4)
    p = p.replace("wind", enabled=True, gust_t0_s=0.0, gust_t1_s=1.0)
    return Simulation(p)


def step(sim: Simulation, n: int) -> None:
    v = hover_voltage_v(sim.params.airframe)
    for i in range(n):
        sim.step((v + 0.1, v, v - 0.1, v))


def test_state_sample_holds_both_frames_exactly_through_json():
    sim = windy_tilted_sim()
    step(sim, 7)
    sample = json.loads(json.dumps(state_sample(sim, "1")))
    assert sample["schema_version"] == SCHEMA_VERSION and sample["vehicle_id"] == "1"
    assert all(name in sample for name in REQUIRED_STATE)
    assert sample["t_us"] == 70000 and isinstance(sample["t_us"], int) and sample["t_s"] == sim.t_s
    assert sample["pos_enu_m"] == list(sim.pos_enu_m)
    assert sample["euler_rad_enu"] == [float(a) for a in sim.euler_rad]
    assert sample["pos_ned_m"] == list(frames.enu_to_ned(sim.pos_enu_m))
    assert sample["vel_ned_mps"] == list(frames.enu_to_ned(sim.vel_enu_mps))
    assert sample["quat_wxyz_ned_frd"] == list(frames.quat_enu_flu_to_ned_frd(sim.quat_wxyz_enu_flu))
    assert sample["specific_force_mps2_flu"] == list(sim.specific_force_flu)


def test_motors_and_wind_samples():
    sim = windy_tilted_sim()
    step(sim, 3)
    motors = motors_sample(sim, "1")
    assert motors["rotor_radps"] == list(sim.rotor_radps) and motors["volts_v"] == list(sim.volts_v)
    assert [motors["thrust_n"], *motors["torque_nm_flu"]] == list(sim.rotor_inputs())
    wind = wind_sample(sim, "1")
    assert wind["random_enu_n"] == list(sim.wind.random_enu) and wind["gust_enu_n"][0] > 0.0
    assert wind["force_enu_n"] == pytest.approx([r + g for r, g in zip(wind["random_enu_n"], wind["gust_enu_n"])])
    calm = Simulation(Params())
    assert wind_sample(calm, "1")["force_enu_n"] == wind_sample(calm, "1")["random_enu_n"] == [0.0, 0.0, 0.0]


def test_snapshot_stays_at_its_frame_while_the_simulation_goes_on():
    sim = windy_tilted_sim()
    frozen, expected = [], []
    for _ in range(5):
        step(sim, 1)
        frozen.append(snapshot(sim))
        expected.append([build(sim, "1") for build in (state_sample, motors_sample, wind_sample)])
    step(sim, 3)
    sim.set_params(sim.params.replace("airframe", mass_kg=0.6))
    step(sim, 1)
    assert [[build(f, "1") for build in (state_sample, motors_sample, wind_sample)] for f in frozen] == expected


# --- over a real Zenoh session on loopback -------------------------------------------------------

class Collector:
    """A second Zenoh session connected to the telemetry's, collecting the samples of a key."""

    def __init__(self, endpoint: str, key: str):
        options = argparse.Namespace(zenoh_mode=None, zenoh_connect=[endpoint], zenoh_listen=[], zenoh_config=None)
        self.session = open_session(session_config(options, serves=False))
        self.samples: list[tuple[str, dict]] = []
        self._arrived = threading.Condition()
        self.session.declare_subscriber(key, self._keep)

    def _keep(self, sample: zenoh.Sample) -> None:
        assert sample.encoding == zenoh.Encoding.APPLICATION_JSON
        with self._arrived:
            self.samples.append((str(sample.key_expr), json.loads(sample.payload.to_string())))
            self._arrived.notify_all()

    def wait_for(self, done) -> None:
        with self._arrived:
            assert self._arrived.wait_for(lambda: done(self.samples), timeout=DEADLINE_S), self.samples[-3:]

    def topic(self, name: str) -> list[dict]:
        return [s for key, s in self.samples if key.endswith("/" + name)]

    def get(self, key: str) -> list[dict]:
        return [json.loads(r.ok.payload.to_string()) for r in self.session.get(key, timeout=DEADLINE_S)]


@pytest.fixture
def telemetry_and_collector():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    options = argparse.Namespace(zenoh_mode=None, zenoh_connect=[], zenoh_listen=[endpoint], zenoh_config=None)
    made = []

    def make(every=1, key="test/*/*"):
        tel = ZenohTelemetry(open_session(session_config(options, serves=True)), "test", "v1", every)
        collector = Collector(endpoint, key)
        made.append((tel, collector))
        sync(tel, collector)
        return tel, collector
    yield make
    for tel, collector in made:
        tel.close()
        collector.session.close()


def sync(tel: ZenohTelemetry, collector: Collector) -> None:
    """Sends 'sync' events until one arrives: from then on the subscriber is known to the publisher
    (the collector's key must cover the events)."""
    deadline = time.monotonic() + DEADLINE_S
    while not collector.topic("events"):
        assert time.monotonic() < deadline, "the subscriber never got a sync event"
        tel.event("sync", "")
        time.sleep(0.05)


def test_every_frame_arrives_in_order_and_get_answers_the_latest(telemetry_and_collector):
    tel, collector = telemetry_and_collector()
    sim = windy_tilted_sim()
    tel.params({"SIM_MASS": 0.468, "WIND_ENABLE": 1.0})
    tel.frame(sim)
    expected = [state_sample(sim, "v1")]
    for _ in range(300):
        step(sim, 1)
        tel.frame(sim)
        expected.append(state_sample(sim, "v1"))
    tel.event("reset", "reset to t=0")
    collector.wait_for(lambda samples: any(s.get("kind") == "reset" for _, s in samples))
    assert json.loads(json.dumps(expected)) == collector.topic("state")
    assert [m["t_us"] for m in collector.topic("motors")] == [s["t_us"] for s in expected]
    assert [w["t_us"] for w in collector.topic("wind")] == [s["t_us"] for s in expected]
    assert collector.topic("events")[-1] == {"schema_version": 1, "vehicle_id": "v1", "t_us": 3000000,
                                             "kind": "reset", "text": "reset to t=0"}
    assert collector.get("test/v1/state") == [collector.topic("state")[-1]]
    assert collector.get("test/*/params") == [{"schema_version": 1, "vehicle_id": "v1",
                                               "params": {"SIM_MASS": 0.468, "WIND_ENABLE": 1.0}}]
    assert tel.dropped == 0


def test_every_k_th_frame(telemetry_and_collector):
    tel, collector = telemetry_and_collector(every=4)
    sim = windy_tilted_sim()
    for _ in range(10):
        tel.frame(sim)
        step(sim, 1)
    tel.event("done", "")
    collector.wait_for(lambda samples: any(s.get("kind") == "done" for _, s in samples))
    assert [s["t_us"] for s in collector.topic("state")] == [0, 40000, 80000]


def test_frames_nobody_subscribes_to_are_not_built_but_get_answers(telemetry_and_collector, monkeypatch):
    built = []
    monkeypatch.setattr(zenoh_telemetry, "_BUILDERS", {topic: lambda *a, topic=topic: built.append(topic) or {}
                                                       for topic in zenoh_telemetry.FRAME_TOPICS})
    tel, collector = telemetry_and_collector(key="test/v1/events")
    sim = windy_tilted_sim()
    for _ in range(20):
        step(sim, 1)
        tel.frame(sim)
    assert collector.get("test/v1/state") == [json.loads(json.dumps(state_sample(sim, "v1")))]
    tel.close()
    assert built == []
