"""The view's picture of the fleet, without processes: samples checked against schema version 1
(malformed ones counted, never shown), histories down-sampled in sim time per topic, a reset
starting them afresh, each page's cursor getting only what it has not seen, the real-time factor
and the stale marker on a fake wall clock."""
import json

import pytest

from sitl.view import samples
from sitl.view.fleet import HISTORY_STEP_S, STALE_S, Fleet


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _state(t_us: int, x: float = 0.0, vehicle: str = "1") -> bytes:
    return json.dumps({"schema_version": 1, "vehicle_id": vehicle, "t_us": t_us, "t_s": t_us / 1e6,
                       "pos_enu_m": [x, 0.0, 1.0], "vel_enu_mps": [0.0] * 3, "quat_wxyz_enu_flu": [1.0, 0, 0, 0],
                       "euler_rad_enu": [0.0] * 3}).encode()


def _motors(t_us: int) -> bytes:
    return json.dumps({"schema_version": 1, "vehicle_id": "1", "t_us": t_us, "rotor_radps": [620.0] * 4,
                       "volts_v": [2.1] * 4}).encode()


def _event(t_us: int, kind: str, text: str, vehicle: str = "1") -> bytes:
    return json.dumps({"schema_version": 1, "vehicle_id": vehicle, "t_us": t_us, "kind": kind, "text": text}).encode()


def _fleet_event(t_us: int, kind: str, text: str, ids: list[str]) -> bytes:
    return json.dumps({"schema_version": 1, "fleet_id": "fleet0", "t_us": t_us, "kind": kind, "text": text,
                       "vehicle_ids": ids}).encode()


@pytest.mark.parametrize("key, payload, reason", [
    ("quadsitl/1/events", _event(0, "fault", "x").replace(b'"t_us": 0', b'"t_us": -1'), "t_us"),
    ("quadsitl/1/events", _event(0, "fault", "x" * 201), "text"),
    ("quadsitl/1/events", _event(0, "fault", "x").replace(b'"kind": "fault"', b'"kind": 3'), "kind"),
    ("quadsitl/fleet0/events", _fleet_event(0, "collision", "x", ["1", 2]), "vehicle_ids"),
    ("quadsitl/fleet1/events", _fleet_event(0, "collision", "x", ["1"]), "fleet_id 'fleet0' on the key 'fleet1'"),
    ("quadsitl/1/state", b"\xff{", "not JSON"),
    ("quadsitl/1/state", b"[1, 2]", "not a JSON object"),
    ("quadsitl/1/state", _state(0).replace(b'"schema_version": 1', b'"schema_version": 2'), "schema_version 2"),
    ("quadsitl/2/state", _state(0), "vehicle_id '1' on the key of vehicle '2'"),
    ("quadsitl/1/state", _state(0).replace(b'"t_us": 0', b'"t_us": 0.5'), "t_us"),
    ("quadsitl/1/state", _state(0).replace(b'[0.0, 0.0, 1.0]', b'[0.0, 1.0]'), "pos_enu_m"),
    ("quadsitl/1/state", _state(0).replace(b'[0.0, 0.0, 1.0]', b'[0.0, "a", 1.0]'), "pos_enu_m"),
    ("quadsitl/1/state", _state(0).replace(b'[0.0, 0.0, 1.0]', b'[0.0, NaN, 1.0]'), "not JSON"),
    ("quadsitl/1/motors", _motors(0).replace(b'"volts_v": [2.1, 2.1, 2.1, 2.1]', b'"volts_v": []'), "volts_v"),
    ("quadsitl/1/reference", b'{"schema_version":1,"vehicle_id":"1","t_s":[0],"points_enu_m":[[0,0]]}', "point"),
    ("quadsitl/1/reference", b'{"schema_version":1,"vehicle_id":"1","t_s":[],"points_enu_m":[]}', "same length"),
])
def test_malformed_samples_are_refused_with_a_reason(key, payload, reason):
    with pytest.raises(samples.Malformed, match=reason):
        samples.parse(key, payload)
    fleet = Fleet()
    fleet.receive(key, payload)
    message = fleet.message({})
    assert message["malformed"] == 1 and message["vehicles"] == {} and reason.split()[0] in message["malformed_last"]


