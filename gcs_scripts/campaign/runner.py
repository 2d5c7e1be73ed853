"""Running a campaign's missing chunks on a Dask cluster and collecting them as they land.

Without a scheduler address the cluster is a LocalCluster of this machine: one single-threaded
worker process per core (the batch core holds the GIL most of a frame, so processes, not
threads). With one it is any running Dask scheduler (`dask scheduler` and `dask worker`, or a
Kubernetes, SLURM or cloud deployment), whose workers have this project installed. The chunks go
out as tasks; each result comes back here and is written to the campaign's folder the moment it
lands, so whatever finished survives an interruption. A worker that dies mid-chunk loses only its
task: Dask runs it again elsewhere.
"""
from __future__ import annotations

import logging
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from . import flights, store
from .spec import Spec

CONNECT_TIMEOUT_S = 5.0
"""How long a scheduler has to answer before the campaign is refused (exit 2)."""
WORKERS_TIMEOUT_S = 30.0
"""How long a scheduler that answered may be without a worker before the campaign is refused."""


class ClusterError(ValueError):
    """The cluster cannot be had: a scheduler that does not answer, a bad address, no workers."""


@dataclass(frozen=True)
class Outcome:
    flown: int            # flights flown by this run (the others were in the folder already)
    seconds: float        # wall time of the flying, s
    workers: int


def connect(scheduler: str | None, workers: int | None = None, processes: bool = True):
    """A dask.distributed Client: to `scheduler` (ClusterError if it does not answer within
    CONNECT_TIMEOUT_S), or to a LocalCluster of `workers` single-threaded workers (default: one per core)."""
    from dask.distributed import Client, LocalCluster
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except Exception as e:  # an address dask refuses, a refused connection, a timeout: all the same to the user
            raise ClusterError(f"the Dask scheduler {scheduler} does not answer within {CONNECT_TIMEOUT_S:g} s "
                               f"({type(e).__name__}: {e})") from None
        try:
            client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
        except TimeoutError:
            client.close()
            raise ClusterError(f"the Dask scheduler {scheduler} has no worker after {WORKERS_TIMEOUT_S:g} s") from None
        return client
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    return Client(cluster)


def fly_chunk_table(spec: Spec, lo: int, hi: int):
    """The task: flights lo..hi-1 flown and tabled (runs on a worker)."""
    return store.chunk_table(spec, flights.fly_chunk(spec, lo, hi))


def run(spec: Spec, out: Path, client, chunk: int, progress: bool = True, on_chunk=None) -> Outcome:
    """Fly every flight of spec that out/ does not hold yet, in chunks of at most `chunk` flights,
    on client's cluster; on_chunk(lo, hi) is called after each chunk file is written."""
    from dask.distributed import as_completed
    from tqdm import tqdm
    store.prepare(out, spec)
    todo = store.missing_chunks(spec.n_flights, store.done_ranges(out), chunk)
    n_todo = sum(hi - lo for lo, hi in todo)
    workers = len(client.scheduler_info().get("workers", {}))
    t0 = time.perf_counter()
    if not todo:
        return Outcome(0, 0.0, workers)
    shared = client.scatter(spec, broadcast=True, hash=False)  # a key of its own: a rerun never shares a released one
    futures = {client.submit(fly_chunk_table, shared, lo, hi, pure=False): (lo, hi) for lo, hi in todo}
    bar = tqdm(total=spec.n_flights, initial=spec.n_flights - n_todo, unit=" flights", file=sys.stderr,
               disable=None if progress else True, dynamic_ncols=True)
    try:
        for future in as_completed(futures):
            lo, hi = futures.pop(future)
            store.write_chunk(out, lo, hi, future.result())
            bar.update(hi - lo)
            if on_chunk is not None:
                on_chunk(lo, hi)
    finally:
        bar.close()
        client.cancel(list(futures))
    return Outcome(n_todo, time.perf_counter() - t0, workers)
