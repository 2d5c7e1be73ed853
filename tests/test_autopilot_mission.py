"""The mission protocol against the fake autopilot (drops, repeats, refusals, silence), and the
.plan and QGC WPL files."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_scripts.autopilot import link, mission, modes, paths, plan_files, truth
from vehicle import frames
from support.autopilot import FakeAutopilot

HOME = FakeAutopilot.home


def _connected(fake, timeout_s=0.2):
    ap = link.Autopilot(fake.address, timeout_s=timeout_s, retries=5)
    ap.connect(timeout_s=3)
    return ap


@pytest.mark.parametrize("faults", [{}, {"drop_requests": {0, 3, 7}}, {"repeat_requests": True},
                                    {"drop_requests": {2}, "repeat_requests": True}])
def test_upload_then_download_gives_the_mission_back(faults):
    items = paths.mission_items("line", HOME)
    seen = []
    with FakeAutopilot(**faults) as fake, _connected(fake) as ap:
        mission.upload(ap, items, progress=lambda n, total: seen.append((n, total)))
        back = mission.download(ap)
    assert len(back) == len(items)
    assert all(a.close_to(b) or (math.isnan(a.params[3]) and math.isnan(b.params[3])) for a, b in zip(items, back))
    assert seen[-1] == (len(items), len(items)) and [n for n, _ in seen] == sorted(n for n, _ in seen)


def test_clear_and_an_empty_mission():
    with FakeAutopilot() as fake, _connected(fake) as ap:
        mission.upload(ap, paths.mission_items("circle", HOME))
        mission.clear(ap)
        assert mission.download(ap) == []
        mission.upload(ap, [])
        assert fake.mission == []


def test_a_refused_upload_names_the_result():
    with FakeAutopilot(refuse_upload=mavlink.MAV_MISSION_NO_SPACE) as fake, _connected(fake) as ap:
        with pytest.raises(link.Refused, match="MAV_MISSION_NO_SPACE"):
            mission.upload(ap, paths.mission_items("line", HOME))


def test_px4_takes_the_missions_and_refuses_a_do_command_with_a_position_frame():
    with FakeAutopilot(autopilot=modes.PX4) as fake, _connected(fake) as ap:
        for name in ("line", "circle"):
            mission.upload(ap, paths.mission_items(name, HOME))
        speed = mission.Item(mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, (1, 0.5, -1, 0))
        with pytest.raises(link.Refused, match="MAV_MISSION_UNSUPPORTED"):
            mission.upload(ap, paths.mission_items("line", HOME)[:2] + [speed])


def test_a_lost_autopilot_times_out():
    with FakeAutopilot() as fake, _connected(fake, timeout_s=0.1) as ap:
        fake.silent = True
        with pytest.raises(link.NoAnswer, match="mission upload: no answer after 5 tries"):
            mission.upload(ap, paths.mission_items("line", HOME))
        with pytest.raises(link.NoAnswer, match="MISSION_COUNT"):
            mission.download(ap)


def test_the_missions_follow_the_paths():
    for name in ("line", "circle"):
        items = paths.mission_items(name, HOME)
        assert items[0].command == mavlink.MAV_CMD_NAV_TAKEOFF and items[-1].command == mavlink.MAV_CMD_NAV_LAND
        wps = [paths.latlon_to_ned(HOME, it.x, it.y, it.z) for it in items if it.command == mavlink.MAV_CMD_NAV_WAYPOINT]
        enu = [frames.ned_to_enu(p) for p in wps]
        assert truth.cross_track_m(enu, paths.path_polyline_enu(name)).max() < 1e-6
        speeds = [it.params[1] for it in items if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED]
        assert min(speeds) >= paths.MIN_SPEED_MPS and max(speeds) < 1.0
        assert {it.frame for it in items if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED} == {mavlink.MAV_FRAME_MISSION}
        spacing_m = np.linalg.norm(np.diff(wps, axis=0)[1:], axis=1)
        radii = [it.params[1] for it in items if it.command == mavlink.MAV_CMD_NAV_WAYPOINT]
        assert max(radii) <= spacing_m.min() / 2 + 1e-6 and min(radii) > 0


@pytest.mark.parametrize("write,read", [(plan_files.write_plan, plan_files.read_plan),
                                        (plan_files.write_wpl, plan_files.read_wpl)])
def test_plan_and_wpl_round_trips(tmp_path, write, read):
    items = paths.mission_items("circle", HOME)
    write(tmp_path / "m", HOME, items)
    home, back = read(tmp_path / "m")
    assert plan_files.read(tmp_path / "m")[0] == home
    assert home == pytest.approx(HOME)
    for a, b in zip(items, back, strict=True):
        assert a.command == b.command and a.frame == b.frame
        assert [x for x in (*a.params, a.x, a.y, a.z) if not math.isnan(x)] == \
            pytest.approx([x for x in (*b.params, b.x, b.y, b.z) if not math.isnan(x)], abs=1e-8)


def test_bad_files_are_named(tmp_path):
    (tmp_path / "a.plan").write_text('{"mission": {"items": [{"type": "ComplexItem"}]}}')
    with pytest.raises(ValueError, match="item 0 is a ComplexItem"):
        plan_files.read(tmp_path / "a.plan")
    (tmp_path / "b.waypoints").write_text("QGC WPL 110\n0\t1\t0\n")
    with pytest.raises(ValueError, match="line 2: 12 fields"):
        plan_files.read(tmp_path / "b.waypoints")
    (tmp_path / "c.txt").write_text("nothing")
    with pytest.raises(ValueError, match="not a QGroundControl plan"):
        plan_files.read(tmp_path / "c.txt")
