"""``adaptarm sweep``: grids and seeded Monte Carlo over any scenario key, locally or on Dask.

A sweep file (TOML) holds::

    name = "payload-range"
    base = "../egeland-velocity.toml"      # or a list of scenario files: an implicit axis
    metrics = ["max_abs_tracking_error_deg", "estimate_within_2pct_after_s"]
    batch_size = 4                          # runs per task (default: chosen from the run count)

    [grid]                                  # cartesian product of dotted keys
    "payload.mass_kg" = [0.5, 1.0, 2.0]

    [random]                                # seeded random samples, crossed with the grid
    samples = 10
    seed = 42
    [random.axes]
    "payload.com_m" = { uniform = [[-0.05, -0.05, 0.0], [0.05, 0.05, 0.1]] }
    "measurement.position_noise_std_rad" = { loguniform = [1e-6, 1e-4] }
    "simulation.seed" = { integers = [0, 1000000] }

Runs are identified by a hash of their base file (its resolved path and its contents) and their
overrides, so running the same command again skips every run already in ``DIR/results.sqlite``,
and editing a base file makes its runs new. Rows are written in a transaction as
each batch completes; a run that raises or diverges records its status and message and the
sweep goes on. With ``--scheduler tcp://HOST:PORT`` the batches go to an existing Dask
cluster; otherwise to local worker processes.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import sqlite3
import subprocess
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .errors import ConfigError

TIMING_METRICS = ("wall_time_s", "controller_step_median_us")


@dataclass(frozen=True)
class RunSpec:
    """One run: a base scenario file and the overrides applied to it."""

    run_id: str
    base: str
    overrides: dict[str, Any]


@dataclass
class Sweep:
    name: str
    path: Path
    bases: list[str]
    grid: dict[str, list]
    random_axes: dict[str, dict]
    samples: int
    seed: int
    metrics: list[str]
    batch_size: int | None = None
    runs: list[RunSpec] = field(default_factory=list)


def _err(key: str, problem: str, source: Path) -> ConfigError:
    return ConfigError(key, problem, str(source))


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file; expands it into its runs."""
    from .scenarios import read_toml

    path = Path(path)
    raw = read_toml(path, "sweep")
    allowed = {"name", "description", "base", "metrics", "batch_size", "grid", "random"}
    for k in raw:
        if k not in allowed:
            raise _err(k, f"unknown key; a sweep has {', '.join(sorted(allowed))}", path)
    base = raw.get("base")
    bases = [base] if isinstance(base, str) else base
    if not bases or not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
        raise _err("base", "must be a scenario file path or a list of them", path)
    resolved = []
    for b in bases:
        p = (path.parent / b).resolve()
        if not p.is_file():
            raise _err("base", f"scenario file not found: {b}", path)
        resolved.append(str(p))
    grid = raw.get("grid", {})
    if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
        raise _err("grid", "each grid axis must be a non-empty list of values", path)
    rnd = raw.get("random", {})
    if not isinstance(rnd, dict):
        raise _err("random", "must be a table", path)
    axes = rnd.get("axes", {})
    samples = rnd.get("samples", 1 if not axes else None)
    if axes and (not isinstance(samples, int) or isinstance(samples, bool) or samples < 1):
        raise _err("random.samples", "must be a positive integer", path)
    seed = rnd.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise _err("random.seed", "must be an integer", path)
    for key, spec in axes.items():
        if (
            not isinstance(spec, dict)
            or len(spec) != 1
            or next(iter(spec)) not in ("uniform", "loguniform", "integers", "choice")
        ):
            raise _err(
                f"random.axes.{key}",
                "must be one of {uniform = [lo, hi]}, {loguniform = [lo, hi]}, "
                "{integers = [lo, hi]}, {choice = [...]}",
                path,
            )
        ((kind, arg),) = spec.items()
        if kind != "choice" and (not isinstance(arg, list) or len(arg) != 2):
            raise _err(f"random.axes.{key}.{kind}", "expected [low, high]", path)
        if kind == "loguniform" and not (np.all(np.asarray(arg, float) > 0)):
            raise _err(f"random.axes.{key}.loguniform", "bounds must be > 0", path)
    metrics = raw.get("metrics", ["max_abs_tracking_error_deg", "rms_tracking_error_deg"])
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise _err("metrics", "must be a list of metric names", path)
    batch = raw.get("batch_size")
    if batch is not None and (not isinstance(batch, int) or batch < 1):
        raise _err("batch_size", "must be a positive integer", path)
    for key, values in grid.items():
        for v in values:
            if not _plain(v):
                raise _err(
                    f"grid.{key}",
                    f"values must be numbers, strings, booleans or lists of them, got {v!r}",
                    path,
                )
    sw = Sweep(raw.get("name", path.stem), path, resolved, grid, axes, samples or 1, seed, metrics, batch)
    sw.runs = expand(sw)
    return sw


