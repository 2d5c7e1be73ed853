"""ROS 2 topics of the SITL (`--ros2`), MCAP recording, replay and tlog conversion (docs/ros2.md).

The format checks use rmw_zenoh's design document's own examples and hashes published by ROS 2
Jazzy; the end-to-end test decodes every message with rosbags' deserialiser and compares it with
the MAVLink bundle of the same frame. Every process runs on free loopback ports (explicit Zenoh
endpoints, multicast scouting off), bounded in time, and is killed at the end.
"""
import json
import math
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from support.driver import DEADLINE_S, DT_US, Driver, f32
from support.fleet import Fleet, Member, table, write
from support.processes import free_tcp_port
from sitl.geo import Home
from wire import ros2_graph as graph

from wire.ros2_messages import ROS_TYPES, deserialize, type_hash
from vehicle import frames

STEPS = 200
NS = "/quadsitl/vehicle1"

# ROS 2 Jazzy's hashes as published (rmw_zenoh's documents and keys captured from Jazzy nodes).
PUBLISHED_HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "sensor_msgs/msg/Imu": "RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b",
    "sensor_msgs/msg/MagneticField": "RIHS01_e80f32f56a20486c9923008fc1a1db07bbb273cbbf6a5b3bfa00835ee00e4dff",
    "sensor_msgs/msg/FluidPressure": "RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32",
}
TALKER_TOKEN = ("@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::"
                "String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,")
"""The design document's example publisher token (demo talker: reliable, volatile, keep-last 7)."""


def test_type_hashes_are_the_ones_ros2_jazzy_publishes():
    for ros_type, digest in PUBLISHED_HASHES.items():
        assert type_hash(ros_type) == digest


def test_keys_and_tokens_have_the_design_documents_form():
    string, digest = "std_msgs/msg/String", PUBLISHED_HASHES["std_msgs/msg/String"]
    assert graph.data_key(0, "/chatter", string, digest) == f"0/chatter/std_msgs::msg::dds_::String_/{digest}"
    assert graph.publisher_token(0, "8b20917502ee955ac4476e0266340d5c", "/", "talker", 10, "/chatter", string,
                                 digest, graph.Qos(depth=7)) == TALKER_TOKEN
    assert (graph.node_token(0, "aac3178e146ba6f1fc6e6a4085e77f21", "/", "listener")
            == "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener")
    assert graph.Qos(reliable=False, transient_local=True, depth=0).chunk() == "2:1:2,:,:,:,,"
    assert graph.Qos(depth=graph.DEFAULT_DEPTH).chunk() == "::,:,:,:,,"
    assert graph.bridge_key("/quadsitl/vehicle1/odom") == "quadsitl/vehicle1/odom"
    assert graph.parse_data_key(graph.data_key(3, NS + "/odom", "nav_msgs/msg/Odometry", "RIHS01_x")) == (
        3, NS + "/odom", "nav_msgs/msg/Odometry", "RIHS01_x")
    assert graph.parse_data_key("quadsitl/1/state") is None
    assert graph.ros_type_of("nav_msgs::msg::dds_::Odometry_") == "nav_msgs/msg/Odometry"
    for bad in ("quadsitl/1", "/1abc", "/a//b", "/a-b", "/"):
        with pytest.raises(ValueError):
            graph.check_name(bad, "name")


def test_gid_and_attachment_are_rmw_zenohs():
    # a token captured from rmw_zenoh_cpp 0.2.13 (Jazzy) and the GID it gave that publisher
    token = ("@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::"
             "String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,")
    gid = graph.gid(token)
    assert gid.hex() == "31b1bb10e2fda68e3b7018e216540748"
    packed = graph.attachment(7, 1_700_000_000_123_456_789, gid)
    assert packed == zenoh.ext.z_serialize((zenoh.ext.Int64(7), zenoh.ext.Int64(1_700_000_000_123_456_789),
                                            gid)).to_bytes()
    assert graph.parse_attachment(packed) == (7, 1_700_000_000_123_456_789, gid)


def session_to(endpoint: str) -> zenoh.Session:
    config = zenoh.Config()
    for key, value in (("mode", '"peer"'), ("scouting/multicast/enabled", "false"), ("listen/endpoints", "[]"),
                       ("connect/endpoints", json.dumps([endpoint]))):
        config.insert_json5(key, value)
    return zenoh.open(config)


