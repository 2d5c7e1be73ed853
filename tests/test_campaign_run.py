"""Campaigns flown: the same table whatever the workers, the chunks or an interruption, and each
row the metrics of that flight flown alone on the single-vehicle path.

The clusters here are LocalClusters of threads (processes are not the point; they start fast);
tests/test_campaign_cluster.py runs a real scheduler and worker processes."""
import math
import textwrap

import numpy as np
import pyarrow.parquet as pq
import pytest

from gcs_scripts import metrics
from gcs_scripts.openloop import schedule
from gcs_scripts.campaign import flights, grid, runner, store
from gcs_scripts.campaign.spec import load_spec
from gcs_scripts.control import flying, loader, missions, results

OPEN = """
[scenario]
name = "line"
frames = 120
[params]
WIND_ENABLE = 1
WIND_SIGMA = 0.2
[[axis]]
name = "SIM_MASS"
values = [0.468, 0.49]
[[axis]]
name = "WIND_GUST_X"
values = [0.0, 0.5]
[seeds]
per_cell = 5
entropy = 3
"""

CLOSED = """
[scenario]
name = "takeoff"
loop = "closed"
frames = 150
[params]
WIND_ENABLE = 1
[[axis]]
name = "SIM_MASS"
values = [0.468, 0.52]
[seeds]
per_cell = 3
"""


@pytest.fixture(scope="module")
def clients():
    """{1: a client of one worker thread, 2: of two}."""
    from dask.distributed import Client, LocalCluster
    made = {n: Client(LocalCluster(n_workers=n, threads_per_worker=1, processes=False, dashboard_address=":0"))
            for n in (1, 2)}
    yield made
    for c in made.values():
        cluster = c.cluster
        c.close()
        cluster.close()


def _spec(tmp_path, text: str):
    path = tmp_path / "spec.toml"
    path.write_text(textwrap.dedent(text))
    return load_spec(path)


def _table_bytes(out) -> bytes:
    return (out / store.TABLE).read_bytes()


def test_the_table_is_the_same_bits_whatever_the_workers_and_chunks(tmp_path, clients):
    spec = _spec(tmp_path, OPEN)
    for n, chunk in ((1, 20), (2, 3), (2, 7)):
        out = tmp_path / f"w{n}c{chunk}"
        outcome = runner.run(spec, out, clients[n], chunk, progress=False)
        assert outcome.flown == spec.n_flights == 20
        assert len(store.done_ranges(out)) == math.ceil(20 / chunk)
        store.assemble(out, spec, csv=True)
    first = _table_bytes(tmp_path / "w1c20")
    assert _table_bytes(tmp_path / "w2c3") == first and _table_bytes(tmp_path / "w2c7") == first
    assert (tmp_path / "w2c3" / store.CSV).read_bytes() == (tmp_path / "w1c20" / store.CSV).read_bytes()
    table = pq.read_table(tmp_path / "w1c20" / store.TABLE)
    assert table.column("flight").to_pylist() == list(range(20))
    assert table.column("SIM_MASS").to_pylist() == [0.468] * 10 + [0.49] * 10
    assert len(set(table.column("seed").to_pylist())) == 20


def test_an_interrupted_campaign_resumes_with_only_the_missing_chunks(tmp_path, clients):
    spec = _spec(tmp_path, OPEN)
    whole = tmp_path / "whole"
    runner.run(spec, whole, clients[2], 4, progress=False)
    store.assemble(whole, spec, csv=False)

    out, landed = tmp_path / "cut", []

    def stop_after_two(lo, hi):
        landed.append((lo, hi))
        if len(landed) == 2:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        runner.run(spec, out, clients[2], 4, progress=False, on_chunk=stop_after_two)
    assert store.done_ranges(out) == sorted(landed)
    assert not [p for p in (out / "chunks").iterdir() if not store.CHUNK_NAME.match(p.name)]  # nothing half-written
    again = runner.run(spec, out, clients[1], 3, progress=False)   # another chunk size, another worker count
    assert again.flown == spec.n_flights - 8
    assert runner.run(spec, out, clients[1], 3, progress=False).flown == 0
    store.assemble(out, spec, csv=False)
    assert _table_bytes(out) == _table_bytes(whole)