def _plain(v) -> bool:
    if isinstance(v, (bool, int, float, str)):
        return True
    return isinstance(v, list) and all(_plain(x) for x in v)


def _check_axis(field: str, kind: str, arg, path: Path) -> None:
    if kind == "choice":
        if not isinstance(arg, list) or not arg or not all(_plain(x) for x in arg):
            raise _err(field, "expected a non-empty list of plain values", path)
        return
    if not isinstance(arg, list) or len(arg) != 2:
        raise _err(field, "expected [low, high]", path)
    try:
        lo, hi = np.asarray(arg[0], dtype=float), np.asarray(arg[1], dtype=float)
    except (TypeError, ValueError):
        raise _err(
            field, f"bounds must be numbers or equal-length lists of numbers, got {arg!r}", path
        ) from None
    if lo.shape != hi.shape or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise _err(field, "bounds must be finite and of the same shape", path)
    if kind == "integers":
        if lo.ndim or any(isinstance(x, bool) or not isinstance(x, int) for x in arg) or arg[0] > arg[1]:
            raise _err(field, f"expected integers [low, high] with low <= high, got {arg!r}", path)
    elif np.any(lo > hi):
        raise _err(field, f"low must be <= high, got {arg!r}", path)
    if kind == "loguniform" and not np.all(lo > 0):
        raise _err(field, "bounds must be > 0", path)


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def expand(sw: Sweep) -> list[RunSpec]:
    """All runs of a sweep, in a deterministic order."""
    rng = np.random.default_rng(sw.seed)
    random_sets: list[dict[str, Any]] = []
    for _ in range(sw.samples if sw.random_axes else 1):
        sample = {}
        for key, spec in sw.random_axes.items():
            ((kind, arg),) = spec.items()
            if kind == "uniform":
                lo, hi = np.asarray(arg[0], float), np.asarray(arg[1], float)
                sample[key] = _jsonable(rng.uniform(lo, hi))
            elif kind == "loguniform":
                lo, hi = np.log(np.asarray(arg[0], float)), np.log(np.asarray(arg[1], float))
                sample[key] = _jsonable(np.exp(rng.uniform(lo, hi)))
            elif kind == "integers":
                sample[key] = int(rng.integers(int(arg[0]), int(arg[1]) + 1))
            else:
                sample[key] = _jsonable(arg[int(rng.integers(len(arg)))])
        random_sets.append(sample)
    keys = list(sw.grid)
    runs = []
    for base in sw.bases:
        digest = hashlib.sha256(Path(base).read_bytes()).hexdigest()
        for combo in itertools.product(*(sw.grid[k] for k in keys)) if keys else [()]:
            for sample in random_sets:
                ov = dict(zip(keys, combo, strict=True)) | sample
                ident = json.dumps({"base": base, "content": digest, "overrides": ov}, sort_keys=True)
                runs.append(RunSpec(hashlib.sha256(ident.encode()).hexdigest()[:16], base, ov))
    return runs


# ---------------------------------------------------------------------------------- workers
def run_batch(batch: list[RunSpec]) -> list[dict[str, Any]]:
    """Run a batch in this process; never raises for a single run's failure."""
    import warnings

    from threadpoolctl import threadpool_limits

    warnings.filterwarnings("ignore", message=r".*published value kept.*")
    # Parallelism is across runs: one BLAS thread per worker avoids two workers' BLAS
    # thread pools fighting over the same cores.
    with threadpool_limits(limits=1):
        return _run_batch(batch)


