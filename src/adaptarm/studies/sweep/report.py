"""``adaptarm sweep-report``: a sweep's rows as CSV, and one metric against a swept key per grid cell.

``results.csv`` has one row per run, in the spec's order when the spec is given (else in the
order the runs were recorded), plain parameter values (a string without JSON quotes, a list
as JSON), one ``wall_time_s`` (the run's, from loading its scenario to its metrics), the
status and the flags, and every numeric metric by :func:`~adaptarm.studies.sweep.store.flat_metrics`
(a vector as one column per entry, plus ``NAME_max`` for magnitudes).

``sweep.png`` plots the metric against ``x_key`` for each series (controller, and every other
non-Monte-Carlo parameter): the value of each run when a point has one run, the median with
the 5-95 % band over the Monte Carlo runs when a point has several.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.studies.sweep.spec import load_sweep
from adaptarm.studies.sweep.store import flat_metrics, read_rows, run_flags, sweep_names

__all__ = ["plain", "results_table", "series_points", "sweep_report"]


def plain(v: Any) -> Any:
    """A parameter value for a CSV cell: strings and numbers as they are, anything else as JSON."""
    if v is None or isinstance(v, (str, int, float)) and not isinstance(v, bool):
        return v
    return json.dumps(v)


def results_table(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """The header and rows of ``results.csv`` (rows in the given order)."""
    pkeys = list(dict.fromkeys(k for r in rows for k in r["params"]))
    flats = [flat_metrics(r["metrics"]) for r in rows]
    mkeys = list(dict.fromkeys(k for f in flats for k in f))
    header = ["run_id", "base", "status", "flags", "error", "wall_time_s", "code_version", *pkeys, *mkeys]
    body = [
        [
            r["run_id"],
            r["base"],
            r["status"],
            ";".join(run_flags(r["metrics"])),
            r["error"],
            r["wall_time_s"],
            r["code_version"],
            *[plain(r["params"].get(k)) for k in pkeys],
            *[f.get(k) for k in mkeys],
        ]
        for r, f in zip(rows, flats, strict=True)
    ]
    return header, body


def series_points(
    rows: list[dict[str, Any]], metric: str, x_key: str, mc_keys: set[str]
) -> dict[str, dict[float, list[float]]]:
    """``{series label: {x: [metric values]}}``: a series is every parameter but ``x_key`` and the
    Monte Carlo axes ``mc_keys``, so the values at one ``x`` differ only on the Monte Carlo axes."""
    out: dict[str, dict[float, list[float]]] = {}
    for r in rows:
        x, y = r["params"].get(x_key), flat_metrics(r["metrics"]).get(metric)
        if not isinstance(x, (int, float)) or isinstance(x, bool) or y is None or not np.isfinite(y):
            continue
        rest = {k: v for k, v in r["params"].items() if k != x_key and k not in mc_keys}
        label = ", ".join(
            [str(r["metrics"].get("controller", r["base"]))] + [f"{k}={plain(v)}" for k, v in rest.items()]
        )
        out.setdefault(label, {}).setdefault(float(x), []).append(float(y))
    return out


def sweep_report(
    out_dir: str | Path,
    metric: str = "max_abs_tracking_error_deg_max",
    x_key: str = "payload.mass_kg",
    *,
    sweep_file: str | Path | None = None,
) -> list[Path]:
    """Write ``results.csv`` and ``sweep.png`` (``metric``, a column of ``results.csv``, against ``x_key``).

    With ``sweep_file``, only the rows of that spec's runs are reported, in its order, and its
    random axes are the Monte Carlo axes; without it, a key is a Monte Carlo axis when every
    run has its own value of it.
    """
    from adaptarm.output.tables import write_csv

    out = Path(out_dir)
    db = out / "results.sqlite"
    if not db.is_file():
        raise ConfigError("sweep-report", f"no results.sqlite in {out}")
    sw = load_sweep(sweep_file) if sweep_file is not None else None
    names = sweep_names(db) if sw is None else []
    if len(names) > 1:  # a folder of an older adaptarm that two sweeps wrote into
        raise ConfigError(
            "--sweep", f"{db} holds the rows of {len(names)} sweeps ({', '.join(names)}): give the sweep file"
        )
    rows = read_rows(db, [r.run_id for r in sw.runs] if sw is not None else None)
    if not rows:
        raise ConfigError("sweep-report", f"no rows to report in {db}")
    header, body = results_table(rows)
    if metric not in header:
        raise ConfigError("sweep-report --metric", _missing_metric(metric, header, rows))
    write_csv(out / "results.csv", header, body)
    mc = set(sw.random_axes) if sw is not None else _distinct_keys(rows)
    plot = out / "sweep.png"
    labels = _plot(series_points(rows, metric, x_key, mc), metric, x_key, f"sweep {out.name}", plot)
    (out / "sweep_legend.txt").write_text("\n".join(labels) + "\n")
    return [out / "results.csv", plot]


def _missing_metric(metric: str, header: list[str], rows: list[dict[str, Any]]) -> str:
    """Why ``metric`` is no column of results.csv: a name no run knows, or one no run has a value of.

    A run that logged no sample (it diverged in its pre-roll) or failed has its metrics as
    ``None`` or none at all; when every run is such a run the column is absent, and saying only
    "no column" would send the user looking for a typo.
    """
    vectors = sorted({h[: -len("_max")] for h in header if h.endswith("_max")})
    if metric in vectors:
        return f"no column {metric!r} in results.csv (a vector metric: {metric}_max or {metric}_1 ...)"
    base = re.sub(r"_(max|\d+)$", "", metric)
    if any(base in r["metrics"] or metric in r["metrics"] for r in rows):
        statuses = Counter(r["status"] for r in rows)
        told = ", ".join(f"{k} {n}" for k, n in sorted(statuses.items()))
        return (
            f"{metric!r}: no run has a value of it ({len(rows)} runs: {told}); a run that failed or "
            "logged no sample (it diverged in its pre-roll) has none"
        )
    return f"no column {metric!r} in results.csv"


def _distinct_keys(rows: list[dict[str, Any]]) -> set[str]:
    """Keys whose value differs on every run: the Monte Carlo axes of a sweep read without its spec."""
    keys = {k for r in rows for k in r["params"]}
    return {
        k for k in keys if len(rows) > 1 and len({json.dumps(r["params"].get(k)) for r in rows}) == len(rows)
    }


def _plot(
    series: dict[str, dict[float, list[float]]], metric: str, x_key: str, title: str, path: Path
) -> list[str]:
    """One line per series; a 5-95 % band only over points with several Monte Carlo runs.

    Returns the legend's labels.
    """
    from adaptarm.output.plotting import figure, save

    fig, ax = figure(1, 1, height_per_row=3.4)
    a = ax[0, 0]
    for label, pts in sorted(series.items()):
        xs = np.array(sorted(pts))
        ys = [np.asarray(pts[x]) for x in xs]
        med = np.array([np.median(y) for y in ys])
        many = np.array([len(y) > 1 for y in ys])
        line = a.plot(xs, med, "o-", label=f"{label} ({'median' if many.any() else 'one run per point'})")[0]
        if many.any():
            lo = np.array([np.percentile(y, 5) for y in ys])
            hi = np.array([np.percentile(y, 95) for y in ys])
            n = min(len(y) for y, m in zip(ys, many, strict=True) if m)
            a.fill_between(
                xs[many],
                lo[many],
                hi[many],
                color=line.get_color(),
                alpha=0.2,
                label=f"{label} 5-95 % (n >= {n})",
            )
    a.set_xlabel(x_key)
    a.set_ylabel(metric)
    a.legend(fontsize=7)
    labels = [t.get_text() for t in a.get_legend().get_texts()]
    fig.suptitle(f"{title}: {metric} against {x_key}")
    save(fig, path)
    return labels
