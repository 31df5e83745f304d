"""Tune the comparison controllers once, on scenarios/compare/tuning.toml (not in the matrix).

Prints, for each candidate gain, the RMS tracking error, the peak torque and (for the
estimating controllers) when the estimate enters and stays in the 2 % band. The chosen
gains are recorded in scenarios/compare/*.toml; docs/compare.md states the rule.

    .venv/bin/python benchmarks/tune_compare.py
"""

from __future__ import annotations

import tomllib

import numpy as np

from adaptarm import build, scenarios
from adaptarm.paths import scenario_dir

GRID = {
    "pd_gravity": (
        "controller.kp_Nm_per_rad",
        [500.0, 1000.0, 2000.0, 4000.0],
        {"controller.kd_Nms_per_rad": None},
    ),
    "slotine_li": ("estimator.gamma", [0.5, 1.0, 2.0, 5.0, 10.0], {}),
    "craig_hsu_sastry": ("estimator.gamma", [0.5, 1.0, 2.0, 5.0, 10.0], {}),
    "egeland": ("estimator.V", [1e-5, 1e-4, 1e-3], {}),
}


def main() -> None:
    base = tomllib.loads((scenario_dir() / "compare" / "tuning.toml").read_text())
    for ctrl, (key, values, extra) in GRID.items():
        settings = tomllib.loads((scenario_dir() / "compare" / f"{ctrl}.toml").read_text())
        for v in values:
            raw = {k: dict(val) if isinstance(val, dict) else val for k, val in base.items()}
            for sec, vals in settings.items():
                raw.setdefault(sec, {}).update(vals)
            sec, name = key.split(".")
            raw[sec][name] = v
            if "controller.kd_Nms_per_rad" in extra:
                raw["controller"]["kd_Nms_per_rad"] = 2 * np.sqrt(v)  # keep the damping ratio
            sc = scenarios.from_dict(raw, source="tuning")
            res = build.run(sc)
            m = res.metrics()
            rms = float(np.degrees(np.sqrt(np.mean(res.error**2))))
            print(
                f"{ctrl:18s} {key} = {v:<8g} status {res.status:8s} RMS error {rms:.4f} deg, "
                f"peak torque {max(m['peak_abs_torque_Nm'] or [0]):.1f} N m, "
                f"2 % band from {m['estimate_within_2pct_after_s']}"
            )


if __name__ == "__main__":
    main()
