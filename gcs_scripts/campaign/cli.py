"""`python -m gcs_scripts campaign`: a spec checked whole, then flown on Dask, then the table, the
summary and the figures. A bad spec, a folder of another campaign, a reference the nominal vehicle
cannot fly or a scheduler that does not answer is one line on stderr and exit 2, before any flight."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


DEFAULT_CHUNK = 500
"""Flights per chunk. The batch core's cost per frame has a fixed part, so a batch flies more
flights per second the larger it is (the line, one core: 140/s at 100, 510/s at 500, 720/s at
1,000); a chunk of 500 keeps most of that and still splits a few thousand flights over workers.
A cell's flights fly as one batch at most: seeds per cell bound the batch too."""


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return n


def add_parser(sub) -> None:
    p = sub.add_parser("campaign", help="many flights from a spec (axes x seeds) on the batch core, on Dask "
                                        "(docs/campaigns.md)")
    p.add_argument("spec", type=Path, metavar="SPEC.toml", help="the campaign's spec (docs/campaigns.md)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="results folder (default out/SPEC's name); a rerun there flies only what is missing")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786",
                   help="a running Dask scheduler (default: a LocalCluster of this machine's cores)")
    p.add_argument("--workers", type=_positive, metavar="N",
                   help="worker processes of the LocalCluster (default: one per core)")
    p.add_argument("--chunk", type=_positive, default=DEFAULT_CHUNK, metavar="N",
                   help=f"flights per task (default {DEFAULT_CHUNK}); the table does not depend on it")
    p.add_argument("--csv", action="store_true", help="also write DIR/flights.csv")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..openloop.flatness import LimitError  # here, not at the top: the other commands start without pyarrow, dask
    from . import flights, grid, report, runner, store
    from .spec import SpecError, load_spec
    out = args.out or Path("out") / args.spec.stem
    try:
        if args.scheduler and args.workers:
            raise SpecError("--workers sizes the LocalCluster; a --scheduler has its own workers")
        spec = load_spec(args.spec)
        grid.check_cells(spec, flights.setup(spec).base)
        client = runner.connect(args.scheduler, args.workers)
    except (SpecError, LimitError, runner.ClusterError) as e:
        print(f"gcs_scripts: error: {e}", file=sys.stderr)
        return 2
    try:
        outcome = runner.run(spec, out, client, args.chunk)
    except SpecError as e:  # the folder holds another campaign: nothing was flown
        print(f"gcs_scripts: error: {e}", file=sys.stderr)
        return 2
    finally:
        _close(client)
    table = store.assemble(out, spec, args.csv)
    (out / "summary.md").write_text(report.markdown(spec, table))
    figs = report.figures(spec, table, out / "figures")
    rate = f", {outcome.flown / outcome.seconds:.0f} flights/s" if outcome.seconds > 0 else ""
    print(f"campaign {args.spec.name}: {spec.n_flights} flights ({spec.n_cells} cells x {spec.per_cell} seeds); "
          f"flown now {outcome.flown} on {outcome.workers} workers in {outcome.seconds:.1f} s{rate}")
    print(f"table: {out / store.TABLE}" + (f", {out / store.CSV}" if args.csv else "")
          + f"; summary: {out / 'summary.md'}; figures: {', '.join(str(f) for f in figs)}")
    return 0


def _close(client) -> None:
    """Close the client and, if it made one, its LocalCluster."""
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()
