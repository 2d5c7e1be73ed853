"""python -m sitl.view's bad input: a port in use and a bad Zenoh endpoint are one line on stderr
and exit status 2; the page's assets are served from the package, and the event stream speaks."""
import json
import socket
import subprocess
import sys
import urllib.request

import pytest

from support.processes import ROOT, free_tcp_port, stop_process

TIMEOUT_S = 20.0


def _view(*options: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sitl.view", *options], cwd=ROOT, capture_output=True, text=True,
                          timeout=TIMEOUT_S)


def test_a_port_in_use_is_one_line_and_exit_2():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = _view("--port", str(port), "--zenoh-connect", f"tcp/127.0.0.1:{free_tcp_port()}")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and f"cannot serve on 127.0.0.1:{port}" in done.stderr, done.stderr
    assert "--port" in done.stderr


@pytest.mark.parametrize("endpoint", ["tcp/127.0.0.1", "garbage/1.2.3.4:5"])
def test_a_bad_zenoh_endpoint_is_one_line_and_exit_2(endpoint):
    done = _view("--port", "0", "--zenoh-connect", endpoint)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and endpoint.split("/")[0] in done.stderr, done.stderr


@pytest.mark.parametrize("option", [["--port", "70000"], ["--rate-hz", "0"], ["--rate-hz", "nan"]])
def test_bad_numbers_are_usage_errors(option):
    done = _view(*option)
    assert done.returncode == 2 and option[0] in done.stderr.splitlines()[-1]


def test_it_serves_its_assets_and_events_without_any_vehicle():
    # normal priority: an idle view gets next to no CPU on a busy machine, and missed its 5 s to exit
    proc = subprocess.Popen([sys.executable, "-m", "sitl.view", "--port", "0", "--zenoh-connect",
                             f"tcp/127.0.0.1:{free_tcp_port()}", "--zenoh-listen", "tcp/127.0.0.1:0",
                             "--priority", "normal"], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().split("serving ")[1].strip()
        with urllib.request.urlopen(url, timeout=5) as page:
            assert b"/static/app.js" in page.read()
        for name in ("app.js", "scene.js", "charts.js", "style.css"):
            with urllib.request.urlopen(f"{url}static/{name}", timeout=5) as asset:
                assert asset.status == 200 and asset.read()
        with urllib.request.urlopen(f"{url}events", timeout=5) as events:
            assert events.headers["Content-Type"] == "text/event-stream"
            first = events.readline()
        assert json.loads(first.removeprefix(b"data: ")) == {"vehicles": {}, "stale_s": 2.0, "malformed": 0, "refused": 0,
                                                            "malformed_last": ""}
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(f"{url}static/../__main__.py", timeout=5)
    finally:
        stop_process(proc)
        proc.stdout.close()
    assert proc.returncode == 0
