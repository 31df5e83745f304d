"""The command line: outputs, exit codes, one-line errors, the README example."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from adaptarm.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "adaptarm.cli", *args], capture_output=True, text=True, cwd=cwd
    )


def test_run_writes_timeseries_metrics_and_plot(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(ROOT / "scenarios/egeland-velocity.toml"), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "robot",
        "controller",
        "scenario",
        "sample_period_s",
        "duration_s",
        "max_abs_tracking_error_deg",
        "rms_tracking_error_deg",
        "peak_abs_torque_Nm",
        "parameter_names",
        "theta_true",
        "theta_hat_final",
        "estimate_within_2pct_after_s",
        "tool_position_final_m",
        "wall_time_s",
    ):
        assert key in m
    assert m["theta_hat_final"][0] == pytest.approx(2.0, abs=0.02)
    header = (out / "timeseries.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,q_rad_1") and "theta_hat" in header
    assert (out / "response.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, pattern",
    [
        (["run", "missing.toml"], r"scenario: file not found"),
        (
            ["run", "scenarios/egeland-velocity.toml", "--set", "payload.mass_kg=-1"],
            r"payload.mass_kg: must be >= 0",
        ),
        (
            ["run", "scenarios/egeland-velocity.toml", "--set", "controller.gain=1"],
            r"controller.gain: not a key of controller type 'egeland'",
        ),
        (["run", "scenarios/egeland-velocity.toml", "--set", "nonsense"], r"--set: expected key=value"),
        (
            ["run", "scenarios/egeland-velocity.toml", "--set", "simulation.duration_s=true"],
            r"expected a number",
        ),
        (["frobnicate"], r"invalid choice"),
    ],
)
def test_cli_errors_are_one_line_exit_2_no_traceback(args, pattern, tmp_path):
    proc = (
        run_cli(*args, "--out", str(tmp_path / "o"), cwd=ROOT)
        if args[0] == "run"
        else run_cli(*args, cwd=ROOT)
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert re.search(pattern, lines[0])
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_robots_lists_builtins():
    proc = run_cli("robots")
    assert proc.returncode == 0
    for name in ("puma600", "puma560", "puma560-3", "egeland3"):
        assert name in proc.stdout


def _readme_python_example() -> str:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no python example"
    return blocks[0]


def test_readme_example_runs_exactly_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    exec(compile(_readme_python_example(), "README.md", "exec"), {})


def test_readme_example_needs_only_import_adaptarm():
    imports = re.findall(r"(?m)^(?:from \S+ import .+|import .+)$", _readme_python_example())
    assert [i for i in imports if "adaptarm" in i] == ["import adaptarm"], imports
    assert all(i in ("import adaptarm", "import numpy as np") for i in imports), imports


def test_reproduce_only_egeland_writes_report(tmp_path):
    assert main(["reproduce", "--out", str(tmp_path), "--only", "egeland1987"]) == 0
    md = (tmp_path / "report.md").read_text()
    assert "Egeland (1987)" in md and "figures/egeland_figs3-6.png" in md
    assert (tmp_path / "report.html").read_text().count("data:image/png;base64,") >= 3
    assert (tmp_path / "tables" / "egeland_table.csv").is_file()


def test_module_entry_point_runs_a_good_scenario(tmp_path):
    proc = run_cli("run", str(ROOT / "scenarios/egeland-velocity.toml"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 0, proc.stderr
    assert "within 2 % from 0.415 s" in proc.stdout