def _run_batch(batch: list[RunSpec]) -> list[dict[str, Any]]:
    from . import build, scenarios

    out = []
    for spec in batch:
        t0 = time.perf_counter()
        row: dict[str, Any] = {"run_id": spec.run_id, "base": Path(spec.base).name, "params": spec.overrides}
        try:
            res = build.run(scenarios.load(spec.base, spec.overrides))
            row["metrics"] = res.metrics()
            row["status"] = res.status
            row["error"] = res.message or None
        except ConfigError as exc:
            row |= {"metrics": {}, "status": "failed", "error": str(exc)}
        except Exception as exc:  # noqa: BLE001 - a failing run is recorded, the sweep goes on
            row |= {"metrics": {}, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        row["wall_time_s"] = time.perf_counter() - t0
        out.append(row)
    return out


# ---------------------------------------------------------------------------------- storage
SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id TEXT PRIMARY KEY,
    sweep TEXT NOT NULL,
    base TEXT NOT NULL,
    params_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL,
    status TEXT NOT NULL,
    error TEXT,
    wall_time_s REAL,
    code_version TEXT NOT NULL,
    finished_at TEXT NOT NULL
);
"""


def _git(*args: str) -> str | None:
    """Output of a git command in the source tree, or None if git is unavailable or fails."""
    try:
        out = subprocess.run(
            ["git", *args], capture_output=True, text=True, timeout=5, cwd=Path(__file__).resolve().parent
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def code_version() -> str:
    """Package version plus the git commit of the source tree, if known."""
    rev = _git("rev-parse", "--short=12", "HEAD")
    if not rev:
        return __version__
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return f"{__version__}+g{rev}{'.dirty' if dirty else ''}"


def open_db(path: Path) -> sqlite3.Connection:
    path.parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(path, timeout=30)
    con.execute("PRAGMA journal_mode=WAL")
    con.executescript(SCHEMA)
    return con


def done_ids(con: sqlite3.Connection) -> set[str]:
    return {r[0] for r in con.execute("SELECT run_id FROM runs")}


def write_rows(con: sqlite3.Connection, sweep: str, rows: Iterable[dict], version: str) -> int:
    """Insert rows in one transaction; a run already present is never counted twice."""
    now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    from .io import _clean

    n = 0
    with con:
        for r in rows:
            cur = con.execute(
                "INSERT OR IGNORE INTO runs VALUES (?,?,?,?,?,?,?,?,?,?)",
                (
                    r["run_id"],
                    sweep,
                    r["base"],
                    json.dumps(_clean(r["params"]), sort_keys=True),
                    json.dumps(_clean(r["metrics"]), sort_keys=True),
                    r["status"],
                    r["error"],
                    r["wall_time_s"],
                    version,
                    now,
                ),
            )
            n += cur.rowcount
    return n


# ---------------------------------------------------------------------------------- driver
def batches(runs: list[RunSpec], batch_size: int | None, workers: int) -> list[list[RunSpec]]:
    size = batch_size or max(1, math.ceil(len(runs) / (4 * max(1, workers))))
    return [runs[i : i + size] for i in range(0, len(runs), size)]


def run_sweep(
    sweep_path: str | Path,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    on_batch: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a sweep; returns counts and the summary."""
    sw = load_sweep(sweep_path)
    out = Path(out_dir)
    con = open_db(out / "results.sqlite")
    try:
        todo = [r for r in sw.runs if r.run_id not in done_ids(con)]
        workers = workers or min(2, os.cpu_count() or 1)
        jobs = batches(todo, sw.batch_size, workers)
        version = code_version()
        bar = None
        if progress and todo:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), desc=sw.name, unit="run")
        written = 0
        try:
            for rows in _execute(jobs, workers, scheduler):
                written += write_rows(con, sw.name, rows, version)
                if bar is not None:
                    bar.update(len(rows))
                if on_batch is not None:
                    on_batch(written)
        finally:
            if bar is not None:
                bar.close()
        return {
            "total": len(sw.runs),
            "new": written,
            "skipped": len(sw.runs) - len(todo),
            "summary": summarize(con, sw.metrics),
        }
    finally:
        con.close()


