"""A wheel installed outside the checkout finds its shipped scenarios and gives the same leaderboard."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from adaptarm.output.tables import read_csv

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """``pip install --no-deps`` of a wheel built from this checkout into a bare folder."""
    tmp = tmp_path_factory.mktemp("wheel")
    pip = [sys.executable, "-m", "pip"]
    subprocess.run([*pip, "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(ROOT)], check=True)
    wheel = next((tmp / "dist").glob("adaptarm-*.whl"))
    subprocess.run(
        [*pip, "install", "--no-deps", "-q", "--target", str(tmp / "site"), str(wheel)], check=True
    )
    return tmp / "site"


def _adaptarm(site: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(site))
    code = "import sys, adaptarm.cli; assert adaptarm.cli.__file__.startswith(sys.argv[1]); sys.exit(adaptarm.cli.main(sys.argv[2:]))"
    return subprocess.run(
        [sys.executable, "-c", code, str(site), *args], cwd=cwd, env=env, capture_output=True, text=True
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
    assert root_modules <= {"__init__.py", "__main__.py", "cli.py"}, root_modules
    folders = {p.name for p in pkg.iterdir() if p.is_dir() and p.name != "__pycache__"}
    layers = {"base", "output", "model", "control", "sim", "scenario", "identification", "studies", "tools"}
    assert folders == layers, folders ^ layers
