"""Where one sweep worker's time goes per run: the native loop against the Python around it.

    .venv/bin/python benchmarks/sweep_worker_profile.py [--study montecarlo|sweep] [--runs 40]
        [--repeat 3] [--cprofile N]

Runs batches of a study's runs in this process, as a sweep worker runs them: ``montecarlo``
(default) the Monte Carlo's (Egeland p = 1 on puma560, 5 s at 1 kHz, mass and centre of mass
sampled; :mod:`adaptarm.studies.montecarlo`), ``sweep`` the sweep row's of ``adaptarm bench``
(computed torque on puma560, 5 s at 1 kHz, mass sampled; :func:`adaptarm.studies.user_costs.sweep_cost`),
with the per-worker cache off and on, interleaved, and
prints per run the thread CPU time of the whole run and of the native call (`adaptarm_native.run`),
the rest being the Python set-up, result and metrics. CPU time, not wall time, so that the
figures hold on a machine shared with other work. `--cprofile N` also prints the N most
expensive functions (by own time) of one cached batch.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
import warnings
from pathlib import Path

from adaptarm.sim import native
from adaptarm.studies import montecarlo, user_costs
from adaptarm.studies.sweep import load_sweep
from adaptarm.studies.sweep.executor import run_batch


def _write_study(root: Path, study: str, runs: int) -> Path:
    """The study's scenario and sweep files in ``root``; the sweep file's path."""
    if study == "montecarlo":
        (root / "scenario.toml").write_text(montecarlo.SCENARIO_TOML)
        (root / "montecarlo.toml").write_text(montecarlo.SWEEP_TOML.format(runs=runs))
        return root / "montecarlo.toml"
    (root / "bench-cli.toml").write_text(user_costs.SCENARIO_TOML.format(duration_s=5.0, backend="native"))
    (root / "bench-sweep.toml").write_text(user_costs.SWEEP_TOML.format(runs=runs))
    return root / "bench-sweep.toml"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--study", choices=("montecarlo", "sweep"), default="montecarlo")
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cprofile", type=int, default=0)
    args = ap.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    spent = [0.0]
    call = native._native.run  # noqa: SLF001 - the one native entry point, timed from outside

    def timed(*a):
        t0 = time.thread_time()
        try:
            return call(*a)
        finally:
            spent[0] += time.thread_time() - t0

    native._native.run = timed  # noqa: SLF001
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        runs = load_sweep(_write_study(root, args.study, args.runs + 5)).runs
        run_batch(runs[:5])  # imports and first-call costs out of the figures
        for _ in range(args.repeat):
            for cache in (False, True):
                spent[0] = 0.0
                t0 = time.thread_time()
                run_batch(runs[5:], cache=cache)
                total = (time.thread_time() - t0) / args.runs
                loop = spent[0] / args.runs
                print(
                    f"cache {'on ' if cache else 'off'}: {total * 1e3:6.2f} ms CPU per run, native loop "
                    f"{loop * 1e3:6.2f} ms, Python {(total - loop) * 1e3:5.2f} ms"
                )
        if args.cprofile:
            prof = cProfile.Profile()
            prof.enable()
            run_batch(runs[5:])
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(args.cprofile)


if __name__ == "__main__":
    main()
