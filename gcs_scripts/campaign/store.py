"""A campaign's folder: its manifest, one Parquet file per chunk flown, and the assembled table.

    DIR/campaign.json                            the spec's fingerprint and its number of flights
    DIR/chunks/flights-LO-HI.parquet             flights LO..HI-1, written atomically when they land
    DIR/flights.parquet (DIR/flights.csv)        the table: a row per flight, in flight order

A chunk file appears whole or not at all (written beside, then renamed), so after an interruption
the folder holds only finished chunks; a rerun flies the flights none of them covers, whatever
chunk size either run used. The table is assembled from the chunk files only, in flight order,
so it is the same bits whichever run flew which chunk.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from .spec import Spec, SpecError

CHUNK_NAME = re.compile(r"^flights-(\d{10})-(\d{10})\.parquet$")
MANIFEST = "campaign.json"
TABLE = "flights.parquet"
CSV = "flights.csv"


def schema(spec: Spec) -> pa.Schema:
    """flight, cell, replicate, seed, one column per axis (its parameter's name), the metrics, error."""
    ints = [pa.field(n, pa.int64()) for n in ("flight", "cell", "replicate", "seed")]
    axes = [pa.field(a.name, pa.float64()) for a in spec.axes]
    metrics = [pa.field(m, pa.bool_() if m == "crashed" else pa.float64()) for m in spec.metrics]
    return pa.schema(ints + axes + metrics + [pa.field("error", pa.string())])


def chunk_table(spec: Spec, rows: dict[str, np.ndarray]) -> pa.Table:
    """The chunk's rows (gcs_scripts.campaign.flights.fly_chunk) as a table of `schema(spec)`."""
    sch = schema(spec)
    return pa.table({f.name: pa.array(rows[f.name], type=f.type) for f in sch}, schema=sch)


def prepare(out: Path, spec: Spec) -> None:
    """Create out/ (and its chunks/) for spec, or check that it already belongs to spec."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "chunks").mkdir(exist_ok=True)
    manifest = out / MANIFEST
    mine = {"fingerprint": spec.fingerprint(), "flights": spec.n_flights}
    if manifest.exists():
        try:
            theirs = json.loads(manifest.read_text())
        except (OSError, ValueError) as e:
            raise SpecError(f"{out}: unreadable {MANIFEST} ({e}): not a campaign folder, choose another --out")
        if theirs.get("fingerprint") != mine["fingerprint"]:
            raise SpecError(f"{out} holds another campaign's results (its spec differs from {spec.source}): "
                            "choose another --out or remove it")
        return
    _atomic_write(manifest, (json.dumps(mine, indent=1) + "\n").encode())


def done_ranges(out: Path) -> list[tuple[int, int]]:
    """(lo, hi) of every chunk file in out/chunks, sorted."""
    found = (CHUNK_NAME.match(p.name) for p in (out / "chunks").iterdir())
    return sorted((int(m[1]), int(m[2])) for m in found if m)


def missing_chunks(n_flights: int, done: list[tuple[int, int]], chunk: int) -> list[tuple[int, int]]:
    """The (lo, hi) ranges, at most `chunk` flights each, of the flights no done range covers."""
    covered = np.zeros(n_flights, dtype=bool)
    for lo, hi in done:
        covered[lo:hi] = True
    gaps = np.flatnonzero(~covered)
    if len(gaps) == 0:
        return []
    breaks = np.flatnonzero(np.diff(gaps) > 1)
    starts, ends = np.r_[gaps[0], gaps[breaks + 1]], np.r_[gaps[breaks] + 1, gaps[-1] + 1]
    return [(lo, min(lo + chunk, int(e))) for s, e in zip(starts, ends) for lo in range(int(s), int(e), chunk)]


def write_chunk(out: Path, lo: int, hi: int, table: pa.Table) -> None:
    """Write flights lo..hi-1 as out/chunks/flights-LO-HI.parquet, atomically."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    _atomic_write(out / "chunks" / f"flights-{lo:010d}-{hi:010d}.parquet", sink.getvalue().to_pybytes())


def assemble(out: Path, spec: Spec, csv: bool) -> pa.Table:
    """The table of every flight from the chunk files, written to out/flights.parquet (and .csv)."""
    ranges, expected = done_ranges(out), 0
    for lo, hi in ranges:
        if lo != expected:
            raise RuntimeError(f"{out}/chunks: flights {expected}..{lo - 1} missing or doubled")
        expected = hi
    if expected != spec.n_flights:
        raise RuntimeError(f"{out}/chunks: flights {expected}..{spec.n_flights - 1} missing")
    parts = [pq.read_table(out / "chunks" / f"flights-{lo:010d}-{hi:010d}.parquet") for lo, hi in ranges]
    table = pa.concat_tables(parts).combine_chunks()
    if not table.schema.equals(schema(spec)):
        raise RuntimeError(f"{out}/chunks: a chunk's columns differ from the spec's")
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    _atomic_write(out / TABLE, sink.getvalue().to_pybytes())
    if csv:
        sink = pa.BufferOutputStream()
        pa_csv.write_csv(table, sink)
        _atomic_write(out / CSV, sink.getvalue().to_pybytes())
    return table


def _atomic_write(path: Path, data: bytes) -> None:
    """path holds data whole, or what it held before: written beside it, flushed, then renamed."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
