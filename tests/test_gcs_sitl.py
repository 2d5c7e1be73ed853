"""gcs_scripts against a real SITL process (`python -m sitl`), started here on a loopback port the
OS picks and always stopped: the client, every scenario end to end, and the Monte Carlo agreement."""
import socket
import threading

import numpy as np
import pytest

from gcs_scripts import montecarlo
from gcs_scripts.openloop import scenarios
from gcs_scripts.client import (LockstepClient, NoAnswer, Rejected, SitlError, SitlProcess, TargetMismatch,
                                parse_address)
from pymavlink.dialects.v20 import common as mavlink
from gcs_scripts.openloop.schedule import fly_schedule_mavlink, fly_schedule_offline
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
    x, y = client.get_param("INIT_X"), client.get_param("INIT_Y")   # as other tests on this SITL left them
    assert client.reset().pos_enu_m == (x, y, 2.5)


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
        with LockstepClient(address, timeout_s=0.05, retries=3) as c, \
                pytest.raises(NoAnswer, match=rf"no answer at all from {address} to HEARTBEAT within 0.15 s"):
            c.connect()


@pytest.mark.parametrize("address", ["udpout:localhost:14560", "udp:localhost:14560"])
def test_udpout_and_udp_both_name_the_sitls_address(address):
    assert parse_address(address) == ("127.0.0.1", 14560)


@pytest.mark.parametrize("address, reason", [
    ("tcp:localhost", "expected udpout:HOST:PORT or udp:HOST:PORT"),
    ("udp:127.0.0.1:0", "expected udpout:HOST:PORT"),
    ("udpin:127.0.0.1:14560", "udpin: would wait for the SITL to speak first"),
    ("udpout:no-such-host.invalid:14560", "does not resolve")])
def test_a_bad_address_is_a_value_error(address, reason):
    with pytest.raises(ValueError, match=reason):
        parse_address(address)


@pytest.fixture(scope="module")
def sitl7():
    with SitlProcess(extra_args=("--sysid", "7")) as s:
        yield s


def test_the_target_system_is_the_one_of_the_sitls_heartbeat(sitl7):
    with LockstepClient(sitl7.address, timeout_s=1.0, retries=5) as c:
        c.connect()
        assert c.target_system == 7
        assert c.set_param("INIT_Z", 1.5) == 1.5
        assert c.reset().pos_enu_m == (0.0, 0.0, 1.5)
        assert c.restore_params() == {"INIT_Z": 0.0}


def test_a_sitl_of_another_system_id_is_a_target_mismatch_not_no_answer(sitl7):
    with LockstepClient(sitl7.address, timeout_s=0.1, retries=3, target_system=3) as c:
        c.connect()
        with pytest.raises(TargetMismatch, match="answered but ignored PARAM_REQUEST_READ INIT_Z: target system "
                                                 "mismatch, we addressed system 3, the SITL is system 7"):
            c.set_param("INIT_Z", 1.5)


def test_an_unknown_parameter_is_rejected_with_the_sitls_statustext(client):
    with pytest.raises(Rejected, match="refused reading NO_SUCH: PARAM_REQUEST_READ: unknown NO_SUCH"):
        client.set_param("NO_SUCH", 1.0)


def test_changed_parameters_are_restored_last_first_and_unchanged_ones_left_alone(client):
    start = {name: client.get_param(name) for name in ("INIT_Z", "INIT_VX", "WIND_SEED")}
    client.set_param("INIT_Z", start["INIT_Z"] + 1.0)
    client.set_param("INIT_VX", start["INIT_VX"] + 0.5)
    client.set_param("WIND_SEED", start["WIND_SEED"])  # set, but to what it held: not a change
    assert list(client.changed_params) == ["INIT_Z", "INIT_VX"]
    assert list(client.restore_params()) == ["INIT_VX", "INIT_Z"]
    assert {name: client.get_param(name) for name in start} == start
    assert client.changed_params == {}


class Relay:
    """A UDP relay between one client and the SITL; `up` and `down` map each datagram (to the
    SITL, to the client) to the datagrams to pass on."""

    def __init__(self, sitl_address: str, up=lambda d: [d], down=lambda d: [d]):
        self.sitl = parse_address(sitl_address)
        self.up, self.down = up, down
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.address = f"udpout:127.0.0.1:{self.sock.getsockname()[1]}"
        self.upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.upstream.settimeout(0.05)
        self.client, self.running = None, True
        self.threads = [threading.Thread(target=self._to_sitl, daemon=True),
                        threading.Thread(target=self._to_client, daemon=True)]
        for t in self.threads:
            t.start()

    def _to_sitl(self):
        while self.running:
            try:
                data, self.client = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            for d in self.up(data):
                self.upstream.sendto(d, self.sitl)

    def _to_client(self):
        while self.running:
            try:
                data = self.upstream.recv(65535)
            except socket.timeout:
                continue
            if self.client:
                for d in self.down(data):
                    self.sock.sendto(d, self.client)

    def close(self):
        self.running = False
        for t in self.threads:
            t.join(timeout=2)
        self.sock.close()
        self.upstream.close()


