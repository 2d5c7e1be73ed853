"""The live view in a real headless Chromium (tests/support/chromium.py), against real SITLs with
Zenoh on free loopback ports: the vehicle list shows what Zenoh published and follows the steps,
a malformed sample is counted and breaks nothing, a scenario's reference and the vehicle are
drawn in the 3D view (its screenshot against its background), two SITLs are two vehicles, and a
stopped one is marked stale. Skipped, saying why, without a chromium on PATH."""
import io
import json
import math
import select
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh
from PIL import Image
from pymavlink.dialects.v20 import common as mavlink2

from support.chromium import BROWSER, SKIP_REASON, Chromium
from support.processes import ROOT, free_tcp_port, stop_process
from support.sitl import Client

pytestmark = pytest.mark.skipif(BROWSER is None, reason=SKIP_REASON)

START_TIMEOUT_S = 20.0
HOVER = [2.1397651 / 16.8] * 4
BACKGROUND = np.array([0x0f, 0x17, 0x2a])
"""The 3D view's background colour (static/scene.js)."""
FAULT_START = np.array([0xef, 0x44, 0x44])
"""A fault start's mark colour (static/app.js)."""
FAULT_END = np.array([0x22, 0xc5, 0x5e])
"""A fault end's or clearing's mark colour (static/app.js)."""
OUT = Path(ROOT) / "out" / "test_view"
ROWS = "[...document.querySelectorAll('#vehicles tbody tr')]"
NORMAL_PRIORITY = {"sitl": ["--zenoh-priority", "normal"], "view": ["--priority", "normal"]}
"""The SITL's publisher and the view at normal priority: these tests are about what the page shows,
and must not wait on a busy machine's spare CPU time (the default, idle, gets next to none while
the suite's other workers keep the cores busy)."""


