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

    [cases.robot.puma600]                   # named cases: axes of named override sets
    "robot.name" = "puma600"
    [subsets.quick]                         # adaptarm sweep FILE --subset quick
    robot = ["puma600"]

The package is one concept per module: :mod:`.spec` (parse, validate, expand, run IDs),
:mod:`.cases` (named cases, ``by`` values, included files, subsets),
:mod:`.store` (the SQLite table), :mod:`.executor` (in-process, local workers, Dask) and
:mod:`.report` (CSV export and plot). :func:`run_sweep` ties them: it validates every run
before the first one starts, skips the runs already done (failed ones are retried unless
``retry_failed=False``), writes each batch's rows in one transaction as it completes, and
summarises only the rows of the current spec.
"""

from __future__ import annotations

import functools
import math
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

from adaptarm.base.version import __version__
from adaptarm.studies.sweep.executor import check_scheduler, execute, free_cpus, run_batch, worker_count
from adaptarm.studies.sweep.report import sweep_report
from adaptarm.studies.sweep.spec import RunSpec, Sweep, load_sweep, parse_sweep
from adaptarm.studies.sweep.store import (
    bind_spec,
    check_spec,
    done_ids,
    exclusive,
    open_db,
    read_rows,
    summarize,
    write_rows,
)

TIMING_METRICS = ("wall_time_s", "controller_step_median_us")

__all__ = [
    "TIMING_METRICS",
    "RunSpec",
    "Sweep",
    "batches",
    "code_version",
    "MAX_AUTO_BATCH",
    "thread_count",
    "load_sweep",
    "parse_sweep",
    "read_rows",
    "run_batch",
    "cell_keys",
    "run_sweep",
    "sweep_report",
]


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


def cell_keys(sw: Sweep) -> list[str]:
    """The keys that name a grid cell: every recorded parameter except the Monte Carlo axes."""
    keys: dict[str, None] = {}
    for r in sw.runs:
        keys |= dict.fromkeys(k for k in r.params if k not in sw.random_axes)
    return list(keys)


MAX_AUTO_BATCH = 64  # runs per batch when the sweep file does not say: rows stored every few seconds


def batches(
    runs: list[RunSpec], batch_size: int | None, workers: int, threads: int = 1
) -> list[list[RunSpec]]:
    """Split runs into batches: ``batch_size`` each, or chosen here.

    The chosen size gives about four batches per worker (so that a slow batch does not hold
    the last worker alone), at least ``threads`` runs (so that a worker's threads have work)
    and at most :data:`MAX_AUTO_BATCH` (so that rows are stored, and the progress bar moves,
    every few seconds, and a lost worker loses little).
    """
    size = batch_size or min(MAX_AUTO_BATCH, max(1, threads, math.ceil(len(runs) / (4 * max(1, workers)))))
    return [runs[i : i + size] for i in range(0, len(runs), size)]


def thread_count(requested: int | None, processes: int, scheduler: str | None = None) -> int:
    """Runs at once per worker: the request, else the free CPUs left over by the worker processes.

    With as many worker processes as CPUs (the default on two cores) this is 1; with one
    worker on a larger machine, the worker runs its native runs in threads on the other CPUs.
    A Dask worker brings its own threads: 1 there.
    """
    if requested:
        return max(1, int(requested))
    if scheduler:
        return 1
    return max(1, free_cpus() // max(1, processes))


def _store(con, name: str, stream, version: str, bar_total: int, on_batch) -> int:
    """Write each batch's rows as it arrives (one transaction each); the number of rows written.

    ``bar_total`` > 0 shows a progress bar of that many runs; ``on_batch(written)`` is called
    after each batch. The stream is closed (its workers stopped) however this ends.
    """
    bar = None
    if bar_total:
        from tqdm import tqdm

        bar = tqdm(total=bar_total, desc=name, unit="run")
    written = 0
    try:
        for rows in stream:
            written += write_rows(con, name, rows, version)
            if bar is not None:
                bar.update(len(rows))
            if on_batch is not None:
                on_batch(written)
    finally:
        stream.close()
        if bar is not None:
            bar.close()
    return written


def run_sweep(
    sweep_path: str | Path | Sweep,
    out_dir: str | Path,
    *,
    subset: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = True,
    progress: bool = False,
    on_batch: Callable[[int], None] | None = None,
    threads: int | None = None,
    cache: bool = True,
) -> dict[str, Any]:
    """Run (or resume) a sweep; returns counts and the summary of the current spec's rows.

    Parameters
    ----------
    sweep_path, out_dir : path-like
        The sweep file (or a :class:`Sweep` already loaded); the folder of ``results.sqlite``.
    subset : str, optional
        Run only the cases of the sweep file's ``[subsets.NAME]`` table (with a path).
    workers : int, optional
        Local worker processes (default 2, capped by the CPUs and the number of batches).
    scheduler : str, optional
        A Dask scheduler address; the batches then run on that cluster.
    retry_failed : bool
        Run again the runs recorded as ``failed`` (default).
    progress, on_batch : optional
        A progress bar; a callback with the number of rows written so far, after each batch.
    threads : int, optional
        Runs at once per worker (default: :func:`thread_count`, the CPUs left over by the
        worker processes); threads are used for native runs only (:func:`run_batch`).
    cache : bool
        Per-worker caching of what does not change between runs (default; the rows are the
        same without it).
    """
    if scheduler:
        check_scheduler(scheduler)
    sw = sweep_path if isinstance(sweep_path, Sweep) else load_sweep(sweep_path, subset=subset)
    out = Path(out_dir)
    check_spec(out / "results.sqlite", sw.name, sw.path)  # read-only, before anything is written
    con = open_db(out / "results.sqlite")
    try:
        with exclusive(out):
            bind_spec(con, out / "results.sqlite", sw.name, sw.path)
            done = done_ids(con, retry_failed=retry_failed)
            todo = [r for r in sw.runs if r.run_id not in done]
            cpu_capped = worker_count(workers, len(todo) or 1)
            n_threads = thread_count(threads, cpu_capped, scheduler)
            jobs = batches(todo, sw.batch_size, cpu_capped, n_threads)
            n_workers = worker_count(workers, len(jobs) or 1)
            fn = functools.partial(run_batch, threads=n_threads, cache=cache)
            from adaptarm.scenario.cache import reset_worker_cache

            reset_worker_cache()  # in-process runs (one worker) start afresh; worker processes do
            stream = execute(jobs, n_workers, scheduler, fn=fn)
            bar_total = len(todo) if progress else 0
            written = _store(con, sw.name, stream, code_version(), bar_total, on_batch)
            ids = {r.run_id for r in sw.runs}
            return {
                "total": len(sw.runs),
                "new": written,
                "skipped": len(sw.runs) - len(todo),
                "workers": 0 if scheduler else n_workers,
                "threads": n_threads,
                "batches": len(jobs),
                "summary": summarize(con, sw.metrics, ids, cell_keys(sw), [r.run_id for r in sw.runs]),
            }
    finally:
        con.close()
