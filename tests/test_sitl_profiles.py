"""The profiles registry (sitl.profiles): discovery, selection, and each profile's options checked
before anything is opened."""
from __future__ import annotations

import argparse
from types import SimpleNamespace

import pytest

from sitl import profiles
from sitl.options import OptionError, build_parser, parse
from sitl.profiles import px4, udp

INTERFACE = ("NAME", "HELP", "SELECTOR", "add_arguments", "prepare", "run")


def test_profiles_are_found_default_first_each_with_the_interface():
    found = profiles.found()
    assert found[:1] == (udp,) and px4 in found
    for profile in found:
        assert all(hasattr(profile, name) for name in INTERFACE), profile
        assert "\n" not in profile.HELP
    assert [p.SELECTOR for p in found].count(None) == 1


def test_the_default_profile_unless_a_selector_is_given():
    assert parse(build_parser(), []).profile is udp
    opts = parse(build_parser(), ["--px4"])
    assert opts.profile is px4 and opts.plan.options is opts


def _fake(name: str, selector: str | None):
    return SimpleNamespace(NAME=name, HELP=f"the {name} profile", SELECTOR=selector,
                           add_arguments=lambda group: None)


def test_two_selectors_are_a_usage_error(capsys):
    fakes = (_fake("plain", None), _fake("a", "--a"), _fake("b", "--b"))
    parser = argparse.ArgumentParser()
    profiles.add_arguments(parser, fakes)
    assert profiles.chosen(parser.parse_args([]), fakes).NAME == "plain"
    assert profiles.chosen(parser.parse_args(["--b"]), fakes).NAME == "b"
    with pytest.raises(SystemExit):
        parser.parse_args(["--a", "--b"])
    assert "argument --b: not allowed with argument --a" in capsys.readouterr().err


@pytest.mark.parametrize("args,needle", [
    (["--px4-wait-ms", "0"], "--px4-wait-ms"),
    (["--px4-wait-ms", "901"], "--px4-wait-ms"),
    (["--px4-port", "70000"], "--px4-port"),
    (["--px4-port", "x"], "--px4-port"),
    (["--px4-host", "example.com"], "--px4-host"),
    (["--sensor-seed", "-1"], "--sensor-seed"),
    (["--param", "SIM_MASS=-1"], "SIM_MASS"),
])
def test_px4_options_are_checked_before_the_tlog_is_created(tmp_path, args, needle):
    tlog = tmp_path / "x.tlog"
    with pytest.raises(OptionError) as e:
        parse(build_parser(), ["--px4", "--tlog", str(tlog), *args])
    assert needle in str(e.value) and "\n" not in str(e.value)
    assert not tlog.exists()


def test_px4_plan_of_an_instance():
    plan = parse(build_parser(), ["--px4", "--instance", "3"]).plan
    assert (plan.host, plan.port, plan.options.port, plan.options.sysid) == ("127.0.0.1", 4563, 14563, 4)
    assert plan.params.airframe.frame == "x" and plan.params.integration.dt_s == px4.profile.DT_S
    plan = parse(build_parser(), ["--px4", "--instance", "3", "--px4-port", "0", "--listen", "udp:127.0.0.1:0"]).plan
    assert (plan.port, plan.options.port) == (0, 0)


def test_px4_pace_is_realtime_else_px4_sim_speed_factor_else_real_time(monkeypatch):
    monkeypatch.delenv("PX4_SIM_SPEED_FACTOR", raising=False)
    assert parse(build_parser(), ["--px4"]).plan.speed == 1.0
    monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", "12.5")
    assert parse(build_parser(), ["--px4"]).plan.speed == 12.5
    assert parse(build_parser(), ["--px4", "--realtime", "3"]).plan.speed == 3.0
    for bad in ("0", "fast", "nan", "1001"):
        monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", bad)
        with pytest.raises(OptionError, match=f"PX4_SIM_SPEED_FACTOR {bad!r}"):
            parse(build_parser(), ["--px4"])


@pytest.mark.parametrize("args,message", [
    (["--px4-port", "5000"], "--px4-port is an option of the px4 profile: give --px4 too"),
    (["--ardupilot", "--px4-wait-ms", "10"], "--px4-wait-ms is an option of the px4 profile: give --px4 too"),
    (["--px4", "--ardupilot-frame", "x"], "--ardupilot-frame is an option of the ardupilot profile: give --ardupilot too"),
])
def test_a_profile_option_without_its_profile_is_a_usage_error(args, message):
    with pytest.raises(OptionError, match=f"^{message}$"):
        parse(build_parser(), args)


def test_a_profiles_options_keep_their_defaults_when_not_given():
    opts = parse(build_parser(), ["--px4"])
    assert opts.args.px4_host == "127.0.0.1" and opts.args.sensor_seed == 0


def test_the_udp_profile_streams_to_14550_plus_the_instance_unless_told():
    assert parse(build_parser(), []).gcs_stream == ("127.0.0.1", 14550)
    assert parse(build_parser(), ["--instance", "3"]).gcs_stream == ("127.0.0.1", 14553)
    # from instance 10 on, 14550 + N is instance N - 10's own lock-step port: they stream to 14550
    assert parse(build_parser(), ["--instance", "9"]).gcs_stream == ("127.0.0.1", 14559)
    for n in (10, 12, 99):
        stream = parse(build_parser(), ["--instance", str(n)]).gcs_stream
        assert stream == ("127.0.0.1", 14550)
        assert stream[1] != parse(build_parser(), ["--instance", str(n - 10)]).port
    assert parse(build_parser(), ["--gcs-stream", "udp:10.0.0.2:14551"]).gcs_stream == ("10.0.0.2", 14551)
    assert parse(build_parser(), ["--no-gcs-stream"]).gcs_stream is None
    with pytest.raises(OptionError, match="expected udp:HOST:PORT"):
        parse(build_parser(), ["--gcs-stream", "tcp:1.2.3.4:5"])
    with pytest.raises(OptionError, match="^--no-gcs-stream is an option of the udp profile: not with --px4$"):
        parse(build_parser(), ["--px4", "--no-gcs-stream"])
