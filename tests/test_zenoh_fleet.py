"""A fleet's telemetry through one publisher process, driven directly with vehicle.Simulation
members and a fake loop answering the fleet's queries: members' keys as alone, the fleet sample
in the world frame, fleet events, despawn, the queries' forwarding and the publisher's own replies."""
import argparse
import json
import os
import select
import signal
import subprocess
import sys
import time

import pytest

from support.fleet import Fleet, table, write
from support.collector import DEADLINE_S, Collector, sync
from support.processes import free_tcp_port
from sitl import telemetry
from sitl.options import OptionError
from sitl.zenoh_samples import state_sample
from sitl.zenoh_telemetry import ZenohFleetTelemetry
from vehicle import Params, Simulation, frames, hover_voltage_v

OFFSETS_NED_M = [(0.0, 0.0, 0.0), (0.0, 2.0, 0.0), (2.0, 0.0, -1.5)]


def member_sim(n: int) -> Simulation:
    """A vehicle moving and tilted, different for each n."""
    p = Params().replace("initial", pos_enu_m=(0.1 * n, -0.2 * n, 1.0 + n), vel_enu_mps=(0.3, -0.1 * n, 0.2),
                         euler_rad=(0.05 * n, -0.1, 0.2 * n), rotor_radps=(600.0,) * 4)
    return Simulation(p)


def step(sim: Simulation) -> None:
    v = hover_voltage_v(sim.params.airframe)
    sim.step((v + 0.1, v, v - 0.1, v))


def jsonable(value):
    return json.loads(json.dumps(value))


