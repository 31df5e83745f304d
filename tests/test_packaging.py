"""A wheel installed outside the checkout finds its shipped scenarios and gives the same leaderboard."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support.layers import layer_folders

from adaptarm.output.tables import read_csv

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """``pip wheel .`` of this checkout: the Python package and its compiled core in one wheel.

    Not build-isolated, so that it reuses the checkout's persistent build/ folder (only what
    changed is recompiled) and the pin wheel the tests run on.
    """
    dist = tmp_path_factory.mktemp("dist")
    pip = [sys.executable, "-m", "pip"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(ROOT)], check=True
    )
    return next(dist.glob("adaptarm-*.whl"))


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh virtual environment outside the checkout, with the wheel and its dependencies."""
    env = tmp_path_factory.mktemp("venv") / "env"
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True)
    subprocess.run([str(env / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)], check=True)
    return env


@pytest.fixture(scope="module")
def installed(venv) -> Path:
    """The site-packages folder of the fresh environment."""
    return next((venv / "lib").glob("python3*/site-packages"))


def _adaptarm(site: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    python = site.parents[2] / "bin" / "python"
    code = "import sys, adaptarm.cli; assert adaptarm.cli.__file__.startswith(sys.argv[1]); sys.exit(adaptarm.cli.main(sys.argv[2:]))"
    return subprocess.run(
        [str(python), "-c", code, str(site), *args], cwd=cwd, env=env, capture_output=True, text=True
    )


def test_the_wheel_carries_the_shipped_scenarios_and_sweeps(installed):
    data = installed / "adaptarm" / "output" / "data"
    shipped = {
        p.relative_to(ROOT)
        for d in ("scenarios", "sweeps")
        for p in (ROOT / d).rglob("*")
        if p.suffix in (".toml", ".urdf")
    }
    packaged = {p.relative_to(data) for p in data.rglob("*") if p.is_file()}
    assert shipped == packaged


def test_installed_compare_quick_equals_the_checkout(installed, tmp_path, compare_quick):
    res = _adaptarm(installed, "compare", "--quick", "--workers", "1", "--out", "x", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    head, rows = read_csv(tmp_path / "x" / "leaderboard.csv")
    head2, rows2 = read_csv(compare_quick[1] / "leaderboard.csv")
    timing = head.index("step_median_us")
    strip = [[c for i, c in enumerate(r) if i != timing] for r in rows]
    strip2 = [[c for i, c in enumerate(r) if i != timing] for r in rows2]
    assert head == head2 and strip == strip2
    assert all(r[head.index("status")] in ("ok", "torque_limited", "estimate_unsettled") for r in rows)


def test_installed_reproduce_finds_its_scenarios(installed, tmp_path):
    res = _adaptarm(installed, "reproduce", "--only", "egeland1987", "--out", "results", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "results" / "tables" / "egeland_table.csv").is_file()


def test_the_installed_wheel_loads_the_vendored_iiwa14(installed, tmp_path):
    res = _adaptarm(installed, "inspect", "iiwa14", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "robot iiwa14 (drake 1.20.0 (PyPI wheel)" in res.stdout  # adaptarm is imported from the wheel
    assert "total mass: 30.61 kg" in res.stdout and "rated payload: 14 kg" in res.stdout


TEST_TOOLING = ("hostile", "reliability", "arm_acceptance", "apidoc")


def test_the_wheel_ships_no_test_tooling_and_a_layered_root(installed):
    pkg = installed / "adaptarm"
    stems = {p.stem for p in pkg.rglob("*.py")}
    assert not stems & set(TEST_TOOLING), stems & set(TEST_TOOLING)
    assert (pkg / "py.typed").is_file()
    root_modules = {p.name for p in pkg.glob("*.py")}
    assert root_modules <= {"__init__.py", "__main__.py"}, root_modules
    folders = {p.name for p in pkg.iterdir() if p.is_dir() and p.name != "__pycache__"}
    layers = layer_folders()
    assert folders == layers, folders ^ layers


def test_the_wheel_carries_the_native_core_and_runs_natively_like_the_checkout(wheel, installed, tmp_path):
    from zipfile import ZipFile

    from adaptarm.cli import main

    scenario = ROOT / "scenarios" / "egeland-position.toml"
    res = _adaptarm(
        installed, "run", str(scenario), "--out", "w", "--set", "simulation.backend=native", cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr
    assert (
        main(["run", str(scenario), "--out", str(tmp_path / "c"), "--set", "simulation.backend=native"]) == 0
    )
    a = json.loads((tmp_path / "w" / "metrics.json").read_text())
    b = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert a["backend"] == b["backend"] == "native"
    volatile = ("wall_time_s", "controller_step_median_us")
    assert {k: v for k, v in a.items() if k not in volatile} == {
        k: v for k, v in b.items() if k not in volatile
    }
    assert (tmp_path / "w" / "timeseries.csv").read_bytes() == (
        tmp_path / "c" / "timeseries.csv"
    ).read_bytes()
    names = ZipFile(wheel).namelist()
    assert any(n.startswith("adaptarm_native/_core") and n.endswith(".so") for n in names)
    assert "adaptarm_native/bin/egeland_example" in names and "adaptarm/py.typed" in names


BLOCK_NATIVE = """
import sys
class _NoNative:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "adaptarm_native":
            raise ImportError("hidden for this test")
sys.meta_path.insert(0, _NoNative())
from adaptarm.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_without_the_compiled_core_runs_fall_back_to_python_and_say_so_once(tmp_path):
    scenario = ROOT / "scenarios" / "egeland-position.toml"
    res = subprocess.run(
        [sys.executable, "-c", BLOCK_NATIVE, "run", str(scenario), "--out", "r", "--no-plot"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "native extension is not installed" in ln]
    assert len(lines) == 1 and lines[0].startswith("adaptarm: warning: "), res.stderr
    assert "every run uses the python backend" in lines[0]
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["backend"] == "python" and "not installed" in m["backend_reason"]
    forced = subprocess.run(
        [
            sys.executable,
            "-c",
            BLOCK_NATIVE,
            "run",
            str(scenario),
            "--out",
            "n",
            "--set",
            "simulation.backend=native",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert (
        forced.returncode == 2
        and "simulation.backend: native: the native extension is not installed" in forced.stderr
    )
