"""Bench: campaigns on Dask against the batch core called directly, one worker against two, and a
real scheduler with two worker processes on loopback, side by side in one run.

1. Overhead: the same open-loop flights (the line in the paper's wind, 2 cells x 1,000 seeds, chunks
   of 1,000) flown by montecarlo.run (the batch core, this process) and by a campaign on a
   LocalCluster of one worker process (tasks, results back, a Parquet file per chunk, the table).
   Alternating rounds, the best of each. Target: <= 10 %.
2. Scaling: the same campaign (4 cells x 1,000 seeds) on one worker and on two. Target: >= 1.8x
   flights/s on two free cores; printed with the load average, since the cores may be shared.
3. A real cluster in miniature: `dask scheduler` and two `dask worker` processes on loopback; its
   table must be the LocalCluster's, bit for bit.
4. Flights per second per core, open and closed loop (the reference controller), from one worker;
   what a million closed-loop flights cost on N cores. Per core is per CPU-second of the workers
   (and of this process), which a shared machine does not distort as it does wall time.

Printed, not asserted: the machine may be shared.   Run: .venv/bin/python bench/campaign.py [ROUNDS]
"""
import os
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from gcs_scripts import montecarlo
from gcs_scripts.campaign import flights, grid, loopback, runner, store
from gcs_scripts.campaign.spec import load_spec

SPEC = """
[scenario]
name = "{scenario}"
loop = "{loop}"
[params]
WIND_ENABLE = 1
[[axis]]
name = "WIND_GUST_X"
values = {gusts}
[seeds]
per_cell = 1000
"""


def spec_file(folder: Path, name: str, scenario="line", loop="open", gusts=(0.18, 0.54)):
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(SPEC.format(scenario=scenario, loop=loop, gusts=list(gusts))))
    return load_spec(path)


def campaign_s(spec, client, folder: Path, chunk=1000) -> tuple[float, float]:
    """(wall time, CPU time of the workers and of this process) of one whole campaign into a fresh
    folder (flying, results back, chunk files, the table), s."""
    out = Path(tempfile.mkdtemp(dir=folder))
    cpu0 = sum(client.run(time.process_time).values()) + time.process_time()
    t0 = time.perf_counter()
    runner.run(spec, out, client, chunk, progress=False)
    store.assemble(out, spec, csv=False)
    wall = time.perf_counter() - t0
    return wall, sum(client.run(time.process_time).values()) + time.process_time() - cpu0


def direct_s(spec) -> tuple[float, float]:
    """(wall, CPU) time of the same flights through montecarlo.run, a batch per cell, in this process."""
    s = flights.setup(spec)
    t0, cpu0 = time.perf_counter(), time.process_time()
    for cell in range(spec.n_cells):
        plan = s.plan
        truth = grid.cell_params(spec, plan.params, cell)
        seeds = grid.flight_seeds(spec, np.arange(cell * spec.per_cell, (cell + 1) * spec.per_cell))
        montecarlo.run(type(plan)(plan.name, truth, plan.controls, plan.reference_enu_m), seeds)
    return time.perf_counter() - t0, time.process_time() - cpu0


def local(n: int):
    return runner.connect(None, n)


def close(client):
    cluster = client.cluster
    client.close()
    cluster.close()


def warm(client, spec):
    """Every worker imports and builds the spec's plan once (a cost a long campaign pays once)."""
    client.run(flights.setup, spec)


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    print(f"cores: {os.cpu_count()}; load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        two = spec_file(folder, "two-cells")
        four = spec_file(folder, "four-cells", gusts=(0.0, 0.18, 0.36, 0.54))
        flights.setup(two)
        one_worker = local(1)
        warm(one_worker, two), warm(one_worker, four)
        direct, dask1 = [], []
        for _ in range(rounds):
            direct.append(direct_s(two))
            dask1.append(campaign_s(two, one_worker, folder))
        (d, dc), (c, cc) = min(direct), min(dask1)
        print(f"1. overhead, {two.n_flights} open-loop flights, best of {rounds}: batch core directly {d:.2f} s "
              f"wall ({dc:.2f} s CPU), campaign on one worker {c:.2f} s wall ({cc:.2f} s CPU, the worker's and "
              f"this process's): {100 * (c / d - 1):+.1f} % wall, {100 * (cc / dc - 1):+.1f} % CPU (target <= 10 %)")

        two_workers = local(2)
        warm(two_workers, four)
        runs = {1: [], 2: []}
        for _ in range(rounds):  # alternating, both clusters up: the same load for both
            for n, client in ((1, one_worker), (2, two_workers)):
                runs[n].append(campaign_s(four, client, folder))
        close(one_worker)
        (w1, c1), (w2, c2) = min(runs[1]), min(runs[2])
        r1, r2 = four.n_flights / w1, four.n_flights / w2
        print(f"2. scaling, {four.n_flights} flights, best of {rounds}: one worker {r1:.0f} flights/s, two workers "
              f"{r2:.0f} flights/s: {r2 / r1:.2f}x (target >= 1.8x on two free cores); load average now "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print(f"   the workers' CPU: one worker {c1:.2f} s ({four.n_flights / c1:.0f} flights per CPU-second, "
              f"{c1 / w1:.2f} cores obtained), two workers {c2:.2f} s ({four.n_flights / c2:.0f} flights per "
              f"CPU-second, {c2 / w2:.2f} cores obtained)")
        print(f"   on two free cores, at these flights per CPU-second: {2 * c1 / c2:.2f}x")

        out_local = folder / "local"
        runner.run(two, out_local, two_workers, 500, progress=False)
        store.assemble(out_local, two, csv=False)
        close(two_workers)
        from dask.distributed import Client
        with loopback.cluster(2) as cl, Client(cl.address) as client:
            out_real = folder / "real"
            t0 = time.perf_counter()
            runner.run(two, out_real, client, 500, progress=False)
            store.assemble(out_real, two, csv=False)
            real_s = time.perf_counter() - t0
        same = (out_real / store.TABLE).read_bytes() == (out_local / store.TABLE).read_bytes()
        print(f"3. dask scheduler + 2 dask workers on loopback: {two.n_flights} flights in {real_s:.2f} s "
              f"(first tasks include the workers' imports); table equal to the LocalCluster's: {same}")

        closed = spec_file(folder, "closed", loop="closed", gusts=(0.18,))
        one_worker = local(1)
        warm(one_worker, two), warm(one_worker, closed)
        (ow, oc), (cw, ccpu) = (min(campaign_s(sp, one_worker, folder) for _ in range(rounds)) for sp in (two, closed))
        close(one_worker)
        open_rate, closed_rate = two.n_flights / oc, closed.n_flights / ccpu
        print(f"4. per core (one worker, batches of 1,000, the 14 s line = 1,400 frames): open loop {open_rate:.0f} "
              f"flights per CPU-second ({two.n_flights / ow:.0f}/s wall), closed loop {closed_rate:.0f} flights per "
              f"CPU-second ({closed.n_flights / cw:.0f}/s wall)")
        for n in (2, 16, 64, 256):
            print(f"   a million closed-loop flights on {n} cores: {1e6 / (closed_rate * n) / 60:.1f} min "
                  f"({1e6 / closed_rate / 3600:.1f} core-hours)")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
