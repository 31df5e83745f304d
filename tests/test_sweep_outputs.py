"""Sweep outputs that mean what they say (issue 23): results.csv, the console summary, sweep.png."""

import json
from pathlib import Path

import pytest

from adaptarm.cli import main
from adaptarm.output.tables import read_csv
from adaptarm.studies.sweep import load_sweep, run_sweep
from adaptarm.studies.sweep.store import flat_metrics, summary_names

ROOT = Path(__file__).resolve().parents[1]


def _base(tmp_path: Path) -> Path:
    """egeland-velocity shortened to 0.8 s (its joint 3 exceeds its torque limit at the start)."""
    text = (ROOT / "scenarios" / "egeland-velocity.toml").read_text()
    text = text.replace("duration_s = 2.0", "duration_s = 0.8")
    assert "duration_s = 0.8" in text
    path = tmp_path / "base.toml"
    path.write_text(text)
    return path


def _spec(tmp_path: Path, body: str) -> Path:
    sw = tmp_path / "s.toml"
    sw.write_text(
        f'base = "{_base(tmp_path)}"\nmetrics = ["max_abs_tracking_error_deg", "theta_hat_final"]\n{body}'
    )
    return sw


GRID = '[grid]\n"payload.mass_kg" = [3.0, 0.5, 2.0]\n"estimator.parameters" = ["mass"]\n'