class Collector:
    """Every sample under `key` with its key, payload and attachment, in arrival order."""

    def __init__(self, session: zenoh.Session, key: str):
        self.samples: list[tuple[str, bytes, bytes | None]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._note)

    def _note(self, sample) -> None:
        with self._lock:
            attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes(), attachment))

    def wait_for(self, predicate, what: str) -> None:
        deadline = time.monotonic() + DEADLINE_S
        while not predicate(list(self.samples)):
            assert time.monotonic() < deadline, f"never saw {what}"
            time.sleep(0.05)


def stamp_us(stamp) -> int:
    return stamp.sec * 1_000_000 + stamp.nanosec // 1000


def by_topic(samples) -> dict[str, list]:
    """rmw_zenoh samples decoded: topic -> [(message, attachment)] in arrival order."""
    out: dict[str, list] = {}
    for key, payload, attachment in samples:
        parsed = graph.parse_data_key(key)
        if parsed is not None:
            out.setdefault(parsed[1], []).append((deserialize(payload, parsed[2]), attachment))
    return out


def test_every_ros2_message_of_a_run_decodes_to_the_vehicles_state_and_is_recorded_and_replayed(spawn, tmp_path):
    from mcap.reader import make_reader
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    sitl = spawn("-m", "sitl", "--listen", "udp:127.0.0.1:0", "--zenoh-listen", endpoint, "--ros2",
                 "--zenoh-priority", "normal", "--param", "BAT_ENABLE=1")
    driver = Driver(sitl)
    session = session_to(endpoint)
    rmw = Collector(session, "0/**")
    bridge = Collector(session, "quadsitl/vehicle1/odom")
    flight = tmp_path / "flight.mcap"
    recorder = spawn("-m", "sitl.record", "--out", str(flight), "--zenoh-connect", endpoint)
    assert recorder.line().startswith("recording to")

    def clock_of_t0(samples) -> bool:
        return any(k.startswith("0/clock/") and stamp_us(deserialize(p, "rosgraph_msgs/msg/Clock").clock) == 0
                   for k, p, _ in samples)
    tokens = []
    deadline = time.monotonic() + DEADLINE_S
    while not (clock_of_t0(rmw.samples) and bridge.samples):  # subscribers (ours, the recorder's) known
        assert time.monotonic() < deadline, "the ROS 2 topics never came"
        driver.reset()
        driver.bundle()
        time.sleep(0.2)
    time.sleep(1.0)  # the recorder's subscriptions too
    rmw.samples.clear()
    bundles = driver.run(STEPS)
    last = STEPS * DT_US
    rmw.wait_for(lambda s: any(k.startswith(f"0/{NS[1:]}/odom/") and stamp_us(
        deserialize(p, "nav_msgs/msg/Odometry").header.stamp) == last for k, p, _ in s), "the last odometry")
    tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=5.0)]

    topics = by_topic(rmw.samples)
    runs = {topic: [(m, a) for m, a in msgs] for topic, msgs in topics.items()}
    # the run: from the last t_0 on (the reset's frame)
    for topic, msgs in runs.items():
        stamps = [stamp_us(m.clock if topic == "/clock" else m.header.stamp if topic != "/tf"
                           else m.transforms[0].header.stamp) for m, _ in msgs]
        start = max(i for i, s in enumerate(stamps) if s == 0) if 0 in stamps else 0
        runs[topic] = msgs[start:]
    clocks = [stamp_us(m.clock) for m, _ in runs["/clock"]]
    assert clocks == sorted(bundles), "one /clock per frame, strictly increasing, equal to the simulated time"
    for topic in ("odom", "pose", "imu", "motors", "battery"):
        assert len(runs[f"{NS}/{topic}"]) == len(bundles), topic
    assert len(runs["/tf"]) == len(bundles)
    assert 0 < len(runs[f"{NS}/navsat"]) <= len(bundles) // 9

    sequences = [graph.parse_attachment(a)[0] for _, a in runs[f"{NS}/odom"]]
    assert sequences == list(range(sequences[0], sequences[0] + len(sequences)))
    for topic, msgs in runs.items():
        gids = {graph.parse_attachment(a)[2] for _, a in msgs}
        assert len(gids) == 1

    for (odom, _), (pose, _), (tf, _), (imu, _), (motors, _), (battery, _) in zip(
            *(runs[t] for t in (f"{NS}/odom", f"{NS}/pose", "/tf", f"{NS}/imu", f"{NS}/motors", f"{NS}/battery"))):
        t_us = stamp_us(odom.header.stamp)
        b = bundles[t_us]
        lp, aq, hil, act = (b[t] for t in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "HIL_STATE_QUATERNION",
                                          "ACTUATOR_OUTPUT_STATUS"))
        assert odom.header.frame_id == pose.header.frame_id == "map" and odom.child_frame_id == "vehicle1/base_link"
        p, q = odom.pose.pose.position, odom.pose.pose.orientation
        assert [lp.x, lp.y, lp.z] == f32(frames.enu_to_ned((p.x, p.y, p.z)))
        assert list(hil.attitude_quaternion) == f32(frames.quat_enu_flu_to_ned_frd((q.w, q.x, q.y, q.z)))
        w = odom.twist.twist.angular
        assert [aq.rollspeed, aq.pitchspeed, aq.yawspeed] == f32(frames.flu_to_frd((w.x, w.y, w.z)))
        v = odom.twist.twist.linear
        vel_enu = frames.quat_rotate((q.w, q.x, q.y, q.z), (v.x, v.y, v.z))
        assert [lp.vx, lp.vy, lp.vz] == pytest.approx(frames.enu_to_ned(vel_enu), abs=1e-6)
        assert stamp_us(pose.header.stamp) == stamp_us(tf.transforms[0].header.stamp) == t_us == act.time_usec
        assert pose.pose == odom.pose.pose
        tr = tf.transforms[0].transform
        assert (tr.translation.x, tr.translation.y, tr.translation.z) == (p.x, p.y, p.z)
        assert tf.transforms[0].child_frame_id == "vehicle1/base_link"
        assert list(act.actuator[:8]) == f32(list(motors.effort) + list(motors.velocity))
        assert motors.name == [f"rotor_{i}" for i in range(4)]
        assert (imu.orientation.w, imu.orientation.x) == (q.w, q.x)
        gyro_sigma = math.sqrt(imu.angular_velocity_covariance[0])
        av = imu.angular_velocity
        assert np.allclose((av.x, av.y, av.z), (w.x, w.y, w.z), atol=6 * gyro_sigma)
        assert 0.0 < battery.percentage <= 1.0 and battery.voltage > 0 and battery.current <= 0
        assert stamp_us(imu.header.stamp) == stamp_us(battery.header.stamp) == t_us

    home = Home()
    for fix, _ in runs[f"{NS}/navsat"]:  # the GNSS model: the true position plus errors of centimetres
        lp = bundles[stamp_us(fix.header.stamp)]["LOCAL_POSITION_NED"]
        lat, lon = home.projection.reproject(lp.x, lp.y)
        assert (fix.latitude, fix.longitude) == pytest.approx((lat, lon), abs=0.2 / 111e3)
        assert fix.altitude == pytest.approx(home.alt_m - lp.z, abs=0.3) and fix.header.frame_id == "vehicle1/gps"

    expected_tokens = {graph.node_token(0, tokens[0].split("/")[2], NS, "sitl")}
    assert expected_tokens <= set(tokens)
    zid = tokens[0].split("/")[2]
    for i, (what, ros_type) in enumerate(ROS_TYPES.items(), start=1):
        name = what if what in ("clock", "tf") else f"{NS[1:]}/{what}"
        assert graph.publisher_token(0, zid, NS, "sitl", i, "/" + name, ros_type, type_hash(ros_type),
                                     graph.Qos(depth=10)) in tokens
    assert deserialize(bridge.samples[-1][1], "nav_msgs/msg/Odometry").child_frame_id == "vehicle1/base_link"

    time.sleep(2.0)  # the recorder, a process of its own, receives the same samples a moment later
    recorder.proc.send_signal(signal.SIGINT)
    recorder.proc.wait(timeout=DEADLINE_S)
    assert recorder.proc.returncode == 0

    # the MCAP file, read by the mcap library and decoded by rosbags from the file's own schemas
    store = get_typestore(Stores.EMPTY)
    recorded: dict[str, list] = {}
    registered: set[int] = set()   # the schemas' ids whose types the store has (parsing one costs ~1 ms)
    with open(flight, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "cdr":
                assert schema.encoding == "ros2msg"
                if schema.id not in registered:
                    store.register(get_types_from_msg(schema.data.decode(), schema.name))
                    registered.add(schema.id)
                recorded.setdefault(channel.topic, []).append(
                    (message.log_time, store.deserialize_cdr(message.data, schema.name)))
            else:
                assert channel.message_encoding == "json"
                json.loads(message.data)
    recorded_clock = [(t, stamp_us(m.clock)) for t, m in recorded["/clock"]]
    assert all(t == s * 1000 for t, s in recorded_clock)
    assert [s for _, s in recorded_clock][-len(clocks):] == clocks
    assert stamp_us(recorded[f"{NS}/odom"][-1][1].header.stamp) == last

    # replay at 20x into a fresh subscriber: the recorded messages, in order, with their stamps
    replay_endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    listener_config = zenoh.Config()
    for key, value in (("mode", '"peer"'), ("scouting/multicast/enabled", "false"),
                       ("listen/endpoints", json.dumps([replay_endpoint])), ("connect/endpoints", "[]")):
        listener_config.insert_json5(key, value)
    listener = zenoh.open(listener_config)
    replayed = Collector(listener, "0/clock/**")
    done = subprocess.run([sys.executable, "-m", "sitl.replay", str(flight), "--speed", "20",
                           "--zenoh-connect", replay_endpoint], capture_output=True, text=True, timeout=DEADLINE_S * 2)
    assert done.returncode == 0, done.stderr
    replayed.wait_for(lambda s: len(s) == len(recorded_clock), "every replayed /clock")
    assert [stamp_us(deserialize(p, "rosgraph_msgs/msg/Clock").clock) for _, p, _ in replayed.samples] == [
        s for _, s in recorded_clock]
    listener.close()
    session.close()


def test_a_tlog_converts_to_an_mcap_of_the_same_states(tmp_path, spawn):
    from mcap.reader import make_reader


    tlog, out = tmp_path / "run.tlog", tmp_path / "run.mcap"
    sitl = spawn("-m", "sitl", "--listen", "udp:127.0.0.1:0", "--no-zenoh", "--tlog", str(tlog))
    driver = Driver(sitl)
    bundles = driver.run(20)
    sitl.proc.send_signal(signal.SIGINT)  # a clean stop closes the tlog
    assert sitl.proc.wait(timeout=DEADLINE_S) == 0
    done = subprocess.run([sys.executable, "-m", "sitl.record", "--from-tlog", str(tlog), "--out", str(out)],
                          capture_output=True, text=True, timeout=DEADLINE_S)
    assert done.returncode == 0, done.stderr
    odoms = {}
    with open(out, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic == f"{NS}/odom":
                odom = deserialize(message.data, schema.name)
                odoms[stamp_us(odom.header.stamp)] = odom
                assert message.log_time == stamp_us(odom.header.stamp) * 1000
    assert set(bundles) <= set(odoms)
    for t_us, b in bundles.items():
        p = odoms[t_us].pose.pose.position
        lp = b["LOCAL_POSITION_NED"]
        assert [lp.x, lp.y, lp.z] == f32(frames.enu_to_ned((p.x, p.y, p.z)))
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(b"\x00" * 10)
    done = subprocess.run([sys.executable, "-m", "sitl.record", "--from-tlog", str(bad), "--out", str(out)],
                          capture_output=True, text=True, timeout=DEADLINE_S)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr


def test_a_flown_history_writes_an_mcap_of_its_frames(tmp_path):
    from mcap.reader import make_reader

    from gcs_scripts.mcap_export import write_history
    from gcs_scripts.openloop import scenarios
    from gcs_scripts.openloop.schedule import fly_schedule_offline

    h = fly_schedule_offline(scenarios.build("line", wind=False, seed=0).shortened(30))
    path = tmp_path / "line.mcap"
    assert write_history(str(path), h, 3) == 5 * len(h.t_s)
    got: dict[str, list] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            got.setdefault(channel.topic, []).append((message.log_time, deserialize(message.data, schema.name)))
    assert sorted(got) == ["/clock", "/quadsitl/vehicle3/motors", "/quadsitl/vehicle3/odom",
                           "/quadsitl/vehicle3/pose", "/tf"]
    for k, (log_time, odom) in enumerate(got["/quadsitl/vehicle3/odom"]):
        assert log_time == stamp_us(odom.header.stamp) * 1000 == round(h.t_s[k] * 1e6) * 1000
        p, q = odom.pose.pose.position, odom.pose.pose.orientation
        assert (p.x, p.y, p.z) == tuple(h.pos_enu_m[k])
        assert frames.quat_to_euler((q.w, q.x, q.y, q.z)) == pytest.approx(tuple(h.euler_rad[k]), abs=1e-12)
        motors = got["/quadsitl/vehicle3/motors"][k][1]
        assert list(motors.velocity) == list(h.rotor_radps[k]) and list(motors.effort) == list(h.volts_v[k])


def test_a_fleets_members_publish_in_one_map_beside_the_worlds_one_clock(spawn, tmp_path):
    """`--fleet --ros2`: each member's topics in its namespace, its pose in map at its offset from
    the world's origin, /tf naming its body, its own sensor noise; one /clock, the fleet node's,
    once a world tick; the nodes' entity ids distinct in the session; a despawned member's node
    leaves the graph."""
    k = 180
    prefix = f"ros2fleet{random.randrange(10 ** 6)}"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    fleet = Fleet(spawn, write(tmp_path, table() + table(offset_m=[1.0, 2.0])), 2, "--instance", str(k),
                  "--zenoh-prefix", prefix, f"--zenoh-listen={endpoint}", "--zenoh-priority", "normal", "--ros2",
                  zenoh=True)
    session = session_to(endpoint)
    try:
        _fly_a_ros2_fleet(session, fleet, prefix, k)
    finally:
        session.close()


def _fly_a_ros2_fleet(session, fleet: Fleet, prefix: str, k: int) -> None:
    """The test's flight and checks, on `session` (closed by the test whatever happens)."""
    rmw = Collector(session, "0/**")
    ids = (k + 1, k + 2)
    members = [Member(fleet.udp[i]) for i in ids]
    spaces = [f"/{prefix}/vehicle{i}" for i in ids]
    offsets_enu = [(0.0, 0.0, 0.0), frames.ned_to_enu((1.0, 2.0, 0.0))]
    step, positions = 0, {}

    def fly(steps: int) -> None:
        nonlocal step
        for _ in range(steps):
            for m in members:
                m.send(step * DT_US, [0.55] * 4)   # a vertical climb: rates exactly zero
            for i, m in enumerate(members):
                m.state()
                lp = m.last["LOCAL_POSITION_NED"]
                positions[(i, (step + 1) * DT_US)] = (lp.x, lp.y, lp.z)
            step += 1
    deadline = time.monotonic() + DEADLINE_S
    while not all(f"{ns}/odom" in by_topic(rmw.samples) for ns in spaces) or "/clock" not in by_topic(rmw.samples):
        assert time.monotonic() < deadline, "the fleet's ROS 2 topics never came"
        fly(10)
    rmw.samples.clear()
    first = step
    fly(50)
    rmw.wait_for(lambda s: all(any(stamp_us(m.header.stamp) == step * DT_US for m, _ in by_topic(s).get(f"{ns}/odom", []))
                               for ns in spaces), "the last odometry of both")
    topics = by_topic(rmw.samples)
    for i, ns in enumerate(spaces):
        odoms = [m for m, _ in topics[f"{ns}/odom"] if first * DT_US < stamp_us(m.header.stamp) <= step * DT_US]
        assert len(odoms) == 50
        for odom in odoms:
            assert odom.header.frame_id == "map" and odom.child_frame_id == f"vehicle{ids[i]}/base_link"
            p = odom.pose.pose.position
            local_enu = frames.ned_to_enu(positions[(i, stamp_us(odom.header.stamp))])
            assert [p.x, p.y, p.z] == pytest.approx([a + b for a, b in zip(local_enu, offsets_enu[i])], rel=1e-6, abs=1e-6)
    assert {m.transforms[0].child_frame_id for m, _ in topics["/tf"]} == {f"vehicle{i}/base_link" for i in ids}
    # the same flight, true rates zero: each gyro reading is the member's own noise and bias; with
    # one seed for both, one member's would be the other's sequence, shifted by the frames between
    # their first readings
    for ns in spaces:
        assert all((m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z) == (0.0, 0.0, 0.0)
                   for m, _ in topics[f"{ns}/odom"])
    gyros = [[(m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z) for m, _ in topics[f"{ns}/imu"]]
             for ns in spaces]
    assert min(map(len, gyros)) >= 40
    assert not [d for d in range(-5, 6) if gyros[0][max(0, d):][:30] == gyros[1][max(0, -d):][:30]], \
        "the members draw one noise sequence"
    clocks = topics["/clock"]
    assert len({graph.parse_attachment(a)[2] for _, a in clocks}) == 1, "one /clock publisher"
    stamps = [stamp_us(m.clock) for m, _ in clocks]
    assert stamps == sorted(set(stamps)) and set(range((first + 1) * DT_US, (step + 1) * DT_US, DT_US)) <= set(stamps)

    def graph_tokens() -> list[str]:
        return [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=5.0)]
    tokens = graph_tokens()
    clock_publishers = [t for t in tokens if f"/{graph.mangle('/clock')}/" in t]
    assert len(clock_publishers) == 1 and graph.mangle(f"/{prefix}/fleet{k}") in clock_publishers[0]
    entities = [tuple(t.split("/")[3:5]) for t in tokens]
    assert len(entities) == len(set(entities)) == 3 + 2 * len(ROS_TYPES) - 1, "node and entity ids unique"
    gone = [json.loads(r.ok.payload.to_string()) for r in
            session.get(f"{prefix}/fleet{k}/despawn", payload=json.dumps({"vehicle_id": str(ids[1])}), timeout=20)]
    assert gone[0]["ok"], gone
    deadline = time.monotonic() + DEADLINE_S
    while any(graph.mangle(spaces[1]) in t for t in graph_tokens()):
        assert time.monotonic() < deadline, "the despawned member's node stayed"
        time.sleep(0.1)
    assert any(graph.mangle(spaces[0]) in t for t in graph_tokens())


def test_the_namespace_follows_the_vehicle_and_bad_ros2_options_are_one_line_errors():
    import argparse

    from sitl import telemetry

    parser = argparse.ArgumentParser()
    telemetry.add_arguments(parser)
    assert telemetry.ros2_namespace(parser.parse_args(["--ros2"]), "7") == "/quadsitl/vehicle7"
    assert telemetry.ros2_namespace(parser.parse_args(["--zenoh-prefix", "fleet-a/sim"]), "x-1") == \
        "/fleet_a/sim/vehiclex_1"
    assert telemetry.ros2_namespace(parser.parse_args(["--ros2-namespace", "/uav/one"]), "1") == "/uav/one"
    for argv, message in ((["--ros2", "--no-zenoh"], "--no-zenoh"),
                          (["--ros2", "--ros2-namespace", "/1uav"], "--ros2-namespace"),
                          (["--ros2", "--ros2-domain-id", "300"], "--ros2-domain-id")):
        done = subprocess.run([sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--zenoh-listen",
                               f"tcp/127.0.0.1:{free_tcp_port()}", *argv], capture_output=True, text=True,
                              timeout=DEADLINE_S)
        assert done.returncode == 2 and message in done.stderr and done.stderr.count("\n") == 1, done.stderr


def test_record_and_replay_refuse_bad_input_in_one_line(tmp_path):
    not_mcap = tmp_path / "not.mcap"
    not_mcap.write_bytes(b"plain text, no MCAP magic\n")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    for argv in (["sitl.replay", str(not_mcap), "--wait", "0", "--zenoh-connect", endpoint],
                 ["sitl.replay", str(tmp_path / "missing.mcap")],
                 ["sitl.replay", str(not_mcap), "--speed", "0"],
                 ["sitl.record", "--out", str(tmp_path / "x.mcap"), "--ros2-domain-id", "999"],
                 ["sitl.record", "--from-tlog", str(tmp_path / "missing.tlog"), "--out", str(tmp_path / "y.mcap")]):
        done = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=DEADLINE_S)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and "error" in done.stderr, (argv, done.stderr)
