"""Speed-up of 2 local sweep workers over 1 (a benchmark, not a test).

    .venv/bin/python benchmarks/sweep_speedup.py [--json FILE]

Runs the same 48-run sweep (Kim & Shin step scenario over payload mass) with 1 and with 2
worker processes into fresh folders, five times back to back, and prints the wall times,
the ratio of the best times and the median of the five paired ratios (the headline figure,
the most robust to the drifting load of a shared machine).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from adaptarm.studies.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 5


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json")
    args = ap.parse_args()
    masses = [round(0.1 * i, 2) for i in range(48)]
    with tempfile.TemporaryDirectory() as tmp:
        sw = Path(tmp) / "bench.toml"
        sw.write_text(
            f'name = "speedup"\nbase = "{ROOT}/scenarios/kim-shin-step.toml"\nbatch_size = 3\n'
            f'[grid]\n"payload.mass_kg" = {masses}\n'
        )
        times: dict[int, list[float]] = {1: [], 2: []}
        for rep in range(REPEATS):  # this machine's timing is noisy: pair and repeat
            for workers in (1, 2):
                t0 = time.perf_counter()
                info = run_sweep(sw, Path(tmp) / f"w{workers}-{rep}", workers=workers)
                times[workers].append(time.perf_counter() - t0)
                assert info["new"] == len(masses)
    best1, best2 = min(times[1]), min(times[2])
    paired = sorted(a / b for a, b in zip(times[1], times[2], strict=True))  # back-to-back pairs
    result = {
        "runs": len(masses),
        "repeats": REPEATS,
        "wall_s_1_worker": times[1],
        "wall_s_2_workers": times[2],
        "best_1_worker_s": best1,
        "best_2_workers_s": best2,
        "speedup_of_best": best1 / best2,
        "paired_speedups": paired,
        "speedup": paired[len(paired) // 2],
    }
    print(json.dumps(result, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
