"""A CLI as light as the core: no heavy import before it is needed, streamed time-series files.

Speed itself is measured by ``adaptarm bench`` (the ``cli`` and ``memory`` rows), not here:
these tests check the mechanisms (which modules a command imports, byte-identical files).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from adaptarm.output import tables
from adaptarm.output.tables import csv_text, write_numeric_csv

SCENARIO = """\
name = "light"
[robot]
name = "puma560"
[payload]
mass_kg = 1.0
[reference]
type = "sines"
[controller]
type = "computed_torque"
[simulation]
duration_s = 0.2
sample_period_s = 0.001
plant_step_s = 0.001
"""

HEAVY = ("scipy", "matplotlib", "dask", "mujoco", "pyarrow")


def _imported_modules(args: list[str], cwd: Path) -> tuple[subprocess.CompletedProcess, set[str]]:
    """Run the CLI under ``-X importtime``; the top-level packages it imported."""
    res = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "adaptarm.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
    )
    mods = set()
    for line in res.stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            mods.add(line.rsplit("|", 1)[1].strip().split(".")[0])
    return res, mods


def test_a_run_without_plot_imports_no_scipy_and_no_matplotlib(tmp_path):
    (tmp_path / "s.toml").write_text(SCENARIO)
    res, mods = _imported_modules(["run", "s.toml", "--out", "r", "--no-plot"], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "numpy" in mods and "pinocchio" in mods  # the counter sees imports
    assert not mods & set(HEAVY), mods & set(HEAVY)
    assert not (tmp_path / "r" / "response.png").exists()
    assert (tmp_path / "r" / "timeseries.csv").is_file()


def test_a_run_with_plot_imports_matplotlib_but_not_pyplot(tmp_path):
    (tmp_path / "s.toml").write_text(SCENARIO)
    res, mods = _imported_modules(["run", "s.toml", "--out", "r"], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "matplotlib" in mods and "scipy" not in mods
    assert "matplotlib.pyplot" not in res.stderr
    assert (tmp_path / "r" / "response.png").stat().st_size > 1000


def test_cli_help_imports_nothing_heavy(tmp_path):
    res, mods = _imported_modules(["--help"], tmp_path)
    assert res.returncode == 0
    assert not mods & {*HEAVY, "pinocchio", "numpy"}, mods


@pytest.mark.parametrize("chunk", [1, 3, 1024])
def test_the_streamed_csv_has_the_bytes_of_the_cell_by_cell_writer(tmp_path, monkeypatch, chunk):
    monkeypatch.setattr(tables, "CHUNK_ROWS", chunk)
    rng = np.random.default_rng(7)
    a = rng.standard_normal((10, 3)) * 10.0 ** rng.integers(-12, 12, (10, 3))
    a[1, 1], a[2, 0], a[3, 2], a[4, 1], a[5, 0] = np.nan, np.inf, -np.inf, -0.0, 1e300
    t = np.arange(10) * 1e-3
    header = ["t_s", "a_1", "a_2", "a_3"]
    path = write_numeric_csv(tmp_path / "x.csv", header, [t, a])
    table = np.column_stack([t, a])
    assert path.read_bytes() == csv_text(header, ([f"{x:.10g}" for x in r] for r in table)).encode()
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left


def test_the_streamed_csv_refuses_a_header_of_the_wrong_width(tmp_path):
    with pytest.raises(ValueError, match="2 column names for 3 columns"):
        write_numeric_csv(tmp_path / "x.csv", ["a", "b"], [np.zeros((4, 3))])
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def short_result():
    import adaptarm

    return adaptarm.run(adaptarm.load_scenario(_scenario_file()))


def _scenario_file() -> Path:
    import tempfile

    d = Path(tempfile.mkdtemp())
    (d / "s.toml").write_text(SCENARIO)
    return d / "s.toml"


def test_csv_npz_and_parquet_hold_the_same_table(short_result, tmp_path):
    names, table = short_result.columns()
    csv_path = short_result.write_timeseries(tmp_path / "t.csv", "csv")
    assert csv_path.read_text() == short_result.to_csv()
    with np.load(short_result.write_timeseries(tmp_path / "t.npz", "npz")) as z:
        assert list(z.files) == names
        np.testing.assert_array_equal(np.column_stack([z[n] for n in names]), table)
    import pyarrow.parquet as pq

    pt = pq.read_table(short_result.write_timeseries(tmp_path / "t.parquet", "parquet"))
    assert pt.column_names == names
    np.testing.assert_array_equal(np.column_stack([pt[n].to_numpy() for n in names]), table)


def test_an_unknown_series_format_is_a_one_line_error(short_result, tmp_path):
    from adaptarm.base.errors import ConfigError

    with pytest.raises(ConfigError, match="--format: must be one of csv, npz, parquet"):
        short_result.write_timeseries(tmp_path / "t.xlsx", "xlsx")
    assert not list(tmp_path.iterdir())


def test_run_format_npz_writes_the_archive(tmp_path):
    (tmp_path / "s.toml").write_text(SCENARIO)
    res = subprocess.run(
        [sys.executable, "-m", "adaptarm.cli", "run", "s.toml", "--out", "r", "--format", "npz", "--no-plot"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (tmp_path / "r").iterdir() if not p.name.startswith(".")) == [
        "metrics.json",
        "scenario.json",
        "timeseries.npz",
    ]
    assert "wrote r/timeseries.npz, metrics.json" in res.stdout