def test_histories_are_down_sampled_in_sim_time_and_pages_get_only_what_is_new():
    fleet, cursor = Fleet(), {}
    for k in range(11):                       # 0.1 s of 10 ms frames: points at 0 and 0.05 and 0.1 s
        fleet.receive("quadsitl/1/motors", _motors(k * 10_000))   # motors first, as Zenoh may deliver
        fleet.receive("quadsitl/1/state", _state(k * 10_000, x=k))
    vehicle = fleet.message(cursor)["vehicles"]["1"]
    assert [p["t"] for p in vehicle["points"]["state"]] == [0.0, HISTORY_STEP_S, 0.1]
    assert [p["pos"][0] for p in vehicle["points"]["state"]] == [0, 5, 10]
    assert [p["t"] for p in vehicle["points"]["motors"]] == [0.0, HISTORY_STEP_S, 0.1]
    assert vehicle["reset"] and vehicle["state"]["t_us"] == 100_000 and vehicle["motors"]["volts_v"] == [2.1] * 4
    fleet.receive("quadsitl/1/state", _state(150_000))
    again = fleet.message(cursor)["vehicles"]["1"]
    assert not again["reset"] and [p["t"] for p in again["points"]["state"]] == [0.15]
    assert again["points"]["motors"] == [] and "reference" not in again
    assert fleet.message(cursor)["vehicles"]["1"]["points"]["state"] == []


def test_a_reset_starts_the_histories_afresh():
    fleet, cursor = Fleet(), {}
    for t_us in (0, 50_000, 100_000):
        fleet.receive("quadsitl/1/state", _state(t_us))
    fleet.message(cursor)
    fleet.receive("quadsitl/1/state", _state(0, x=7.0))
    vehicle = fleet.message(cursor)["vehicles"]["1"]
    assert vehicle["reset"] and vehicle["epoch"] == 1 and [p["pos"][0] for p in vehicle["points"]["state"]] == [7.0]


def test_a_reference_is_sent_once_per_change():
    fleet, cursor = Fleet(), {}
    reference = b'{"schema_version":1,"vehicle_id":"1","scenario":"circle","t_s":[0,1],"points_enu_m":[[0,0,1],[1,0,1]]}'
    fleet.receive("quadsitl/1/reference", reference)
    assert fleet.message(cursor)["vehicles"] == {}          # a reference alone is no vehicle yet
    fleet.receive("quadsitl/1/state", _state(0))
    assert fleet.missing_references() == []
    assert fleet.message(cursor)["vehicles"]["1"]["reference"]["scenario"] == "circle"
    fleet.receive("quadsitl/1/reference", reference)        # the same again (a query's answer)
    assert "reference" not in fleet.message(cursor)["vehicles"]["1"]


def test_real_time_factor_and_stale_marker_follow_the_wall_clock():
    clock = Clock()
    fleet = Fleet(clock)
    fleet.receive("quadsitl/1/state", _state(0))
    clock.now += 1.0
    fleet.receive("quadsitl/1/state", _state(2_000_000))     # 2 s of sim time in 1 s of wall time
    vehicle = fleet.message({})["vehicles"]["1"]
    assert vehicle["rtf"] == pytest.approx(2.0) and not vehicle["stale"]
    clock.now += STALE_S + 0.1
    vehicle = fleet.message({})["vehicles"]["1"]
    assert vehicle["stale"] and vehicle["rtf"] == 0.0 and vehicle["age_s"] == pytest.approx(STALE_S + 0.1)