def _started(cmd: list[str], marker: str) -> tuple[subprocess.Popen, str]:
    """A process of ours and the first line it prints (it must contain marker)."""
    proc = subprocess.Popen([sys.executable, *cmd], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    line = proc.stdout.readline() if select.select([proc.stdout], [], [], START_TIMEOUT_S)[0] else ""
    if marker not in line:
        stop_process(proc)
        pytest.fail(f"{cmd} printed {line!r}")
    return proc, line


class Sitl:
    """A lock-step SITL with Zenoh on, driven by a pymavlink Client."""

    def __init__(self, *options: str):
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.proc, line = _started(["-m", "sitl", "--listen", "udp:127.0.0.1:0", "--zenoh-listen", self.endpoint,
                                    *NORMAL_PRIORITY["sitl"], *options], "listening on udp:")
        self.address = line.split("listening on ")[1].split()[0]
        self.client = Client(("127.0.0.1", int(self.address.rsplit(":", 1)[1])))
        self.t_us = self.client.reset()[3].time_usec

    def step(self, frames: int) -> None:
        for _ in range(frames):
            self.t_us = self.client.step(self.t_us, HOVER)[3].time_usec

    def stop(self) -> None:
        self.client.close()
        stop_process(self.proc)
        self.proc.stdout.close()


@pytest.fixture(scope="module")
def rig():
    """SITL 1, a Zenoh session of the test connected to it (recording every state sample by t_us),
    the view connected to it, and Chromium on the view's page."""
    sitl = Sitl("--param", "INIT_Z=1", *(f"--param=INIT_W{i}=620.61" for i in range(1, 5)))
    conf = zenoh.Config()
    conf.insert_json5("connect/endpoints", json.dumps([sitl.endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    published: dict[int, dict] = {}
    lock = threading.Lock()

    def record(sample):
        data = json.loads(sample.payload.to_string())
        with lock:
            published[data["t_us"]] = data
    subscriber = session.declare_subscriber("quadsitl/1/state", record)
    view, line = _started(["-m", "sitl.view", "--port", "0", "--zenoh-connect", sitl.endpoint, "--zenoh-listen",
                           "tcp/127.0.0.1:0", *NORMAL_PRIORITY["view"]], "serving http://")  # not the default meeting point: only our SITL
    browser = Chromium(line.split("serving ")[1].strip())
    try:
        yield {"sitl": sitl, "session": session, "published": published, "lock": lock, "browser": browser,
               "url": line.split("serving ")[1].strip()}
    finally:
        browser.close()
        stop_process(view)
        view.stdout.close()
        subscriber.undeclare()
        session.close()
        sitl.stop()


def _row(browser: Chromium, vehicle: str) -> dict | None:
    """The vehicle list's row of a vehicle: its cells by class, its data-t-us, its class."""
    return browser.evaluate(
        f"(() => {{ const tr = {ROWS}.find(r => r.dataset.vehicle === '{vehicle}'); if (!tr) return null;"
        " const cells = {}; for (const td of tr.children) if (td.className) cells[td.className] = td.textContent;"
        " return {t_us: Number(tr.dataset.tUs), stale: tr.classList.contains('stale'), cells}; })()")


def _shows(row: dict, state: dict) -> None:
    """The row shows that state sample, as the page rounds it."""
    assert row["cells"]["t"] == f"{state['t_s']:.3f}"
    for i, axis in enumerate("xyz"):
        assert float(row["cells"][axis]) == pytest.approx(state["pos_enu_m"][i], abs=5e-4)
    for i, angle in enumerate(("roll", "pitch", "yaw")):
        assert float(row["cells"][angle]) == pytest.approx(math.degrees(state["euler_rad_enu"][i]), abs=0.05)


def test_the_list_shows_the_vehicle_and_follows_its_steps(rig):
    sitl, browser = rig["sitl"], rig["browser"]
    sitl.step(50)
    first = browser.wait_for(f"(() => {{ const r = {ROWS}[0]; return r && Number(r.dataset.tUs) === {sitl.t_us}"
                             " && r.dataset.vehicle; })()")
    assert first == "1"
    before = _row(browser, "1")
    sitl.client.param_set("INIT_VX", 0.5)   # from the next reset: a vehicle that moves east
    sitl.client.wait("PARAM_VALUE")
    try:
        sitl.t_us = sitl.client.reset()[3].time_usec
        sitl.step(120)
    finally:   # the module's other tests fly the rig's vehicle as it started, whichever runs after this one
        sitl.client.param_set("INIT_VX", 0.0)
        sitl.client.wait("PARAM_VALUE", pred=lambda m: m.param_value == 0.0)
    browser.wait_for(f"{ROWS}[0].dataset.tUs === '{sitl.t_us}'")
    after = _row(browser, "1")
    assert after["t_us"] == sitl.t_us and after["cells"]["x"] != before["cells"]["x"]
    with rig["lock"]:
        state = rig["published"][after["t_us"]]
    _shows(after, state)
    assert browser.evaluate("window.quadsitlView.vehicles.get('1').latest.state") == state   # every digit
    assert not after["stale"] and after["cells"]["status"] == "live"


def test_a_malformed_sample_is_counted_and_breaks_nothing(rig):
    sitl, browser, session = rig["sitl"], rig["browser"], rig["session"]
    for payload in (b"{not json", b'{"schema_version":2,"vehicle_id":"1","t_us":0}',
                    b'{"schema_version":1,"vehicle_id":"1","t_us":5,"t_s":0,"pos_enu_m":[1,2]}'):
        session.put("quadsitl/1/state", payload)
    browser.wait_for("window.quadsitlView.malformed === 3")
    assert browser.evaluate("document.getElementById('malformed').textContent") == "malformed samples: 3"
    sitl.step(20)
    browser.wait_for(f"{ROWS}[0].dataset.tUs === '{sitl.t_us}'")
    with rig["lock"]:
        _shows(_row(browser, "1"), rig["published"][sitl.t_us])


def test_the_3d_view_draws_the_vehicle_and_the_reference(rig):
    sitl, browser = rig["sitl"], rig["browser"]
    sitl.client.command(mavlink2.MAV_CMD_USER_4, target=0)   # MAV_CMD_RELEASE: the scenario drives now
    sitl.client.wait("COMMAND_ACK", pred=lambda m: m.command == mavlink2.MAV_CMD_USER_4)
    flight = subprocess.run([sys.executable, "-m", "gcs_scripts", "circle", "--connect", sitl.address, "--frames",
                             "400", "--zenoh", "--zenoh-endpoint", sitl.endpoint, "--out", str(OUT)],
                            cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert flight.returncode == 0, flight.stderr
    assert browser.wait_for("(window.quadsitlView.vehicles.get('1').reference || {}).scenario") == "circle"
    browser.wait_for("window.quadsitlView.vehicles.get('1').latest.state.t_us === 4000000")
    box = browser.evaluate("(() => { const r = document.getElementById('scene').getBoundingClientRect();"
                           " return {x: r.x, y: r.y, width: r.width, height: r.height}; })()")
    where = browser.evaluate("(() => { const v = window.quadsitlView;"
                             " return v.scene.project(v.vehicles.get('1').latest.state.pos_enu_m); })()")
    image = np.asarray(Image.open(io.BytesIO(browser.screenshot(box))).convert("RGB"), dtype=int)
    Image.fromarray(image.astype(np.uint8)).save(OUT / "view_scene.png")   # to look at
    differs = np.abs(image - BACKGROUND).max(axis=2) > 40
    assert differs.mean() > 0.005, differs.mean()   # the grid, axes, trail, reference, vehicle
    x, y = (round(c) for c in where)
    assert 8 <= x < image.shape[1] - 8 and 8 <= y < image.shape[0] - 8, where
    assert differs[y - 8:y + 9, x - 8:x + 9].sum() >= 10   # the vehicle where the page says it is
    sitl.t_us = sitl.client.reset()[3].time_usec   # our client drives again


def test_a_fault_is_marked_on_the_flight(rig):
    """MAV_CMD_INJECT_FAILURE stops motor 2 at 0.3 s and clears it at 0.6 s: two marks, named, at
    their sim times, the start drawn in red on the trail where the page projects it, and seen where
    the clearing's mark (hollow, green) falls on it: the vehicle hardly moved in 0.3 s."""
    sitl, browser = rig["sitl"], rig["browser"]
    sitl.t_us = sitl.client.reset()[3].time_usec
    for unit_type in (None, mavlink2.FAILURE_TYPE_OFF, mavlink2.FAILURE_TYPE_OK):
        if unit_type is not None:
            sitl.client.command(mavlink2.MAV_CMD_INJECT_FAILURE, mavlink2.FAILURE_UNIT_SYSTEM_MOTOR, unit_type, 2)
            assert sitl.client.wait("COMMAND_ACK").result == mavlink2.MAV_RESULT_ACCEPTED
        sitl.step(30)
        # The page has the frames up to now before the next event: Zenoh may deliver an event (its
        # own key and priority) before frames published earlier, and the view takes a mark that
        # comes before the reset's first frame for the flight before the reset.
        browser.wait_for(f"window.quadsitlView.vehicles.get('1')?.latest.state?.t_us === {sitl.t_us}")
    marks = browser.wait_for("(() => { const m = window.quadsitlView.vehicles.get('1').marks;"
                             " return m.length === 2 && document.querySelectorAll('#marks li').length >= 2 && m; })()")
    assert [(m["t"], m["kind"], m["phase"], m["text"]) for m in marks] == [
        (0.3, "fault", "start", "fault start: motor 2 off"), (0.6, "fault", "cleared", "fault cleared: motor 2")]
    listed = browser.evaluate("[...document.querySelectorAll('#marks li')].map(li => li.textContent)")
    assert listed[:2] == ["0.60 s · vehicle 1 · fault cleared: motor 2", "0.30 s · vehicle 1 · fault start: motor 2 off"]
    browser.evaluate("document.getElementById('follow').value = '1'; window.quadsitlView.scene.draw("
                     "window.quadsitlView.vehicles, '1')")
    start, cleared = browser.evaluate("(() => { const v = window.quadsitlView, s = v.scene;"
                                      " return v.vehicles.get('1').marks.map(m => s.project(m.pos)); })()")
    box = browser.evaluate("(() => { const r = document.getElementById('scene').getBoundingClientRect();"
                           " return {x: r.x, y: r.y, width: r.width, height: r.height}; })()")
    image = np.asarray(Image.open(io.BytesIO(browser.screenshot(box))).convert("RGB"), dtype=int)
    OUT.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image.astype(np.uint8)).save(OUT / "view_marks.png")   # to look at
    x, y = (round(c * image.shape[1] / box["width"]) for c in start)
    red = (np.abs(image[y - 3:y + 4, x - 3:x + 4] - FAULT_START).max(axis=2) < 40).sum()
    assert red >= 10, (start, red)   # the start's diamond where the page puts it, seen through the clearing's
    x, y = (round(c * image.shape[1] / box["width"]) for c in cleared)
    green = (np.abs(image[y - 8:y + 9, x - 8:x + 9] - FAULT_END).max(axis=2) < 40).sum()
    assert green >= 10, (cleared, green)   # the clearing's outline around its point
    sitl.t_us = sitl.client.reset()[3].time_usec


def test_two_sitls_are_two_vehicles_and_a_stopped_one_is_stale(rig):
    browser = rig["browser"]
    second = Sitl("--vehicle-id", "2", "--zenoh-connect", rig["sitl"].endpoint)
    try:
        second.step(30)
        browser.wait_for(f"(() => {{ const r = {ROWS}; return r.length === 2 && r[1].dataset.tUs === "
                         f"'{second.t_us}'; }})()", timeout_s=8)
        assert [r["t_us"] for r in (_row(browser, "1"), _row(browser, "2"))] == [rig["sitl"].t_us, second.t_us]
    finally:
        second.stop()
    rig["sitl"].step(10)
    browser.wait_for(f"{ROWS}[1].classList.contains('stale')", timeout_s=6)
    assert _row(browser, "2")["cells"]["status"].startswith("stale")
    assert not _row(browser, "1")["stale"]


@pytest.mark.parametrize("width, height", [(1280, 800), (1024, 768)])
def test_the_layout_fits_small_screens_with_every_column_and_chart(rig, width, height):
    rig["sitl"].step(5)
    small = Chromium(rig["url"], width, height)
    try:
        small.wait_for(f"{ROWS}.length >= 1 && document.querySelectorAll('#charts canvas').length > 0")
        fits = small.evaluate(
            "(() => { const W = document.documentElement.clientWidth;"
            " const parts = [...document.querySelectorAll('#vehicles th, #charts canvas, #scene')];"
            " const out = parts.filter(e => { const r = e.getBoundingClientRect();"
            "   return r.width < 1 || r.height < 1 || r.left < 0 || r.right > W + 0.5; });"
            " return {W, scroll: document.documentElement.scrollWidth,"
            " columns: document.querySelectorAll('#vehicles th').length,"
            " charts: document.querySelectorAll('#charts canvas').length,"
            "   out: out.map(e => e.textContent || e.id || e.title)}; })()")
        OUT.mkdir(parents=True, exist_ok=True)
        (OUT / f"layout_{width}x{height}.png").write_bytes(small.screenshot())
    finally:
        small.close()
    assert fits["scroll"] <= fits["W"] and fits["out"] == [] and fits["columns"] == 10 and fits["charts"] == 5, fits
