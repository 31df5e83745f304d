"""The Kim & Shin tuning log: every candidate gain set on all six cells of Tables II and III.

    .venv/bin/python benchmarks/tune_kim_shin.py

For each candidate it prints the largest ratio (our max error / the paper's) over the 18
cells, and the total variation of the joint-2 torque during the first 2 s of the step
response with each load (a measure of the gain oscillation); "diverged" if any run diverged.
"""

from __future__ import annotations

import numpy as np

from adaptarm.output.paths import scenario_path
from adaptarm.scenario import build, scenarios
from adaptarm.studies.experiments.kim_shin1983 import PAPER_TABLE2, PAPER_TABLE3

CANDIDATES = [
    {"controller.F": 100.0, "controller.M": 100.0, "controller.F_prime": 0.0, "controller.M_prime": 0.0},
    {"controller.F": 1000.0, "controller.M": 1000.0, "controller.F_prime": 0.0, "controller.M_prime": 0.0},
    {"controller.F": 2000.0, "controller.M": 2000.0, "controller.F_prime": 0.0, "controller.M_prime": 0.0},
    {"controller.F": 2000.0, "controller.M": 2000.0, "controller.F_prime": 3.0, "controller.M_prime": 3.0},
    {"controller.F": 2000.0, "controller.M": 2000.0, "controller.F_prime": 10.0, "controller.M_prime": 10.0},
    {"controller.F": 2000.0, "controller.M": 2000.0, "controller.F_prime": 20.0, "controller.M_prime": 20.0},
    {"controller.F": 2000.0, "controller.M": 2000.0, "controller.F_prime": 30.0, "controller.M_prime": 30.0},
]


def evaluate(overrides: dict) -> tuple[float, float] | None:
    worst, variation = 0.0, 0.0
    for stem, paper in (("kim-shin-step", PAPER_TABLE2), ("kim-shin-ramp", PAPER_TABLE3)):
        base = scenarios.load(scenario_path(stem), overrides)
        for m in (0.0, 2.5, 5.0):
            res = build.run(base.with_overrides({"payload.mass_kg": m}))
            if res.status != "ok":
                return None
            err = res.metrics()["max_abs_tracking_error_deg"]
            worst = max(worst, max(e / p for e, p in zip(err, paper[m], strict=True)))
            if stem == "kim-shin-step":
                early = res.t < 2.0
                variation = max(variation, float(np.abs(np.diff(res.tau[early, 1])).sum()))
    return worst, variation


def main() -> None:
    for ov in CANDIDATES:
        label = ", ".join(f"{k.split('.')[1]} = {v:g}" for k, v in ov.items())
        r = evaluate(ov)
        print(
            f"{label:50s} "
            + (
                "diverged"
                if r is None
                else f"worst ratio {r[0]:.3f}, joint-2 torque variation {r[1]:.0f} N m"
            )
        )


if __name__ == "__main__":
    main()