def test_fault_and_collision_events_are_marks_at_their_sim_time_and_others_are_not():
    fleet, cursor = Fleet(), {}
    fleet.receive("quadsitl/1/state", _state(0))
    for t_us, kind, text in ((200_000, "fault", "fault start: motor 2 thrust 0.7"), (300_000, "rejected", "no"),
                             (500_000, "fault", "fault end: motor 2 thrust 0.7"), (600_000, "collision", "1 and 2")):
        fleet.receive("quadsitl/1/events", _event(t_us, kind, text))
    vehicle = fleet.message(cursor)["vehicles"]["1"]
    assert vehicle["marks"] == [{"t": 0.2, "kind": "fault", "text": "fault start: motor 2 thrust 0.7"},
                                {"t": 0.5, "kind": "fault", "text": "fault end: motor 2 thrust 0.7"},
                                {"t": 0.6, "kind": "collision", "text": "1 and 2"}]
    assert "events" not in vehicle and fleet.message(cursor)["vehicles"]["1"]["marks"] == []   # sent once
    fleet.receive("quadsitl/1/events", _event(700_000, "held", "held: state not finite"))
    assert [m["kind"] for m in fleet.message(cursor)["vehicles"]["1"]["marks"]] == ["held"]


def test_a_fleet_collision_marks_both_vehicles_once():
    fleet, cursor = Fleet(), {}
    for vehicle in ("1", "2"):
        fleet.receive(f"quadsitl/{vehicle}/state", _state(0, vehicle=vehicle))
    fleet.receive("quadsitl/1/events", _event(400_000, "collision", "collision with 2"))   # the member's own
    fleet.receive("quadsitl/fleet0/events", _fleet_event(400_000, "collision", "vehicles 1 and 2 collide", ["1", "2"]))
    fleet.receive("quadsitl/fleet0/events", _fleet_event(450_000, "spawn", "vehicle 3", ["3"]))
    fleet.receive("quadsitl/fleet0/state", b'{"schema_version":1,"fleet_id":"fleet0","t_us":0,"members":[]}')
    message = fleet.message(cursor)
    assert [m["text"] for m in message["vehicles"]["1"]["marks"]] == ["collision with 2"]
    assert [m["text"] for m in message["vehicles"]["2"]["marks"]] == ["vehicles 1 and 2 collide"]
    assert message["malformed"] == 0 and set(message["vehicles"]) == {"1", "2"}   # the fleet is no vehicle


def test_a_reset_keeps_only_the_new_flights_marks():
    """The old flight's marks go with its histories; a fault at t = 0 of the new flight, reported
    before its first frame, stays."""
    fleet, cursor = Fleet(), {}
    fleet.receive("quadsitl/1/events", _event(0, "fault", "fault start: gps off"))        # before any frame
    for t_us in (0, 100_000, 200_000):
        fleet.receive("quadsitl/1/state", _state(t_us))
    fleet.receive("quadsitl/1/events", _event(150_000, "fault", "fault start: motor 1 off"))
    assert len(fleet.message(cursor)["vehicles"]["1"]["marks"]) == 2
    fleet.receive("quadsitl/1/events", _event(0, "fault", "fault start: gps off"))        # the reset's t = 0
    fleet.receive("quadsitl/1/state", _state(0))
    vehicle = fleet.message(cursor)["vehicles"]["1"]
    assert vehicle["reset"] and vehicle["marks"] == [{"t": 0.0, "kind": "fault", "text": "fault start: gps off"}]


def test_a_new_flights_mark_that_overtook_the_old_flights_last_frames_stays():
    """Zenoh delivers each key in its own bursts: the new flight's t = 0 fault may come before the
    old flight's last frames; it is still the new flight's, and the old flight's late marks are not."""
    fleet, cursor = Fleet(), {}
    for t_us in (0, 100_000, 200_000):
        fleet.receive("quadsitl/1/state", _state(t_us))
    fleet.receive("quadsitl/1/events", _event(150_000, "fault", "fault start: motor 1 off"))   # late, old flight
    fleet.receive("quadsitl/1/events", _event(0, "fault", "fault start: gps off"))             # the new flight's
    fleet.receive("quadsitl/1/motors", _motors(210_000))                                       # old frames after it
    fleet.receive("quadsitl/1/state", _state(210_000))
    fleet.receive("quadsitl/1/state", _state(0))
    vehicle = fleet.message(cursor)["vehicles"]["1"]
    assert vehicle["reset"] and vehicle["marks"] == [{"t": 0.0, "kind": "fault", "text": "fault start: gps off"}]
