"""A campaign's summary (Markdown, a table per metric with a row per cell) and figures (a heat map
over two axes, the CDF of a metric per cell), from the table of flights.

Percentiles are over the flights with a finite value of the metric (a diverged flight has none;
it counts in the failure rate, which is the fraction of flights crashed).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import grid
from .spec import Spec

PERCENTILES = (5, 25, 50, 75, 95)
CDF_LABELLED_CELLS = 12
"""A CDF figure names its cells in a legend up to this many; beyond, the curves go unlabelled."""


def by_cell(spec: Spec, table, name: str) -> np.ndarray:
    """(cells, seeds per cell) of a column of the table (rows in flight order)."""
    return table.column(name).to_numpy(zero_copy_only=False).reshape(spec.n_cells, spec.per_cell)


def markdown(spec: Spec, table) -> str:
    """The summary: what was flown, the failure rate per cell, then each metric's percentiles per cell."""
    axes = [a.name for a in spec.axes]
    lines = [f"# Campaign {Path(spec.source).name}", "",
             f"{spec.n_flights} flights: {spec.n_cells} cells x {spec.per_cell} seeds; scenario {spec.scenario}, "
             f"{spec.loop} loop" + (f" ({spec.controller})" if spec.controller else "") + "; axes: "
             + (", ".join(f"{a.name} ({len(a.values)} values)" for a in spec.axes) or "none") + ".", ""]
    cells = [grid.cell_values(spec, c) for c in range(spec.n_cells)]
    head = ["cell", *axes]

    def row(c, extra):
        return "| " + " | ".join([str(c), *(f"{v:.6g}" for v in cells[c]), *extra]) + " |"

    crashed = by_cell(spec, table, "crashed") if "crashed" in spec.metrics else None
    if crashed is not None:
        lines += ["## Failure rate", "", "| " + " | ".join(head + ["flights", "crashed", "failure rate"]) + " |",
                  "|" + "---|" * (len(head) + 3)]
        for c in range(spec.n_cells):
            n = int(crashed[c].sum())
            lines.append(row(c, [str(spec.per_cell), str(n), f"{100.0 * n / spec.per_cell:.1f} %"]))
        lines.append("")
    for m in spec.metrics:
        if m == "crashed":
            continue
        values = by_cell(spec, table, m)
        cols = ["finite", "mean", *(f"p{q}" for q in PERCENTILES), "max"]
        lines += [f"## {m}", "", "| " + " | ".join(head + cols) + " |", "|" + "---|" * (len(head) + len(cols))]
        for c in range(spec.n_cells):
            v = values[c][np.isfinite(values[c])]
            if len(v) == 0:
                lines.append(row(c, ["0"] + ["-"] * (len(cols) - 1)))
                continue
            stats = [np.mean(v), *np.percentile(v, PERCENTILES), np.max(v)]
            lines.append(row(c, [str(len(v)), *(f"{s:.4g}" for s in stats)]))
        lines.append("")
    return "\n".join(lines)


def figures(spec: Spec, table, folder: Path) -> list[Path]:
    """The heat maps (median of the report metric, failure rate) over the spec's two heat-map axes,
    if it has two, and the CDF of the report metric per cell; their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    folder.mkdir(parents=True, exist_ok=True)
    metric, paths = spec.report_metric, []
    values = by_cell(spec, table, metric)
    if spec.heatmap is not None:
        maps = [(f"median {metric}", lambda v: np.nanmedian(v) if np.isfinite(v).any() else np.nan, values,
                 f"heatmap_{metric}.png")]
        if "crashed" in spec.metrics:
            maps.append(("failure rate [%]", lambda v: 100.0 * np.mean(v), by_cell(spec, table, "crashed"),
                         "heatmap_failure.png"))
        names = [a.name for a in spec.axes]
        ia, ib = (names.index(h) for h in spec.heatmap)
        shape = tuple(len(a.values) for a in spec.axes)
        index = np.array(np.unravel_index(np.arange(spec.n_cells), shape))
        for title, stat, data, file in maps:
            grid_ab = np.full((shape[ia], shape[ib]), np.nan)
            for i in range(shape[ia]):
                for j in range(shape[ib]):
                    grid_ab[i, j] = stat(data[(index[ia] == i) & (index[ib] == j)].astype(float).ravel())
            fig, ax = plt.subplots(figsize=(7, 5.5))
            im = ax.imshow(grid_ab, origin="lower", aspect="auto", cmap="viridis")
            fig.colorbar(im, ax=ax, label=title)
            for axis_i, setter, ticks in ((ia, ax.set_yticks, range(shape[ia])), (ib, ax.set_xticks, range(shape[ib]))):
                step = max(1, len(ticks) // 12)
                setter(list(ticks)[::step], [f"{v:.3g}" for v in spec.axes[axis_i].values][::step])
            ax.set_ylabel(spec.heatmap[0])
            ax.set_xlabel(spec.heatmap[1])
            ax.set_title(f"{Path(spec.source).stem}: {title} ({spec.per_cell} seeds per cell"
                         + (", over the other axes" if len(shape) > 2 else "") + ")")
            fig.tight_layout()
            fig.savefig(folder / file, dpi=110)
            plt.close(fig)
            paths.append(folder / file)
    fig, ax = plt.subplots(figsize=(7, 5))
    for c in range(spec.n_cells):
        v = np.sort(values[c][np.isfinite(values[c])])
        label = ", ".join(f"{a.name}={x:.3g}" for a, x in zip(spec.axes, grid.cell_values(spec, c))) or "all"
        ax.step(v, np.arange(1, len(v) + 1) / spec.per_cell, where="post", linewidth=1.2,
                label=label if spec.n_cells <= CDF_LABELLED_CELLS else None)
    ax.set_xlabel(metric)
    ax.set_ylabel("fraction of the cell's flights")
    ax.set_title(f"{Path(spec.source).stem}: CDF of {metric} per cell")
    if spec.n_cells <= CDF_LABELLED_CELLS:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(folder / f"cdf_{metric}.png", dpi=110)
    plt.close(fig)
    return paths + [folder / f"cdf_{metric}.png"]
