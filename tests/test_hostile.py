"""Hostile input, family by family: parser limits, timing, outputs, sweeps, databases, run folders, signals.

Each attack of :mod:`support.hostile` must exit 2 with one line on stderr, no traceback,
and nothing written outside its output folder. The sweep tests below check the engine's
promises under worker loss, SIGTERM, edited inputs and fixed failures.
"""

import json
import multiprocessing
import os
import re
import signal
import sqlite3
import stat
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from support import hostile

from adaptarm.base.errors import ConfigError
from adaptarm.output.outputs import MARKER, StagedDir
from adaptarm.scenario import loaders
from adaptarm.sim import timing
from adaptarm.sim.verdict import is_failure
from adaptarm.studies.sweep import load_sweep, read_rows, run_sweep

ROOT = Path(__file__).resolve().parents[1]
MOUNT_OK = hostile.can_mount()


@pytest.mark.parametrize("attack", hostile.ATTACKS, ids=lambda a: f"{a.family}: {a.label}")
def test_attack_is_refused_in_one_line(attack, tmp_path):
    if attack.needs_mount and not MOUNT_OK:
        pytest.skip("needs root and tmpfs mounts for read-only and full file systems")
    out = hostile.run_attack(attack, tmp_path, mount_ok=MOUNT_OK)
    assert out.verdict == "handled", f"{out.verdict}, exit {out.code}: {out.stderr.strip()[-400:]}"


def test_every_family_has_at_least_three_attacks():
    counts = Counter(a.family for a in hostile.ATTACKS)
    assert set(counts) == set(hostile.FAMILIES)
    assert min(counts.values()) >= 3, counts


def test_reliability_doc_lists_the_catalogue_counts():
    doc = (ROOT / "docs" / "reliability.md").read_text()
    for family in hostile.FAMILIES:
        n = sum(a.family == family for a in hostile.ATTACKS)
        assert f"| {family} | {n} |" in doc, f"docs/reliability.md: regenerate with `make fuzz` ({family})"


# ------------------------------------------------------------------ the bounded loader
def test_loader_refuses_depth_integers_and_size_but_accepts_real_files():
    for text in ("x = " + "[" * 50 + "]" * 50, f"x = {2**53 + 1}", "x = '" + "a" * 20_000 + "'"):
        with pytest.raises(ConfigError):
            loaders.parse_toml(text)
    assert loaders.parse_toml(f"x = {2**53}\ny = [[1, 2], [3, 4]]") == {"x": 2**53, "y": [[1, 2], [3, 4]]}
    for p in ROOT.glob("scenarios/**/*.toml"):
        loaders.read_toml(p)


# ------------------------------------------------------------------ the timing validator
def test_timing_plan_counts_samples_in_closed_form():
    p = timing.plan(duration_s=2.0, sample_period_s=1e-3, plant_step_s=2.5e-4, pre_roll_s=0.5)
    assert (p.n_log, p.n_pre, p.steps_per_sample) == (2001, 500, 4)
    # the last logged sample never lies past duration_s
    p = timing.plan(duration_s=0.0105, sample_period_s=1e-3)
    assert p.n_log == 11 and (p.n_log - 1) * p.sample_period_s <= 0.0105


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"duration_s": 1e6, "sample_period_s": 1e-4}, "simulation.duration_s"),
        ({"duration_s": 1.0, "sample_period_s": 1e-3, "pre_roll_s": 1e5}, "simulation.pre_roll_s"),
        ({"duration_s": 100.0, "sample_period_s": 1e-3, "plant_step_s": 1e-9}, "simulation.plant_step_s"),
        ({"duration_s": 1.0, "sample_period_s": 1e-3, "plant_step_s": 3e-4}, "simulation.plant_step_s"),
        ({"duration_s": 1.0, "sample_period_s": float("nan")}, "simulation.sample_period_s"),
        (
            {"duration_s": 1.0, "sample_period_s": 1e-3, "event_times_s": [("payload.drop_s", 2.0)]},
            "payload.drop_s",
        ),
    ],
)
def test_timing_plan_refuses_before_allocating(kwargs, key):
    with pytest.raises(ConfigError) as info:
        timing.plan(**kwargs)
    assert info.value.field == key