def _execute(jobs: list[list[RunSpec]], workers: int, scheduler: str | None):
    if not jobs:
        return
    if scheduler:
        try:
            from dask.distributed import Client
            from dask.distributed import as_completed as dask_completed
        except ImportError:
            raise ConfigError(
                "--scheduler", "needs dask[distributed]: pip install 'adaptarm[distributed]'"
            ) from None
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError("--scheduler", f"cannot connect to {scheduler}: {exc}") from None
        try:
            futures = [client.submit(run_batch, b, pure=False, retries=3) for b in jobs]
            try:
                for fut in dask_completed(futures):
                    yield fut.result()
            except KeyboardInterrupt:
                client.cancel(futures)
                raise
        finally:
            client.close()
        return
    if workers == 1:
        for b in jobs:
            yield run_batch(b)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(run_batch, b) for b in jobs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        except KeyboardInterrupt:
            for f in futures:
                f.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _scalar(v) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, list) and v and all(isinstance(x, (int, float)) for x in v):
        return float(max(abs(x) for x in v))
    return None


def summarize(con: sqlite3.Connection, metrics: list[str]) -> dict[str, Any]:
    rows = con.execute("SELECT status, metrics_json FROM runs").fetchall()
    status: dict[str, int] = {}
    values: dict[str, list[float]] = {m: [] for m in metrics}
    for st, mj in rows:
        status[st] = status.get(st, 0) + 1
        m = json.loads(mj)
        for k in metrics:
            x = _scalar(m.get(k))
            if x is not None:
                values[k].append(x)
    pct = {
        k: ({f"p{q}": float(np.percentile(v, q)) for q in (5, 50, 95)} | {"n": len(v)} if v else {"n": 0})
        for k, v in values.items()
    }
    return {"status": status, "percentiles": pct}


def read_rows(db: Path) -> list[dict[str, Any]]:
    con = sqlite3.connect(db)
    try:
        cur = con.execute(
            "SELECT run_id, base, params_json, metrics_json, status, error, wall_time_s, code_version FROM runs"
            " ORDER BY run_id"
        )
        return [
            {
                "run_id": a,
                "base": b,
                "params": json.loads(c),
                "metrics": json.loads(d),
                "status": e,
                "error": f,
                "wall_time_s": g,
                "code_version": h,
            }
            for a, b, c, d, e, f, g, h in cur
        ]
    finally:
        con.close()


def sweep_report(
    out_dir: str | Path, metric: str = "max_abs_tracking_error_deg", x_key: str = "payload.mass_kg"
) -> list[Path]:
    """Write ``results.csv`` and a median / 5-95 % band plot of ``metric`` against ``x_key``."""
    import csv
    import io

    from .io import atomic_write_text
    from .plotting import figure, save

    out = Path(out_dir)
    db = out / "results.sqlite"
    if not db.is_file():
        raise ConfigError("sweep-report", f"no results.sqlite in {out}")
    rows = read_rows(db)
    pkeys = sorted({k for r in rows for k in r["params"]})
    mkeys = sorted({k for r in rows for k, v in r["metrics"].items() if _scalar(v) is not None})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["run_id", "base", "status", "error", "wall_time_s", "code_version", *pkeys, *mkeys])
    for r in rows:
        w.writerow(
            [
                r["run_id"],
                r["base"],
                r["status"],
                r["error"] or "",
                r["wall_time_s"],
                r["code_version"],
                *[json.dumps(r["params"].get(k)) for k in pkeys],
                *[_scalar(r["metrics"].get(k)) for k in mkeys],
            ]
        )
    atomic_write_text(out / "results.csv", buf.getvalue())
    fig, ax = figure(1, 1, height_per_row=3.4)
    groups: dict[str, list[tuple[float, float]]] = {}
    for r in rows:
        x, y = r["params"].get(x_key), _scalar(r["metrics"].get(metric))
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
    ax[0, 0].legend(fontsize=7)
    fig.suptitle(f"sweep {out.name}: {metric} against {x_key}")
    plot = out / "sweep.png"
    save(fig, plot)
    return [out / "results.csv", plot]
