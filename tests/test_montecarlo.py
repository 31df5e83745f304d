"""``adaptarm bench --montecarlo``: the payload Monte Carlo is an ordinary sweep, stored per run.

The 10,000-run wall time is a benchmark (docs/performance.md); here a small study checks the
mechanism: every sample runs once, its estimate is stored, and the row reports the floor.
"""

import json
import sqlite3

from adaptarm.cli import main
from adaptarm.studies.montecarlo import montecarlo


def test_a_small_montecarlo_stores_every_run_and_its_estimate(tmp_path):
    row = montecarlo(runs=6, workers=1, folder=tmp_path)
    assert row["runs"] == row["new"] == 6 and sum(row["status_counts"].values()) == 6
    assert row["floor_bound_runs_per_s"] > 0 and row["runs_per_s"] > 0 and row["goal_met"] is False
    con = sqlite3.connect(tmp_path / "out" / "results.sqlite")
    masses, estimates = [], []
    for params, metrics in con.execute("SELECT params_json, metrics_json FROM runs"):
        p, m = json.loads(params), json.loads(metrics)
        masses.append(p["payload.mass_kg"])
        estimates.append(m["theta_hat_final"][0])
        assert -0.05 <= min(p["payload.com_m"]) and max(p["payload.com_m"]) <= 0.05
    assert len(masses) == 6 and all(0.0 <= m <= 5.0 for m in masses)
    # the estimate follows the sampled load (the centre-of-mass offset biases it a little)
    assert max(abs(e - m) for e, m in zip(estimates, masses, strict=True)) < 0.5


def test_bench_montecarlo_writes_its_json_row(tmp_path, capsys):
    out = tmp_path / "mc.json"
    assert main(["bench", "--montecarlo", "--runs", "4", "--json", str(out)]) == 0
    row = json.loads(out.read_text())["montecarlo"]
    assert set(row) >= {"runs", "wall_s", "runs_per_s", "floor_bound_runs_per_s"}
    assert "goal 300 s not met" in capsys.readouterr().out