@pytest.fixture
def fleet_and_collector():
    """make(every, ros2_domain_id) -> (ZenohFleetTelemetry of instance 3 with prefix 'test',
    Collector of test/**)."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    made = []

    def make(every=1, ros2_domain_id=None):
        fleet = ZenohFleetTelemetry([f"--zenoh-listen={endpoint}"], "test", 3, every, priority="normal",
                                    answer_timeout_s=1.0, ros2_domain_id=ros2_domain_id)
        collector = Collector(endpoint, "test/**")
        made.append((fleet, collector))
        sync(lambda kind, text: fleet.event(kind, text, []), collector)
        return fleet, collector
    yield make
    for fleet, collector in made:
        fleet.close()
        collector.session.close()


def test_members_publish_as_alone_and_the_fleet_sample_holds_them_in_the_world_frame(fleet_and_collector):
    fleet, collector = fleet_and_collector()
    assert fleet.keys["state"] == "test/fleet3/state" and fleet.fileno() is not None
    sims = [member_sim(n) for n in range(3)]
    members = [fleet.member(str(n + 1), offset) for n, offset in enumerate(OFFSETS_NED_M)]
    expected_states = {str(n + 1): [] for n in range(3)}
    expected_fleet = []
    for n, (member, sim) in enumerate(zip(members, sims)):
        member.params({"SIM_MASS": 0.468 + n})
        member.frame(sim)
        expected_states[str(n + 1)].append(state_sample(sim, str(n + 1)))
    for tick in range(1, 21):
        for n, (member, sim) in enumerate(zip(members, sims)):
            if n == 2 and tick > 10:
                continue  # frozen: not stepped
            step(sim)
            member.frame(sim)
            expected_states[str(n + 1)].append(state_sample(sim, str(n + 1)))
        world = [("1", 0, False), ("2", tick // 5, False), ("3", max(0, tick - 10), tick > 10)]
        fleet.world(10_000 * tick, world)
        expected_fleet.append((10_000 * tick, world, [s.frame() for s in sims]))
    members[1].event("reset", "reset to t=0")
    fleet.event("collision", "vehicles 1 and 2 touch", ["1", "2"])
    collector.wait_for_event("collision")

    for vid, states in expected_states.items():
        assert collector.topic(f"{vid}/state") == jsonable(states)
    assert [e for e in collector.topic("2/events")] == [{"schema_version": 1, "vehicle_id": "2", "t_us": 200_000,
                                                        "kind": "reset", "text": "reset to t=0"}]
    fleet_samples = collector.topic("fleet3/state")
    assert [s["t_us"] for s in fleet_samples] == [t for t, _, _ in expected_fleet]
    for sample, (t_us, world, frames_) in zip(fleet_samples, expected_fleet):
        assert sample["schema_version"] == 1 and sample["fleet_id"] == "fleet3" and sample["t_s"] == t_us / 1e6
        for entry, (vid, missed, frozen), offset, sim, frame in zip(sample["members"], world, OFFSETS_NED_M, sims, frames_):
            view = sim.showing(frame)
            local_ned = frames.enu_to_ned(view.pos_enu_m)
            assert entry["vehicle_id"] == vid and entry["missed"] == missed and entry["frozen"] is frozen
            assert entry["t_us"] == view.t_us and entry["offset_ned_m"] == list(offset)
            assert entry["pos_ned_m"] == [o + p for o, p in zip(offset, local_ned)]
            assert entry["pos_enu_m"] == [entry["pos_ned_m"][1], entry["pos_ned_m"][0], -entry["pos_ned_m"][2]]
            assert entry["vel_enu_mps"] == list(view.vel_enu_mps)
            assert entry["quat_wxyz_ned_frd"] == list(frames.quat_enu_flu_to_ned_frd(view.quat_wxyz_enu_flu))
    assert fleet_samples[-1]["members"][2]["t_us"] == 100_000  # frozen since tick 10
    assert collector.topic("fleet3/events")[-1] == {"schema_version": 1, "fleet_id": "fleet3", "t_us": 200_000,
                                                    "kind": "collision", "text": "vehicles 1 and 2 touch",
                                                    "vehicle_ids": ["1", "2"]}
    assert collector.get("test/fleet3/state") == [fleet_samples[-1]]
    assert collector.get("test/3/params") == [{"schema_version": 1, "vehicle_id": "3", "params": {"SIM_MASS": 2.468}}]
    assert fleet.publisher.dropped == 0


def test_every_k_th_tick_with_a_member_out_of_step(fleet_and_collector):
    """A member spawned on an odd tick publishes its own k % 2 == 0 frames; the fleet sample of
    every second world tick still holds its state of that tick."""
    fleet, collector = fleet_and_collector(every=2)
    first, late = member_sim(0), member_sim(1)
    members = {"1": fleet.member("1", OFFSETS_NED_M[0])}
    members["1"].frame(first)
    times = []
    for tick in range(1, 10):
        step(first)
        members["1"].frame(first)
        if tick == 1:
            members["2"] = fleet.member("2", OFFSETS_NED_M[1])
            members["2"].frame(late)
        else:
            step(late)
            members["2"].frame(late)
        fleet.world(10_000 * tick, [(vid, 0, False) for vid in members])
        times.append([first.t_us, late.t_us])
    fleet.event("done", "", [])
    collector.wait_for_event("done")
    assert [s["t_us"] for s in collector.topic("2/state")] == [0, 20_000, 40_000, 60_000, 80_000]
    published = collector.topic("fleet3/state")
    assert [s["t_us"] for s in published] == [10_000, 30_000, 50_000, 70_000, 90_000]
    assert [[m["t_us"] for m in s["members"]] for s in published] == times[::2]


def test_a_despawned_member_s_keys_go_and_its_id_may_come_back(fleet_and_collector):
    fleet, collector = fleet_and_collector()
    sim = member_sim(0)
    member = fleet.member("7", OFFSETS_NED_M[0])
    member.params({"SIM_MASS": 0.5})
    member.frame(sim)
    fleet.event("spawn", "7", ["7"])
    collector.wait_for_event("spawn")
    assert [s["vehicle_id"] for s in collector.get("test/7/state")] == ["7"]
    member.close()
    member.close()
    member.frame(sim)  # a despawned member's calls send nothing
    fleet.event("despawn", "7", ["7"])
    collector.wait_for_event("despawn")  # after the leave record: the keys are gone
    assert collector.get("test/7/state") == [] and collector.get("test/7/params") == []
    again = fleet.member("7", OFFSETS_NED_M[1])
    again.frame(sim)
    fleet.event("respawn", "", ["7"])
    collector.wait_for_event("respawn")
    assert [s["t_us"] for s in collector.get("test/7/state")] == [0]


def test_bad_member_ids_and_offsets_are_one_line_errors(fleet_and_collector):
    fleet, _ = fleet_and_collector()
    fleet.member("1", (0, 0, 0))
    for vid, offset, message in [("1", (0, 0, 0), "a member has it already"), ("fleet3", (0, 0, 0), "fleet's own"),
                                 ("a/b", (0, 0, 0), "must not contain '/'"), ("*", (0, 0, 0), "key chunks"),
                                 ("2", (0, float("nan"), 0), "3 finite numbers"), ("2", (0, 0), "3 finite numbers")]:
        with pytest.raises(ValueError, match=message):
            fleet.member(vid, offset)


def test_with_ros2_two_ids_of_one_namespace_are_refused_until_the_first_leaves(fleet_and_collector):
    fleet, _ = fleet_and_collector(ros2_domain_id=0)
    first = fleet.member("a-1", (0, 0, 0))
    with pytest.raises(ValueError, match=r"ROS 2 namespace /test/vehiclea_1 is member a-1's already"):
        fleet.member("a_1", (0, 0, 0))
    first.close()
    fleet.member("a_1", (0, 0, 0))


def serve_requests(fleet, answer, count: int) -> list:
    """The fake loop: waits for `count` requests and answers each with answer(query, payload) (None:
    no answer); returns them."""
    seen = []
    while len(seen) < count:
        readable, _, _ = select.select([fleet.fileno()], [], [], DEADLINE_S)
        assert readable, f"{len(seen)} of {count} requests came"
        for request, query, payload in fleet.requests():
            seen.append((query, payload))
            reply = answer(query, payload)
            if reply is not None:
                fleet.answer(request, reply)
    return seen


def reply_of(replies) -> tuple[str, dict]:
    """('ok' or 'err', the JSON) of the only reply."""
    replies = list(replies)
    assert len(replies) == 1, replies
    reply = replies[0]
    return ("ok", json.loads(reply.ok.payload.to_string())) if reply.ok is not None else \
        ("err", json.loads(reply.err.payload.to_string()))


def test_queries_go_to_the_loop_and_come_back_as_its_answers(fleet_and_collector):
    fleet, collector = fleet_and_collector()
    get = collector.session.get
    # asked before the loop reads: the bad payloads never reach it, and answer at once
    not_json = get("test/fleet3/spawn", payload=b"{nope", timeout=DEADLINE_S)
    not_object = get("test/fleet3/despawn", payload=b"[1, 2]", timeout=DEADLINE_S)
    spawn = get("test/fleet3/spawn", payload=json.dumps({"vehicle_id": "9", "profile": "udp"}), timeout=DEADLINE_S)
    members = get("test/fleet3/members", timeout=DEADLINE_S)
    refused = get("test/fleet3/despawn", payload=b'{"vehicle_id": "8"}', timeout=DEADLINE_S)
    everything = get("test/fleet3/*", timeout=DEADLINE_S)  # a wildcard: members (and state) only

    def answer(query, payload):
        if query == "spawn":
            return {"spawned": payload["vehicle_id"]}
        if query == "despawn":
            return {"error": f"no member {payload['vehicle_id']}"}
        return {"members": ["1", "9"]}
    seen = serve_requests(fleet, answer, 4)
    assert sorted(seen, key=json.dumps) == sorted([("spawn", {"vehicle_id": "9", "profile": "udp"}), ("members", {}),
                                                   ("despawn", {"vehicle_id": "8"}), ("members", {})], key=json.dumps)
    assert reply_of(not_json) == ("err", {"schema_version": 1, "fleet_id": "fleet3",
                                          "error": "the payload of a spawn query is not JSON"})
    assert reply_of(not_object)[1]["error"] == "the payload of a despawn query is not a JSON object"
    assert reply_of(spawn) == ("ok", {"schema_version": 1, "fleet_id": "fleet3", "spawned": "9"})
    assert reply_of(members) == ("ok", {"schema_version": 1, "fleet_id": "fleet3", "members": ["1", "9"]})
    assert reply_of(refused) == ("err", {"schema_version": 1, "fleet_id": "fleet3", "error": "no member 8"})
    assert reply_of(everything)[1]["members"] == ["1", "9"]  # no world tick yet: no state to answer


def test_a_query_the_loop_does_not_answer_gets_an_error_reply(fleet_and_collector):
    fleet, collector = fleet_and_collector()
    waiting = collector.session.get("test/fleet3/members", timeout=DEADLINE_S)
    assert serve_requests(fleet, lambda query, payload: None, 1) == [("members", {})]
    kind, reply = reply_of(waiting)   # within the 1 s answer timeout of the fixture, not Zenoh's 20 s
    assert kind == "err" and reply["error"] == "no answer from the SITL within 1 s"


def test_a_publisher_that_dies_leaves_a_descriptor_that_stays_quiet(fleet_and_collector):
    fleet, _ = fleet_and_collector()
    os.kill(fleet.publisher.pid, signal.SIGKILL)
    fleet.publisher.send(b"", droppable=True)   # nothing: the loop carries on
    readable, _, _ = select.select([fleet.fileno()], [], [], DEADLINE_S)
    assert readable and fleet.requests() == []   # its end
    assert select.select([fleet.fileno()], [], [], 0)[0] == []  # the same number, quiet from now on
    member = fleet.member("1", (0, 0, 0))
    member.frame(member_sim(0))
    fleet.world(0, [("1", 0, False)])


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    telemetry.add_arguments(parser)
    return parser.parse_args(argv)


def test_fleet_from_args_null_and_its_option_errors():
    null = telemetry.fleet_from_args(parse("--no-zenoh"), 0)
    assert isinstance(null, telemetry.NullFleetTelemetry) and null.fileno() is None and null.requests() == []
    assert isinstance(null.member("1", (0, 0, 0)), telemetry.NullTelemetry)
    listen = ["--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"]
    for argv, message in [(["--ros2", "--ros2-namespace", "/uav"], "--ros2-namespace"),
                          (["--no-zenoh", "--ros2"], "--no-zenoh"), (["--vehicle-id", "x"], "--vehicle-id"),
                          (["--ros2", "--zenoh-prefix", "9sim", *listen], "--zenoh-prefix"),
                          (["--ros2", "--ros2-domain-id", "300", *listen], "--ros2-domain-id"),
                          (["--zenoh-prefix", "a//b", "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"], "--zenoh-prefix"),
                          (["--zenoh-listen", "tcp/127.0.0.1"], "HOST:PORT"),
                          (["--zenoh-every", "0", "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"], "--zenoh-every")]:
        with pytest.raises(OptionError, match=message) as err:
            telemetry.fleet_from_args(parse(*argv), 0)
        assert "\n" not in str(err.value)


def test_the_sitl_side_imports_no_zenoh():
    code = "import sys, sitl.telemetry, sitl.zenoh_telemetry; sys.exit('zenoh' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_a_fleet_process_publishes_its_members_and_answers_queries_through_its_loop(spawn, tmp_path):
    """`python -m sitl --fleet 2` with Zenoh on: a member spawned over Zenoh appears in the fleet
    sample at its offset, the members query lists it, a despawn removes it; the fleet's events tell."""
    k = 160
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    Fleet(spawn, write(tmp_path, table() + table(offset_m=[0.0, 2.0])), 2, "--instance", str(k), "--realtime", "1",
          "--zenoh-listen", endpoint, "--zenoh-prefix", "test", "--zenoh-priority", "normal", zenoh=True)
    collector = Collector(endpoint, f"test/fleet{k}/*")
    try:
        check_a_spawn_and_a_despawn(collector, k)
    finally:
        collector.session.close()


