"""``adaptarm bench --montecarlo``: the 10,000-run payload Monte Carlo, timed end to end.

The study is an ordinary sweep (one engine for every batch of runs): Egeland's adaptive
computed torque with p = 1 and position and velocity measured on the PUMA 560, 5 s at 1 kHz,
the payload's mass uniform in 0-5 kg and its centre of mass uniform in a 0.1 m cube around the
flange, each run's metrics and final estimate stored in SQLite, no time series. The wall time
covers the whole sweep: validation, the runs on local workers, storage and the summary.

On a shared machine the wall time says little about the code: the row also gives the CPU
seconds the worker processes and this process used (``workers_cpu_s``, ``parent_cpu_s``), so
that the wall time on free cores can be told apart from the wait for them.

The floor it is compared with is the dynamics floor: one step of the native loop cannot cost
less than 4 ``aba`` + 1 ``rnea`` (RK4 and the controller's one model call), timed in C++ in
the same process, so ``floor_bound_runs_per_s = workers / (steps * floor_step_s)``.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["SCENARIO_TOML", "SWEEP_TOML", "montecarlo"]

SCENARIO_TOML = """\
name = "mc-egeland-puma560"
[robot]
name = "puma560"
[payload]
mass_kg = 1.0
[controller]
type = "egeland"
mode = "position_velocity"
[estimator]
parameters = "mass"
theta0 = [0.0]
[reference]
type = "sines"
[measurement]
mode = "position_velocity"
[simulation]
duration_s = 5.0
sample_period_s = 0.001
plant_step_s = 0.001
"""

SWEEP_TOML = """\
name = "montecarlo"
description = "Egeland p = 1 on puma560: mass uniform 0-5 kg, centre of mass in a 0.1 m cube."
base = "scenario.toml"
metrics = ["max_abs_tracking_error_deg", "theta_hat_final", "estimate_within_2pct_after_s"]

[random]
samples = {runs}
seed = 2026

[random.axes]
"payload.mass_kg" = {{ uniform = [0.0, 5.0] }}
"payload.com_m" = {{ uniform = [[-0.05, -0.05, -0.05], [0.05, 0.05, 0.05]] }}
"""


def montecarlo(runs: int = 10_000, workers: int = 2, *, folder: str | Path | None = None) -> dict[str, Any]:
    """Run the study; returns the ``montecarlo`` row of the bench JSON.

    Parameters
    ----------
    runs : int
        Monte Carlo samples (10,000 for the headline figure).
    workers : int
        Local worker processes.
    folder : path-like, optional
        Where to keep the sweep (default: a temporary folder, removed afterwards).
    """
    from adaptarm.model import robots
    from adaptarm.sim import native
    from adaptarm.studies.sweep import run_sweep

    load0 = os.getloadavg()[0]
    cpu0 = _cpu_s()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(folder) if folder is not None else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        (root / "scenario.toml").write_text(SCENARIO_TOML)
        (root / "montecarlo.toml").write_text(SWEEP_TOML.format(runs=int(runs)))
        t0 = time.perf_counter()
        out = run_sweep(root / "montecarlo.toml", root / "out", workers=workers)
        wall = time.perf_counter() - t0
        cpu1 = _cpu_s()
        load1 = os.getloadavg()[0]
        per_run = _per_run(root / "out" / "results.sqlite")
    steps = 5000
    floor_us = native.floor_step_us(robots.get("puma560"), 20_000) if native.available() else float("nan")
    floor = workers / (steps * floor_us * 1e-6)
    free = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return per_run | {
        "floor_run_s": steps * floor_us * 1e-6,
        "workers_cpu_s": cpu1[1] - cpu0[1],
        "parent_cpu_s": cpu1[0] - cpu0[0],
        "load_1min_before": load0,
        "load_1min_after": load1,
        "runs": int(runs),
        "workers": out.get("workers", workers),
        "cpus": free,
        "wall_s": wall,
        "runs_per_s": runs / wall,
        "floor_bound_runs_per_s": floor,
        "fraction_of_floor": (runs / wall) / floor,
        "goal_s": 300.0,
        "goal_met": wall < 300.0 and runs >= 10_000,
        "new": out.get("new"),
        "status_counts": out.get("summary", {}).get("status"),
    }


def _per_run(db: Path) -> dict[str, float]:
    """Where a run's time goes: the median whole run in its worker and the median native loop in it [s]."""
    import numpy as np

    from adaptarm.studies.sweep import read_rows

    rows = read_rows(db)
    run = [r["wall_time_s"] for r in rows if r["wall_time_s"] is not None]
    loop = [r["metrics"]["wall_time_s"] for r in rows if r["metrics"].get("wall_time_s") is not None]
    median = lambda v: float(np.median(v)) if v else float("nan")  # noqa: E731
    return {"median_run_s": median(run), "median_loop_s": median(loop)}


def _cpu_s() -> tuple[float, float]:
    """CPU seconds (user + system) of this process and of its finished, reaped worker processes."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime
