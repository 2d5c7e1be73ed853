"""Zenoh options of the SITL and the watch tool: defaults, precedence, and clean one-line errors."""
import argparse
import json

import pytest

from support.processes import free_tcp_port
from sitl import telemetry
from sitl.zenoh_session import LOCAL_ENDPOINT, TX_QUEUE_BATCHES, VIEW_ENDPOINT, deepen_tx_queue, open_session, session_config


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    telemetry.add_arguments(parser)
    return parser.parse_args(argv)


def setting(config, key):
    return json.loads(config.get_json(key))


def test_defaults_keep_everything_on_loopback():
    sitl = session_config(parse(), serves=True)
    assert setting(sitl, "mode") == "peer"
    assert setting(sitl, "listen/endpoints") == [LOCAL_ENDPOINT]
    assert setting(sitl, "connect/endpoints") == []
    assert setting(sitl, "scouting/multicast/enabled") is False
    watcher = session_config(parse(), serves=False)
    assert setting(watcher, "listen/endpoints") == []
    assert setting(watcher, "connect/endpoints") == [LOCAL_ENDPOINT]
    client = session_config(parse("--zenoh-mode", "client"), serves=True)
    assert setting(client, "mode") == "client"
    assert setting(client, "connect/endpoints") == [LOCAL_ENDPOINT]


@pytest.mark.parametrize("argv, instance, listen, connect", [
    ([], 0, [LOCAL_ENDPOINT], [VIEW_ENDPOINT]),
    ([], 2, ["tcp/127.0.0.1:7449"], [LOCAL_ENDPOINT, VIEW_ENDPOINT]),
    (["--zenoh-connect", "tcp/10.0.0.1:7447"], 2, ["tcp/127.0.0.1:7449"], ["tcp/10.0.0.1:7447"]),
    (["--zenoh-mode", "peer"], 2, ["tcp/127.0.0.1:7449"], []),
    (["--zenoh-listen", "tcp/127.0.0.1:7600"], 0, ["tcp/127.0.0.1:7600"], []),
    (["--zenoh-listen", "tcp/127.0.0.1:7600"], 2, ["tcp/127.0.0.1:7600"], []),
    (["--zenoh-mode", "client"], 2, [], [LOCAL_ENDPOINT]),
])
def test_an_instance_moves_the_default_endpoints_and_meets_a_view(argv, instance, listen, connect):
    config = session_config(telemetry.instance_session(parse(*argv), instance), serves=True)
    assert (setting(config, "listen/endpoints"), setting(config, "connect/endpoints")) == (listen, connect)


def test_repeated_endpoints_and_config_file_precedence(tmp_path):
    conf = tmp_path / "zenoh.json5"
    conf.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:7600"] }, scouting: { multicast: { enabled: true } },'
                    ' connect: { endpoints: ["tcp/127.0.0.1:7601"] } }')
    from_file = session_config(parse("--zenoh-config", str(conf)), serves=True)
    assert setting(from_file, "listen/endpoints") == ["tcp/127.0.0.1:7600"]
    assert setting(from_file, "connect/endpoints") == ["tcp/127.0.0.1:7601"]
    assert setting(from_file, "scouting/multicast/enabled") is True
    overridden = session_config(parse("--zenoh-config", str(conf), "--zenoh-listen", "tcp/127.0.0.1:7602",
                                      "--zenoh-listen", "tcp/127.0.0.1:7603"), serves=True)
    assert setting(overridden, "listen/endpoints") == ["tcp/127.0.0.1:7602", "tcp/127.0.0.1:7603"]
    assert setting(overridden, "connect/endpoints") == ["tcp/127.0.0.1:7601"]


def test_the_publisher_queue_is_deepened_unless_the_file_sets_it(tmp_path):
    config = session_config(parse(), serves=True)
    deepen_tx_queue(config)
    assert setting(config, "transport/link/tx/queue/size/data") == TX_QUEUE_BATCHES
    conf = tmp_path / "zenoh.json5"
    conf.write_text("{ transport: { link: { tx: { queue: { size: { data: 4 } } } } } }")
    config = session_config(parse("--zenoh-config", str(conf)), serves=True)
    deepen_tx_queue(config)
    assert setting(config, "transport/link/tx/queue/size/data") == 4


def test_no_zenoh_is_the_null_telemetry():
    assert isinstance(telemetry.from_args(parse("--no-zenoh", "--zenoh-listen", "garbage"), 1),
                      telemetry.NullTelemetry)


def test_opens_a_session_named_by_vehicle_id():
    tel = telemetry.from_args(parse("--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}",
                                    "--zenoh-prefix", "fleet/a", "--vehicle-id", "alpha"), 7)
    try:
        assert tel.keys["state"] == "fleet/a/alpha/state"
    finally:
        tel.close()
    tel = telemetry.from_args(parse("--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"), 7)
    try:
        assert tel.keys["params"] == "quadsitl/7/params"
    finally:
        tel.close()


def _bad_options(tmp_path):
    port = free_tcp_port()
    missing = tmp_path / "missing.json5"
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: ")
    unknown = tmp_path / "unknown.json5"
    unknown.write_text("{ modee: 'peer' }")
    return [
        (["--zenoh-listen", "garbage"], "garbage"),
        (["--zenoh-connect", "tcp/127.0.0.1"], "tcp/127.0.0.1"),
        (["--zenoh-listen", "foo/127.0.0.1:7447"], "foo"),
        (["--zenoh-listen", "tcp/127.0.0.1:99999"], "99999"),
        (["--zenoh-mode", "client", "--zenoh-connect", f"tcp/127.0.0.1:{port}"], "connect"),
        (["--zenoh-config", str(missing)], "missing.json5"),
        (["--zenoh-config", str(broken)], "broken.json5"),
        (["--zenoh-config", str(unknown)], "modee"),
        (["--zenoh-prefix", "a/*"], "--zenoh-prefix"),
        (["--zenoh-prefix", "a//b"], "--zenoh-prefix"),
        (["--vehicle-id", "a/b"], "vehicle id"),
        (["--vehicle-id", ""], "vehicle id"),
        (["--zenoh-every", "0"], "--zenoh-every"),
    ]


def test_bad_options_are_one_line_value_errors(tmp_path):
    for argv, named in _bad_options(tmp_path):
        with pytest.raises(ValueError) as err:
            telemetry.from_args(parse(*argv), 1).close()
        message = str(err.value)
        assert named in message and "\n" not in message and ".rs:" not in message, (argv, message)


def test_listen_port_in_use_is_a_value_error():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    first = telemetry.from_args(parse("--zenoh-listen", endpoint), 1)
    try:
        with pytest.raises(ValueError, match="in use"):
            telemetry.from_args(parse("--zenoh-listen", endpoint), 2)
    finally:
        first.close()


def test_open_session_names_the_endpoints():
    with pytest.raises(ValueError, match=r"cannot open the Zenoh session \(mode peer, listen \['foo/bar'\]"):
        open_session(session_config(parse("--zenoh-listen", "foo/bar"), serves=True))