def test_a_folder_of_another_campaign_is_refused(tmp_path, clients):
    out = tmp_path / "out"
    runner.run(_spec(tmp_path, OPEN), out, clients[1], 20, progress=False)
    other = _spec(tmp_path, OPEN.replace("entropy = 3", "entropy = 4"))
    with pytest.raises(ValueError, match="holds another campaign's results"):
        runner.run(other, out, clients[1], 20, progress=False)


def test_open_loop_rows_are_the_flights_flown_alone(tmp_path, clients):
    spec = _spec(tmp_path, OPEN)
    out = tmp_path / "out"
    runner.run(spec, out, clients[2], 6, progress=False)
    table = store.assemble(out, spec, csv=False).to_pylist()
    plan = flights.setup(spec).plan
    for row in (table[1], table[13], table[19]):
        truth = grid.cell_params(spec, plan.params, row["cell"]).replace("wind", seed=row["seed"])
        h = schedule.fly_schedule_offline(type(plan)(plan.name, truth, plan.controls, plan.reference_enu_m))  # one vehicle
        e = metrics.tracking_metrics(h.pos_enu_m, plan.reference_enu_m)
        assert (row["rms_m"], row["max_m"], row["final_m"]) == (e["rms_m"], e["max_m"], e["final_m"])
        assert row["min_alt_m"] == h.pos_enu_m[:, 2].min()
        tilt = np.degrees(np.arccos(np.cos(h.euler_rad[:, 0]) * np.cos(h.euler_rad[:, 1]))).max()
        assert row["peak_tilt_deg"] == pytest.approx(tilt, rel=1e-9, abs=1e-9)
        d, dt = truth.airframe.drag_coeff_d, truth.integration.dt_s
        assert row["energy_j"] == pytest.approx(dt * np.sum(d * h.rotor_radps[:-1] ** 3), rel=1e-12)
        assert row["crashed"] == (h.pos_enu_m[:, 2].min() < -spec.crash_depth_m) and row["error"] == ""
    heavy = np.array([r["SIM_MASS"] > 0.468 for r in table])
    low = np.array([r["min_alt_m"] for r in table])
    drop_m = 0.5 * (0.49 - 0.468) * 9.81 / 0.49 * 1.2 ** 2   # the commands hold 0.468 kg: the extra weight sinks it
    assert np.mean(low[~heavy]) - np.mean(low[heavy]) == pytest.approx(drop_m, rel=0.3)


def test_closed_loop_rows_are_the_flights_flown_alone(tmp_path, clients):
    spec = _spec(tmp_path, CLOSED)
    out = tmp_path / "out"
    runner.run(spec, out, clients[2], 2, progress=False)
    table = store.assemble(out, spec, csv=False).to_pylist()
    s = flights.setup(spec)
    for row in (table[0], table[4]):
        truth = grid.cell_params(spec, s.base, row["cell"]).replace("wind", seed=row["seed"])
        mission = missions.Mission(s.mission.name, truth, s.mission.reference, s.mission.n_frames,
                                   s.mission.motors_off_frame)
        controller = loader.controller_class(loader.DEFAULT)(s.believed)
        flown = flying.fly_mission_offline(mission, controller, wire_state=True)        # one vehicle, floats
        m = results.flight_metrics(mission, flown)
        assert (row["rms_m"], row["max_m"], row["final_m"]) == (m["rms_m"], m["max_m"], m["final_m"])
        assert row["peak_tilt_deg"] == pytest.approx(m["max_tilt_deg"], rel=1e-12)
        assert row["min_alt_m"] == flown.pos_enu_m[:, 2].min() and not row["crashed"]
    assert table[4]["max_m"] > table[0]["max_m"]   # the controller believes 0.468 kg


def test_the_missing_chunks_are_exactly_the_flights_no_chunk_file_covers():
    assert store.missing_chunks(10, [], 4) == [(0, 4), (4, 8), (8, 10)]
    assert store.missing_chunks(10, [(0, 3), (5, 6)], 4) == [(3, 5), (6, 10)]
    assert store.missing_chunks(10, [(0, 4), (4, 10)], 3) == []
