"""``adaptarm sweep-report``: a sweep's rows as CSV, and a median / 5-95 % band plot of one metric."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.studies.sweep.spec import load_sweep
from adaptarm.studies.sweep.store import read_rows, scalar, sweep_names

__all__ = ["sweep_report"]


def sweep_report(
    out_dir: str | Path,
    metric: str = "max_abs_tracking_error_deg",
    x_key: str = "payload.mass_kg",
    *,
    sweep_file: str | Path | None = None,
) -> list[Path]:
    """Write ``results.csv`` and a median / 5-95 % band plot of ``metric`` against ``x_key``.

    With ``sweep_file``, only the rows of that spec's runs are reported (rows left by an
    earlier version of the spec are not mixed in).
    """
    from adaptarm.output.plotting import figure, save
    from adaptarm.output.tables import write_csv

    out = Path(out_dir)
    db = out / "results.sqlite"
    if not db.is_file():
        raise ConfigError("sweep-report", f"no results.sqlite in {out}")
    ids = {r.run_id for r in load_sweep(sweep_file).runs} if sweep_file is not None else None
    names = sweep_names(db) if ids is None else []
    if len(names) > 1:  # a folder of an older adaptarm that two sweeps wrote into
        raise ConfigError(
            "--sweep", f"{db} holds the rows of {len(names)} sweeps ({', '.join(names)}): give the sweep file"
        )
    rows = read_rows(db, ids)
    if not rows:
        raise ConfigError("sweep-report", f"no rows to report in {db}")
    pkeys = sorted({k for r in rows for k in r["params"]})
    mkeys = sorted({k for r in rows for k, v in r["metrics"].items() if scalar(v) is not None})
    header = ["run_id", "base", "status", "error", "wall_time_s", "code_version", *pkeys, *mkeys]
    write_csv(
        out / "results.csv",
        header,
        (
            [
                r["run_id"],
                r["base"],
                r["status"],
                r["error"],
                r["wall_time_s"],
                r["code_version"],
                *[json.dumps(r["params"].get(k)) for k in pkeys],
                *[scalar(r["metrics"].get(k)) for k in mkeys],
            ]
            for r in rows
        ),
    )
    fig, ax = figure(1, 1, height_per_row=3.4)
    groups: dict[str, list[tuple[float, float]]] = {}
    for r in rows:
        x, y = r["params"].get(x_key), scalar(r["metrics"].get(metric))
        if isinstance(x, (int, float)) and y is not None:
            groups.setdefault(r["metrics"].get("controller", r["base"]), []).append((float(x), y))
    for label, pts in sorted(groups.items()):
        pts.sort()
        xs = np.array([p[0] for p in pts])
        ys = np.array([p[1] for p in pts])
        edges = np.unique(np.quantile(xs, np.linspace(0, 1, min(10, len(np.unique(xs))) + 1)))
        if len(edges) < 2:
            edges = np.array([xs.min(), xs.max() + 1e-12])
        idx = np.clip(np.searchsorted(edges, xs, side="right") - 1, 0, len(edges) - 2)
        centers, med, lo, hi = [], [], [], []
        for b in range(len(edges) - 1):
            sel = ys[idx == b]
            if sel.size:
                centers.append(xs[idx == b].mean())
                med.append(np.median(sel))
                lo.append(np.percentile(sel, 5))
                hi.append(np.percentile(sel, 95))
        line = ax[0, 0].plot(centers, med, "o-", label=f"{label} (median)")[0]
        ax[0, 0].fill_between(centers, lo, hi, color=line.get_color(), alpha=0.2, label=f"{label} 5-95 %")
    ax[0, 0].set_xlabel(x_key)
    ax[0, 0].set_ylabel(f"{metric} (max over joints)")
    if ax[0, 0].get_legend_handles_labels()[0]:  # nothing to label when no row has the metric
        ax[0, 0].legend(fontsize=7)
    fig.suptitle(f"sweep {out.name}: {metric} against {x_key}")
    plot = out / "sweep.png"
    save(fig, plot)
    return [out / "results.csv", plot]