def check_a_spawn_and_a_despawn(collector: Collector, k: int) -> None:
    query = lambda name, payload=None: reply_of(collector.session.get(f"test/fleet{k}/{name}", payload=payload,
                                                                      timeout=DEADLINE_S))
    new = str(k + 3)
    kind, spawned = query("spawn", json.dumps({"instance": k + 2, "offset_m": [0, 8], "listen": "udp:127.0.0.1:0"}))
    assert kind == "ok" and spawned["ok"] and spawned["vehicle_id"] == new, spawned
    deadline = time.monotonic() + DEADLINE_S
    while not (collector.topic("state") and len(collector.topic("state")[-1]["members"]) == 3):
        assert time.monotonic() < deadline, collector.topic("state")[-1:]
        time.sleep(0.05)
    entry = {m["vehicle_id"]: m for m in collector.topic("state")[-1]["members"]}[new]
    assert entry["offset_ned_m"] == [0.0, 8.0, 0.0] and entry["pos_ned_m"][:2] == [0.0, 8.0]  # at rest on its home
    assert sorted(m["vehicle_id"] for m in query("members")[1]["members"]) == sorted([str(k + 1), str(k + 2), new])
    assert query("despawn", json.dumps({"vehicle_id": new}))[0] == "ok"
    assert query("despawn", json.dumps({"vehicle_id": new})) == (
        "err", {"schema_version": 1, "fleet_id": f"fleet{k}", "ok": False, "error": f"no member {new!r}"})
    assert len(query("members")[1]["members"]) == 2
    collector.wait_for_event("despawn")
    assert [e["kind"] for e in collector.topic("events") if e["vehicle_ids"] == [new]] == ["spawn", "despawn"]
