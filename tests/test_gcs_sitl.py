"""gcs_scripts against a real SITL process (`python -m sitl`), started here on a loopback port the
OS picks and always stopped: the client, every scenario end to end, and the Monte Carlo agreement."""
import socket
import threading

import numpy as np
import pytest

from gcs_scripts import montecarlo, scenarios
from gcs_scripts.client import LockstepClient, NoAnswer, Rejected, SitlError, SitlProcess, parse_address
from gcs_scripts.flight import fly_mavlink, fly_offline
from gcs_scripts.metrics import tracking_metrics


@pytest.fixture(scope="module")
def sitl():
    with SitlProcess() as s:
        yield s


@pytest.fixture
def client(sitl):
    with LockstepClient(sitl.address, timeout_s=1.0, retries=5) as c:
        c.connect()
        yield c


def _same_on_the_wire(offline, mavlink):
    """Every field the bundle carries, as float32 (the wire's precision), equal bit for bit."""
    for name in ("pos_enu_m", "vel_enu_mps", "rates_radps_flu", "rotor_radps"):
        a, b = getattr(offline, name).astype(np.float32), getattr(mavlink, name).astype(np.float32)
        assert np.array_equal(a, b), name
    assert np.array_equal(offline.volts_v[1:].astype(np.float32), mavlink.volts_v[1:].astype(np.float32))
    assert np.allclose(offline.euler_rad, mavlink.euler_rad, rtol=0, atol=1e-6)


def test_parameters_are_set_confirmed_and_read_back(client):
    assert client.set_param("INIT_Z", 2.5) == 2.5
    assert client.get_param("INIT_Z") == 2.5
    assert client.reset().pos_enu_m == (0.0, 0.0, 2.5)


def test_an_out_of_range_parameter_is_rejected_with_the_sitls_reason(client):
    with pytest.raises(Rejected, match=r"refused SIM_MASS = -1 and keeps 0.468: refused"):
        client.set_param("SIM_MASS", -1.0)
    assert client.get_param("SIM_MASS") == np.float32(0.468)


def test_a_second_driver_is_rejected_not_left_hanging(sitl, client):
    client.reset()
    client.step_controls((0.0,) * 4)  # the first client now drives
    with LockstepClient(sitl.address, timeout_s=1.0, retries=3) as other:
        other.connect()
        with pytest.raises(Rejected, match="rejected"):
            other.step_controls((0.0,) * 4)


def test_a_non_finite_control_is_rejected_and_time_stays(client):
    t0 = client.reset().t_us
    with pytest.raises(Rejected, match="rejected"):
        client.step_controls((float("nan"), 0.1, 0.1, 0.1))
    assert client.connect().t_us == t0
    assert client.step_controls((0.1,) * 4).t_us == t0 + 10_000


def test_nothing_listening_raises_no_answer_quickly():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))  # bound, never answering
        address = f"udp:127.0.0.1:{s.getsockname()[1]}"
        with LockstepClient(address, timeout_s=0.05, retries=3) as c, pytest.raises(NoAnswer, match="no SITL"):
            c.connect()


def test_a_bad_address_is_a_value_error():
    with pytest.raises(ValueError, match="udp:HOST:PORT"):
        parse_address("tcp:localhost")


class LossyRelay:
    """A UDP relay between one client and the SITL that drops every fifth datagram, either way."""

    def __init__(self, sitl_address: str):
        self.sitl = parse_address(sitl_address)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.address = f"udp:127.0.0.1:{self.sock.getsockname()[1]}"
        self.upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.upstream.settimeout(0.05)
        self.client, self.count, self.running = None, 0, True
        self.threads = [threading.Thread(target=self._up, daemon=True), threading.Thread(target=self._down, daemon=True)]
        for t in self.threads:
            t.start()

    def _drop(self) -> bool:
        self.count += 1
        return self.count % 5 == 0

    def _up(self):
        while self.running:
            try:
                data, self.client = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            if not self._drop():
                self.upstream.sendto(data, self.sitl)

    def _down(self):
        while self.running:
            try:
                data = self.upstream.recv(65535)
            except socket.timeout:
                continue
            if self.client and not self._drop():
                self.sock.sendto(data, self.client)

    def close(self):
        self.running = False
        for t in self.threads:
            t.join(timeout=2)
        self.sock.close()
        self.upstream.close()


def test_lost_datagrams_neither_stall_nor_double_a_step(sitl):
    plan = scenarios.build("roll").shortened(120)
    relay = LossyRelay(sitl.address)
    try:
        with LockstepClient(relay.address, timeout_s=0.03, retries=40) as c:
            c.connect()
            flown = fly_mavlink(plan, c)
    finally:
        relay.close()
    assert relay.count > 400  # 20 % of them dropped: resends happened
    assert np.allclose(flown.t_s, np.arange(121) * 0.01, rtol=0, atol=1e-9)  # 120 steps, none doubled
    _same_on_the_wire(fly_offline(plan), flown)


@pytest.mark.parametrize("name", scenarios.NATURAL)
def test_natural_response_scenarios_fly_as_the_model_predicts(client, name):
    plan = scenarios.build(name)
    flown = fly_mavlink(plan, client)
    ok, text = scenarios.verdict(plan, flown)
    assert ok, text


@pytest.mark.parametrize("name", ["line", "circle"])
def test_reference_scenarios_track_within_a_millimetre_without_wind(client, name):
    plan = scenarios.build(name)
    flown = fly_mavlink(plan, client)
    m = tracking_metrics(flown.pos_enu_m, plan.reference_enu_m)
    assert m["rms_m"] <= 1e-3
    assert m["rms_m"] <= 1e-6  # what we measure: float32 telemetry resolution, a few 1e-7 m


def test_montecarlo_flies_the_mavlink_trajectory(client):
    """Batch member i is the single offline run with seed i bit for bit (float64), and that run is
    what the SITL flies with WIND_SEED = i, to every bit the wire carries (float32)."""
    plan = scenarios.build("circle", wind=True, seed=3)
    mc = montecarlo.run(plan, [5, 3])
    offline = fly_offline(plan)
    error = np.linalg.norm(offline.pos_enu_m - plan.reference_enu_m, axis=1)
    assert np.array_equal(mc.error_m[:, 1], error)
    flown = fly_mavlink(plan, client)
    _same_on_the_wire(offline, flown)
    assert abs(tracking_metrics(flown.pos_enu_m, plan.reference_enu_m)["rms_m"] - mc.metrics["rms_m"][1]) < 1e-6
    assert mc.metrics["rms_m"][1] > 0.5  # the wind did act: metres, not millimetres


def test_a_sitl_that_cannot_start_is_a_one_line_error():
    with pytest.raises(SitlError, match="did not start: .*--bogus"):
        with SitlProcess(extra_args=("--bogus",)):
            pass


def test_a_sitl_with_another_model_is_refused():
    with SitlProcess(extra_args=("--param", "SIM_MASS=0.5")) as s, LockstepClient(s.address) as c:
        c.connect()
        with pytest.raises(SitlError, match="SIM_MASS"):
            fly_mavlink(scenarios.build("yaw"), c)
