"""Tune the comparison controllers once, on scenarios/compare/tuning.toml (not in the matrix).

Prints, for each candidate gain, the RMS tracking error, the peak torque and (for the
estimating controllers) when the estimate enters and stays in the 2 % band. Each controller
is the ``controller`` case of sweeps/compare.toml (its tuned settings file, through the
scenario loader and the controller registry, exactly as ``adaptarm compare`` builds it), with
one key changed. The chosen gains are recorded in scenarios/compare/*.toml; docs/compare.md
states the rule.

    .venv/bin/python benchmarks/tune_compare.py [CONTROLLER ...]
"""

from __future__ import annotations

import sys

import numpy as np

from adaptarm.output.paths import scenario_dir, sweep_dir
from adaptarm.scenario import build, scenarios
from adaptarm.sim.metrics import rms_over_columns
from adaptarm.studies.sweep import parse_sweep

# controller case -> (key, candidates, derived key: value from the candidate)
GRID = {
    "pd_gravity": (
        "controller.kp_Nm_per_rad",
        [500.0, 1000.0, 2000.0, 4000.0],
        {"controller.kd_Nms_per_rad": lambda kp: 2 * np.sqrt(kp)},  # keep the damping ratio
    ),
    "slotine_li": ("estimator.gamma", [0.5, 1.0, 2.0, 5.0, 10.0], {}),
    "craig_hsu_sastry": ("estimator.gamma", [0.5, 1.0, 2.0, 5.0, 10.0], {}),
    "egeland": ("estimator.V", [1e-5, 1e-4, 1e-3], {}),
    "egeland+rls": ("estimator.forgetting", [0.99, 0.999, 0.9999, 1.0], {}),
}


def main(only: list[str]) -> None:
    controllers = parse_sweep(sweep_dir() / "compare.toml").cases["controller"]
    tuning = scenario_dir() / "compare" / "tuning.toml"
    for ctrl, (key, values, derived) in GRID.items():
        if only and ctrl not in only:
            continue
        for v in values:
            overrides = controllers[ctrl] | {key: v} | {k: f(v) for k, f in derived.items()}
            res = build.run(scenarios.load(tuning, overrides))
            m = res.metrics()
            print(
                f"{ctrl:18s} {key} = {v:<8g} status {res.status:8s} "
                f"RMS error {rms_over_columns(m['rms_tracking_error_deg']):.4f} deg, "
                f"peak torque {max(m['peak_abs_torque_Nm'] or [0]):.1f} N m, "
                f"2 % band from {m['estimate_within_2pct_after_s']}"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
