"""Wall time of the full `adaptarm compare` matrix on each backend, same machine, same run.

    .venv/bin/python benchmarks/compare_backends.py --json FILE [--workers 2]

Runs the full matrix (sweeps/compare.toml) twice, with simulation.backend = "python" and "auto" (native wherever
the controller has a native twin), and checks that the two leaderboards agree.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from pathlib import Path

from adaptarm.studies import compare

NUMERIC = ("rms_error_deg", "max_error_deg", "rms_torque_Nm", "peak_torque_Nm")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", required=True)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    warnings.filterwarnings("ignore", message=r".*published value kept.*")
    out: dict = {"workers": args.workers}
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for backend in ("python", "auto"):
            t0 = time.perf_counter()
            board = compare.run_compare(Path(tmp) / backend, workers=args.workers, backend=backend)
            rows[backend] = board.rows
            out[f"wall_s_{backend}"] = time.perf_counter() - t0
    out["runs"] = len(rows["auto"])
    worst = 0.0
    for a, b in zip(rows["python"], rows["auto"], strict=True):
        assert a["status"] == b["status"], (a, b)
        for k in NUMERIC:
            if isinstance(a.get(k), float):
                worst = max(worst, abs(a[k] - b[k]) / max(abs(a[k]), 1e-300))
    out["worst_relative_difference"] = worst
    Path(args.json).write_text(json.dumps(out, indent=2))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