@pytest.fixture(scope="module")
def grid_only(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("grid")
    sw = _spec(tmp, GRID)
    info = run_sweep(sw, tmp / "out", workers=1)
    return sw, tmp / "out", info


def test_results_csv_has_one_wall_time_plain_values_named_vectors_and_spec_order(grid_only, capsys):
    sw, out, _ = grid_only
    assert main(["sweep-report", str(out), "--sweep", str(sw)]) == 0
    head, rows = read_csv(out / "results.csv")
    assert head.count("wall_time_s") == 1
    col = {h: i for i, h in enumerate(head)}
    assert [r[col["estimator.parameters"]] for r in rows] == ["mass"] * 3  # no literal quotes
    assert [float(r[col["payload.mass_kg"]]) for r in rows] == [3.0, 0.5, 2.0]  # the spec's order
    assert [r[col["run_id"]] for r in rows] == [r.run_id for r in load_sweep(sw).runs]
    assert "max_abs_tracking_error_deg" not in head  # a vector is never silently reduced
    for j in (1, 2, 3):
        assert f"max_abs_tracking_error_deg_{j}" in head
    for r in rows:
        per_joint = [float(r[col[f"max_abs_tracking_error_deg_{j}"]]) for j in (1, 2, 3)]
        assert float(r[col["max_abs_tracking_error_deg_max"]]) == max(per_joint)
    assert "theta_hat_final_1" in head and "theta_hat_final_max" not in head  # signed: no max
    assert all(r[col["status"]] == "torque_limited" and "torque_limited" in r[col["flags"]] for r in rows)


def test_the_summary_is_per_grid_cell_with_status_and_flag_counts(grid_only, capsys):
    sw, out, info = grid_only
    s = info["summary"]
    assert s["status"] == {"torque_limited": 3} and s["flags"] == {"torque_limited": 3}
    assert [c["cell"]["payload.mass_kg"] for c in s["cells"]] == [3.0, 0.5, 2.0]
    for c in s["cells"]:  # one run per cell: a value, never a distribution across masses
        assert c["runs"] == 1
        assert set(c["metrics"]["theta_hat_final_1"]) == {"value", "n"}
    assert main(["sweep", str(sw), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "status: torque_limited 3" in text and "flags: torque_limited 3" in text
    assert "payload.mass_kg=0.5, estimator.parameters=mass (1 run): max_abs_tracking_error_deg_max" in text
    assert "p5" not in text and '"mass"' not in text
    assert main(["sweep-report", str(out), "--sweep", str(sw)]) == 0
    legend = (out / "sweep_legend.txt").read_text()
    assert "5-95 %" not in legend and "one run per point" in legend  # no empty bands


def test_monte_carlo_axes_give_distributions_within_each_cell(tmp_path, capsys):
    body = (
        GRID
        + '[random]\nsamples = 3\nseed = 1\n[random.axes]\n"simulation.seed" = { integers = [0, 1000] }\n'
    )
    body += '"measurement.velocity_noise_std_rad_s" = { loguniform = [1e-5, 1e-3] }\n'
    sw = _spec(tmp_path, body)
    s = run_sweep(sw, tmp_path / "out", workers=1)["summary"]
    assert len(s["cells"]) == 3 and all(c["runs"] == 3 for c in s["cells"])
    for c in s["cells"]:
        st = c["metrics"]["theta_hat_final_1"]
        assert st["n"] == 3 and st["p5"] <= st["p50"] <= st["p95"]
        assert abs(st["p50"] - c["cell"]["payload.mass_kg"]) < 0.05 * c["cell"]["payload.mass_kg"]
    assert main(["sweep-report", str(tmp_path / "out"), "--sweep", str(sw)]) == 0
    legend = (tmp_path / "out" / "sweep_legend.txt").read_text()
    assert "5-95 % (n >= 3)" in legend


def test_flat_metrics_and_summary_names():
    m = {
        "max_abs_tracking_error_deg": [1.0, 3.0],
        "theta_hat_final": [-1.0, 2.0],
        "wall_time_s": 9.0,
        "torque_limited": True,
        "samples": 5,
    }
    f = flat_metrics(m)
    assert f == {
        "max_abs_tracking_error_deg_1": 1.0,
        "max_abs_tracking_error_deg_2": 3.0,
        "max_abs_tracking_error_deg_max": 3.0,
        "theta_hat_final_1": -1.0,
        "theta_hat_final_2": 2.0,
        "samples": 5.0,
    }
    names = summary_names(["max_abs_tracking_error_deg", "theta_hat_final", "samples"], [m])
    assert names == ["max_abs_tracking_error_deg_max", "theta_hat_final_1", "theta_hat_final_2", "samples"]


def test_the_summary_flattens_only_the_metrics_it_names_and_gets_the_same_columns():
    from adaptarm.studies.sweep.store import _summarised

    rows = [
        {
            "rms_torque": 1.0,
            "rms_torque_Nm": [2.0, 5.0],
            "max_abs_tracking_error_deg": [1.0, 3.0],
            "theta_hat_final": [-1.0, 2.0],
            "samples": 5,
            "status": "ok",
            "peak_abs_torque_Nm": [4.0, 1.0],
        },
        {"rms_torque": 2.0, "rms_torque_Nm": [1.0, 1.0], "samples": 6},
    ]
    for metrics in (
        ["rms_torque"],
        ["rms_torque_Nm"],
        ["rms_torque_Nm_max", "max_abs_tracking_error_deg_2"],
        ["theta_hat_final", "samples", "status"],
        ["missing", "rms"],
    ):
        wanted = [_summarised(m, metrics) for m in rows]
        names = summary_names(metrics, rows)
        assert summary_names(metrics, wanted) == names, metrics
        for m, w in zip(rows, wanted, strict=True):
            full, part = flat_metrics(m), flat_metrics(w)
            assert {k: full.get(k) for k in names} == {k: part.get(k) for k in names}


def test_an_unknown_report_metric_names_the_vector_columns(grid_only, capsys):
    sw, out, _ = grid_only
    assert main(["sweep-report", str(out), "--metric", "max_abs_tracking_error_deg"]) == 2
    err = capsys.readouterr().err
    assert "max_abs_tracking_error_deg_max" in err and json.dumps("x") not in err


def test_a_sweep_whose_runs_log_no_sample_reports_why_it_has_no_values(tmp_path, capsys):
    # Each run diverges in its pre-roll (an absurd position gain): its metrics are None. The
    # report used to say "no column" of a metric every run has, sending the user after a typo.
    sw = _spec(
        tmp_path,
        '[grid]\n"controller.kp_per_s2" = [1e12, 1e13]\n"simulation.pre_roll_s" = [0.5]\n',
    )
    info = run_sweep(sw, tmp_path / "out", workers=1)
    assert info["new"] == 2 and info["summary"]["status"] == {"diverged": 2}
    assert main(["sweep-report", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no run has a value" in err and "diverged 2" in err, err
    assert not (tmp_path / "out" / "results.csv").exists()
    assert main(["sweep-report", str(tmp_path / "out"), "--metric", "no_such_metric"]) == 2
    assert "no column 'no_such_metric'" in capsys.readouterr().err