# ------------------------------------------------------------------ output folders
def test_staged_folder_is_replaced_as_one_unit_and_kept_on_failure(tmp_path):
    target = tmp_path / "run"
    with StagedDir(target) as s:
        (s.path / "a.txt").write_text("one")
    assert (target / "a.txt").read_text() == "one" and (target / MARKER).is_file()
    with pytest.raises(RuntimeError), StagedDir(target) as s:
        (s.path / "a.txt").write_text("two")
        raise RuntimeError("crash while writing")
    assert (target / "a.txt").read_text() == "one"
    with StagedDir(target) as s:
        (s.path / "b.txt").write_text("three")
    assert sorted(p.name for p in target.iterdir()) == sorted([MARKER, "b.txt"])  # no stale a.txt
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no staging folder left behind


def test_a_staging_folder_abandoned_by_a_killed_run_is_removed_by_the_next(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    abandoned = tmp_path / f".run.staging-{dead.pid}-x1"
    abandoned.mkdir()
    (abandoned / "timeseries.csv").write_text("half")
    with StagedDir(tmp_path / "run") as s:
        (s.path / "a.txt").write_text("one")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_outputs_get_the_umask_permissions(tmp_path):
    from adaptarm.cli import main

    old = os.umask(0o022)
    try:
        assert (
            main(
                [
                    "run",
                    str(ROOT / "scenarios/egeland-velocity.toml"),
                    *hostile.SHORT,
                    "--out",
                    str(tmp_path / "r"),
                ]
            )
            == 0
        )
    finally:
        os.umask(old)
    for p in (tmp_path / "r").iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p.name
    assert stat.S_IMODE((tmp_path / "r").stat().st_mode) == 0o755


def test_run_folder_is_self_contained(tmp_path, monkeypatch):
    from adaptarm.cli import main

    monkeypatch.chdir(tmp_path)
    assert (
        main(["run", str(ROOT / "scenarios/urdf-two-link.toml"), "--set", "simulation.duration_s=0.2"]) == 0
    )
    record = json.loads((tmp_path / "runs/urdf-two-link/scenario.json").read_text())
    assert Path(record["robot"]["urdf"]).is_absolute()
    assert len(record["inputs"]["robot.urdf"]["sha256"]) == 64
    monkeypatch.chdir("/")
    run = tmp_path / "runs/urdf-two-link"
    assert main(["animate", str(run), "--frames", "3"]) == 0
    assert main(["run", "--from", str(run), "--out", str(tmp_path / "again")]) == 0
    a = json.loads((run / "metrics.json").read_text())
    b = json.loads((tmp_path / "again/metrics.json").read_text())
    assert a["max_abs_tracking_error_deg"] == b["max_abs_tracking_error_deg"]


# ------------------------------------------------------------------ sweeps
def _sweep_file(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "sweep.toml"
    p.write_text(body)
    return p


def test_killing_a_local_worker_mid_sweep_loses_no_run(tmp_path):
    sw = _sweep_file(
        tmp_path,
        f'base = "{ROOT}/scenarios/egeland-velocity.toml"\nbatch_size = 1\n'
        '[grid]\n"payload.mass_kg" = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]\n"simulation.duration_s" = [0.3]\n',
    )
    killed = []

    def kill_one(written: int) -> None:
        if not killed:
            workers = multiprocessing.active_children()
            assert workers, "no local worker to kill"
            os.kill(workers[0].pid, signal.SIGKILL)
            killed.append(workers[0].pid)

    info = run_sweep(sw, tmp_path / "out", workers=2, on_batch=kill_one)
    assert killed
    rows = read_rows(tmp_path / "out/results.sqlite")
    assert info["new"] == 8 and len(rows) == 8 and len({r["run_id"] for r in rows}) == 8
    assert all(not is_failure(r["status"]) for r in rows)
    assert not multiprocessing.active_children()


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(x) for x in text]
    return out


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "State:\tZ" not in status


def test_sigterm_stops_a_sweep_and_no_worker_survives(tmp_path):
    sw = _sweep_file(
        tmp_path,
        f'base = "{ROOT}/scenarios/egeland-velocity.toml"\nbatch_size = 1\n'
        '[grid]\n"payload.mass_kg" = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]\n'
        '"simulation.duration_s" = [60.0]\n',
    )
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "adaptarm.cli",
            "sweep",
            str(sw),
            "--out",
            str(tmp_path / "out"),
            "--workers",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    workers: list[int] = []
    deadline = time.time() + 60
    while time.time() < deadline and len(workers) < 2:
        workers = [c for c in _children(proc.pid) if _alive(c)]
        time.sleep(0.05)
    assert workers, "the sweep started no worker"
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    time.sleep(5.0)
    assert [w for w in workers if _alive(w)] == []
    if proc.returncode == 0:
        pytest.skip("the sweep finished before SIGTERM arrived")
    assert proc.returncode == 143, err
    assert "interrupted" in err and "Traceback" not in err


def test_editing_the_urdf_reruns_exactly_the_runs_that_read_it(tmp_path):
    (tmp_path / "urdf").mkdir()
    urdf = tmp_path / "urdf/two_link.urdf"
    urdf.write_text((ROOT / "scenarios/urdf/two_link.urdf").read_text())
    (tmp_path / "arm.toml").write_text((ROOT / "scenarios/urdf-two-link.toml").read_text())
    sw = _sweep_file(
        tmp_path,
        'base = ["arm.toml", "' + str(ROOT / "scenarios/egeland-velocity.toml") + '"]\n'
        '[grid]\n"payload.mass_kg" = [0.5, 1.0]\n"simulation.duration_s" = [0.1]\n',
    )
    assert run_sweep(sw, tmp_path / "out", workers=1)["new"] == 4
    urdf.write_text(urdf.read_text().replace('mass value="2.0"', 'mass value="2.2"'))
    again = run_sweep(sw, tmp_path / "out", workers=1)
    assert (again["new"], again["skipped"]) == (2, 2)
    assert again["summary"]["other_rows"] == 2 and sum(again["summary"]["status"].values()) == 4


def test_fixing_a_failing_runs_cause_reruns_it_on_resume(tmp_path, monkeypatch):
    import adaptarm.scenario.build

    real_run = adaptarm.scenario.build.run

    def flaky(sc, **kwargs):
        if sc.payload.mass_kg == 2.0:
            raise RuntimeError("injected failure")
        return real_run(sc, **kwargs)

    sw = _sweep_file(
        tmp_path,
        f'base = "{ROOT}/scenarios/egeland-velocity.toml"\n[grid]\n"payload.mass_kg" = [1.0, 2.0]\n'
        '"simulation.duration_s" = [0.1]\n',
    )
    monkeypatch.setattr(adaptarm.scenario.build, "run", flaky)
    first = run_sweep(sw, tmp_path / "out", workers=1)
    assert first["summary"]["status"] == {
        "torque_limited": 1,
        "failed": 1,
    }  # egeland-velocity: joint 3 at the start
    assert "injected failure" in first["summary"]["first_failure"]
    assert run_sweep(sw, tmp_path / "out", workers=1, retry_failed=False)["new"] == 0
    monkeypatch.setattr(adaptarm.scenario.build, "run", real_run)
    fixed = run_sweep(sw, tmp_path / "out", workers=1)
    assert (fixed["new"], fixed["skipped"]) == (1, 1)
    assert fixed["summary"]["status"] == {"torque_limited": 2}


def test_a_sweep_with_failed_runs_exits_non_zero_with_the_first_message(tmp_path, monkeypatch, capsys):
    import adaptarm.scenario.build
    from adaptarm.cli import main

    def broken(sc, **kwargs):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(adaptarm.scenario.build, "run", broken)
    sw = _sweep_file(tmp_path, f'base = "{ROOT}/scenarios/egeland-velocity.toml"\n')
    assert main(["sweep", str(sw), "--out", str(tmp_path / "out"), "--workers", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1 of 1 runs failed; first: RuntimeError: injected failure" in err[0]


def test_two_sweeps_on_one_folder_do_not_run_at_once(tmp_path):
    from adaptarm.studies.sweep.store import exclusive

    (tmp_path / "out").mkdir()
    sw = _sweep_file(tmp_path, f'base = "{ROOT}/scenarios/egeland-velocity.toml"\n')
    with exclusive(tmp_path / "out"), pytest.raises(ConfigError, match="another sweep is running"):
        run_sweep(sw, tmp_path / "out", workers=1)


def test_worker_count_is_capped_by_batches_and_cpus(tmp_path):
    sw = _sweep_file(
        tmp_path,
        f'base = "{ROOT}/scenarios/egeland-velocity.toml"\n[grid]\n"payload.mass_kg" = [1.0, 2.0]\n'
        '"simulation.duration_s" = [0.05]\n',
    )
    info = run_sweep(sw, tmp_path / "out", workers=10_000)
    assert info["workers"] <= min(2, os.cpu_count() or 1)
    assert len(load_sweep(sw).runs) == 2


def test_a_database_from_an_older_adaptarm_is_adopted(tmp_path):
    from adaptarm.studies.sweep.store import APPLICATION_ID, SCHEMA

    (tmp_path / "out").mkdir()
    con = sqlite3.connect(tmp_path / "out/results.sqlite")
    con.executescript(SCHEMA)
    con.close()
    sw = _sweep_file(
        tmp_path,
        f'base = "{ROOT}/scenarios/egeland-velocity.toml"\n[grid]\n"simulation.duration_s" = [0.05]\n',
    )
    assert run_sweep(sw, tmp_path / "out", workers=1)["new"] == 1
    con = sqlite3.connect(tmp_path / "out/results.sqlite")
    assert con.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    con.close()


# ------------------------------------------------------------------ round three: the roots
def test_no_output_is_an_input_through_links_and_dotdot(tmp_path):
    from adaptarm.output.outputs import check_apart

    src = tmp_path / "s.toml"
    src.write_text("x = 1\n")
    (tmp_path / "link.csv").symlink_to(src)
    os.link(src, tmp_path / "hard.csv")
    (tmp_path / "sub").mkdir()
    for out in ("s.toml", "link.csv", "hard.csv", "sub/../s.toml"):
        with pytest.raises(ConfigError, match="is the input SCENARIO"):
            check_apart({"SCENARIO": src}, {"--log": tmp_path / out})
    with pytest.raises(ConfigError, match="replaced as a whole"):
        check_apart({"SCENARIO": src}, {}, {"--out": tmp_path})
    with pytest.raises(ConfigError, match="also the output"):
        check_apart({}, {"--log": tmp_path / "d"}, {"--out": tmp_path / "d"})
    with pytest.raises(ConfigError, match="inside the output"):
        check_apart({}, {"--log": tmp_path / "d" / "log.csv"}, {"--out": tmp_path / "d"})
    check_apart({"SCENARIO": src}, {"--log": tmp_path / "log.csv"}, {"--out": tmp_path / "run"})
    assert src.read_text() == "x = 1\n"


def test_gravity_torque_without_data_equals_pinocchio_rnea():
    import numpy as np
    import pinocchio as pin

    from adaptarm.model import robots
    from adaptarm.model.robots.urdf import load_urdf_model
    from adaptarm.tools.inspection import gravity_torque

    models = [robots.get(name).model for name in ("puma560", "ur5", "panda", "egeland3")]
    models.append(load_urdf_model(ROOT / "scenarios/urdf/two_link.urdf")[0])
    rng = np.random.default_rng(25)
    for model in models:
        for _ in range(3):
            q = rng.uniform(-1.5, 1.5, model.nq)
            expected = pin.computeGeneralizedGravity(model, model.createData(), q)
            np.testing.assert_allclose(gravity_torque(model, q), expected, rtol=1e-12, atol=1e-9)
        # linear in gravity: no gravity, no torque
        model = pin.Model(model)
        model.gravity = pin.Motion.Zero()
        assert np.allclose(gravity_torque(model, np.zeros(model.nq)), 0.0)


def test_inspect_of_a_1000_link_chain_stays_under_500_mb(tmp_path):
    from support.hostile_round3 import _chain

    urdf = tmp_path / "chain.urdf"
    urdf.write_text(_chain(1000))
    # The child reports its own peak: RUSAGE_CHILDREN is the largest of every child this test
    # process has waited for (and on Linux a child inherits its parent's mark across
    # vfork + exec), so it read 536 MB once after a larger child elsewhere in the suite.
    code = (
        "import resource, sys\n"
        "from adaptarm.cli import main\n"
        "rc = main(['inspect', sys.argv[1]])\n"
        "try:\n"
        "    kib = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM:'))\n"
        "except (OSError, StopIteration):\n"
        "    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "print('peak_kib', kib, file=sys.stderr)\n"
        "sys.exit(rc)\n"
    )
    res = subprocess.run([sys.executable, "-c", code, str(urdf)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-500:]
    assert "joints (1000 coordinates)" in res.stdout
    peak_mb = int(res.stderr.rsplit("peak_kib", 1)[1].split()[0]) / 1024
    assert peak_mb < 500, peak_mb


def test_a_closed_stdout_pipe_ends_quietly(tmp_path):
    from support.hostile_round3 import _chain

    urdf = tmp_path / "chain.urdf"
    urdf.write_text(_chain(1500))  # a report far beyond the pipe's buffer
    proc = subprocess.Popen(
        [sys.executable, "-m", "adaptarm.cli", "inspect", str(urdf)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.readline()
    proc.stdout.close()  # `| head -1`
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) in (0, 141)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err


def test_physical_keys_carry_magnitude_bounds_with_units():
    from adaptarm.scenario import scenarios

    for dotted, value, unit in (
        ("payload.mass_kg", 1e300, "kg"),
        ("robot.gravity_m_s2", 1e300, "m/s^2"),
        ("payload.com_m", [1e300, 0.0, 0.0], "m"),
        ("payload.inertia_kgm2", [1e300, 1.0, 1.0, 0.0, 0.0, 0.0], "kg m^2"),
        ("measurement.position_resolution_rad", 1e300, "rad"),
        ("robot.torque_limits_Nm", [1e300, 1.0, 1.0], "N m"),
    ):
        pattern = rf"must be <= .* {re.escape(unit)}, got 1e\+300 {re.escape(unit)}"
        with pytest.raises(ConfigError, match=pattern) as info:
            scenarios.load(ROOT / "scenarios/egeland-velocity.toml", {dotted: value})
        assert info.value.field.startswith(dotted)
    ok = scenarios.load(ROOT / "scenarios/egeland-velocity.toml", {"payload.mass_kg": 50.0})
    assert ok.payload.mass_kg == 50.0


def test_no_number_is_printed_digit_by_digit():
    err = ConfigError("x", f"got {1e308:.2f} deg and {-1e200:f}")
    assert "1e+308" in str(err) and "-1e+200" in str(err) and len(str(err)) < 60


def test_excite_egeland3_with_defaults_moves_every_joint(tmp_path):
    import numpy as np

    from adaptarm.cli import main
    from adaptarm.model.trajectories import read_trajectory

    out = tmp_path / "e.csv"
    assert main(["excite", "egeland3", "--out", str(out), "--iterations", "3", "--duration-s", "5"]) == 0
    tr = read_trajectory(out, 3)
    q = tr.sample_many(np.linspace(0.0, 5.0, 501))[0]
    assert np.all(np.ptp(q, axis=0) > 1e-3)  # no all-zero (or frozen) joint


def test_a_staging_folder_of_another_target_is_removed_when_stale(tmp_path):
    stale = tmp_path / ".other.staging-1-x"  # pid 1 is alive: only the age tells
    stale.mkdir()
    old = time.time() - 2 * 3600
    os.utime(stale, (old, old))
    fresh = tmp_path / f".mine.staging-{os.getpid()}-y"
    fresh.mkdir()
    with StagedDir(tmp_path / "run") as s:
        (s.path / "a.txt").write_text("one")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["run", fresh.name])