class EveryFifthLost:
    """Drops every fifth datagram, either way."""

    def __init__(self):
        self.count = 0

    def __call__(self, data: bytes) -> list[bytes]:
        self.count += 1
        return [] if self.count % 5 == 0 else [data]


def test_lost_datagrams_neither_stall_nor_double_a_step(sitl):
    plan = scenarios.build("roll").shortened(120)
    lose = EveryFifthLost()
    relay = Relay(sitl.address, up=lose, down=lose)
    try:
        with LockstepClient(relay.address, timeout_s=0.03, retries=40) as c:
            c.connect()
            flown = fly_schedule_mavlink(plan, c)
    finally:
        relay.close()
    assert lose.count > 400  # 20 % of them dropped: resends happened
    assert np.allclose(flown.t_s, np.arange(121) * 0.01, rtol=0, atol=1e-9)  # 120 steps, none doubled
    _same_on_the_wire(fly_schedule_offline(plan), flown)


def test_extra_param_values_and_statustexts_pass_by(sitl):
    """Each datagram to the client comes after a warning STATUSTEXT of another peer's doing, and
    each PARAM_VALUE twice (as when the SITL tells every peer): flight and parameters unchanged."""
    other = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    noise = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, b"reset to t=0 by 127.0.0.1:9").pack(other)
    decoder = mavlink.MAVLink(None)
    decoder.robust_parsing = True

    def chatty(data: bytes) -> list[bytes]:
        param_value = any(m.get_type() == "PARAM_VALUE" for m in decoder.parse_buffer(data) or [])
        return [noise, data, data] if param_value else [noise, data]

    plan = scenarios.build("pitch").shortened(80)
    relay = Relay(sitl.address, down=chatty)
    try:
        with LockstepClient(relay.address, timeout_s=1.0, retries=5) as c:
            c.connect()
            seed = c.get_param("WIND_SEED")   # before this client's first change (the flight's may be one)
            flown = fly_schedule_mavlink(plan, c)
            now = c.get_param("WIND_SEED")
            assert c.set_param("WIND_SEED", now + 1) == now + 1
            c.restore_params()
            assert c.get_param("WIND_SEED") == seed
    finally:
        relay.close()
    _same_on_the_wire(fly_schedule_offline(plan), flown)


@pytest.mark.parametrize("name", scenarios.NATURAL)
def test_natural_response_scenarios_fly_as_the_model_predicts(client, name):
    plan = scenarios.build(name)
    flown = fly_schedule_mavlink(plan, client)
    ok, text = scenarios.verdict(plan, flown)
    assert ok, text


@pytest.mark.parametrize("name", ["line", "circle"])
def test_reference_scenarios_track_within_a_millimetre_without_wind(client, name):
    plan = scenarios.build(name)
    flown = fly_schedule_mavlink(plan, client)
    m = tracking_metrics(flown.pos_enu_m, plan.reference_enu_m)
    assert m["rms_m"] <= 1e-3
    assert m["rms_m"] <= 1e-6  # what we measure: float32 telemetry resolution, a few 1e-7 m


def test_montecarlo_flies_the_mavlink_trajectory(client):
    """Batch member i is the single offline run with seed i bit for bit (float64), and that run is
    what the SITL flies with WIND_SEED = i, to every bit the wire carries (float32)."""
    plan = scenarios.build("circle", wind=True, seed=3)
    mc = montecarlo.run(plan, [5, 3])
    offline = fly_schedule_offline(plan)
    error = np.linalg.norm(offline.pos_enu_m - plan.reference_enu_m, axis=1)
    assert np.array_equal(mc.error_m[:, 1], error)
    flown = fly_schedule_mavlink(plan, client)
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
            fly_schedule_mavlink(scenarios.build("yaw"), c)


def test_a_parameter_counts_as_changed_from_the_moment_its_param_set_is_sent():
    """A SITL that applies a PARAM_SET but whose PARAM_VALUE never arrives (the window a SIGINT
    falls in): the client still knows what to restore."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    seen = threading.Event()

    def serve():
        while not seen.is_set():
            data, addr = sock.recvfrom(65535)
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "PARAM_REQUEST_READ":
                    sock.sendto(mav.param_value_encode(b"INIT_Z", 0.5, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0).pack(mav), addr)
                elif m.get_type() == "PARAM_SET":
                    seen.set()   # applied, never answered
    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    with LockstepClient(f"udpout:127.0.0.1:{sock.getsockname()[1]}", timeout_s=0.05, retries=2,
                        target_system=1) as client:
        with pytest.raises(NoAnswer):
            client.set_param("INIT_Z", 1.0)
        assert seen.is_set()
        assert client.changed_params == {"INIT_Z": (0.5, 1.0)}
    thread.join(2.0)
    sock.close()
