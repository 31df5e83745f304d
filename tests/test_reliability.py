"""Reliability: fuzzed inputs, property-based checks on random arms, atomic outputs, a 60 s run."""

import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.reliability import counts_markdown, run_campaign

from adaptarm.base.errors import ConfigError
from adaptarm.control.controllers.baselines import SlotineLi
from adaptarm.control.controllers.computed_torque import ComputedTorque
from adaptarm.control.controllers.egeland import EgelandAdaptiveCT
from adaptarm.control.estimators.rpem import RPEMEstimator
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.regressor import PayloadRegressor
from adaptarm.model.robots.dh import DHLink, build_dh_model
from adaptarm.model.robots.robot import Robot
from adaptarm.model.trajectories import Hold, Quintic, SumOfSines
from adaptarm.output.outputs import MARKER
from adaptarm.sim.loop import simulate
from adaptarm.sim.measurement import PayloadEvent
from adaptarm.sim.verdict import STATUSES

ROOT = Path(__file__).resolve().parents[1]
DEG = np.pi / 180


# ------------------------------------------------------------------ the fuzz campaign
def test_fuzz_campaign_never_tracebacks_and_matches_the_doc():
    counts = run_campaign(n_per_category=100)
    table = counts_markdown(counts)
    for c in counts.values():
        assert c.get("traceback", 0) == 0 and c.get("nan", 0) == 0
    doc = (ROOT / "docs" / "reliability.md").read_text()
    assert table in doc, (
        "docs/reliability.md is out of date: regenerate the table with counts_markdown(run_campaign(100))"
    )


# ------------------------------------------------------------------ random arms
@st.composite
def random_arm(draw):
    n = draw(st.integers(2, 6))
    links = []
    for _ in range(n):
        m = draw(st.floats(0.5, 10.0))
        a, b, c = (draw(st.floats(0.02, 0.4)) for _ in range(3))
        links.append(
            DHLink(
                draw(st.floats(-0.5, 0.5)),
                draw(st.sampled_from([0.0, np.pi / 2, -np.pi / 2, 0.3])),
                draw(st.floats(-0.3, 0.3)),
                mass_kg=m,
                com_m=(draw(st.floats(-0.2, 0.2)), draw(st.floats(-0.1, 0.1)), draw(st.floats(-0.1, 0.1))),
                inertia_about_com_kgm2=m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b]),
                armature_kgm2=draw(st.floats(0.0, 0.5)),
            )
        )
    model, last = build_dh_model(links, name=f"random{n}")
    return Robot(
        name=f"random{n}",
        model=model,
        tool_joint_id=n,
        tool_placement=last,
        position_limits_rad=np.tile([-2 * np.pi, 2 * np.pi], (n, 1)),
        torque_limits_Nm=np.full(n, 1e3),
    )


@st.composite
def random_payload(draw):
    m = draw(st.floats(0.0, 5.0))
    a, b, c = (draw(st.floats(0.01, 0.2)) for _ in range(3))
    return Payload(
        m,
        np.array([draw(st.floats(-0.1, 0.1)) for _ in range(3)]),
        m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b]),
    )


SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(random_arm(), random_payload(), st.integers(0, 2**31 - 1))
def test_property_regressor_identity_on_random_arms(robot, payload, seed):
    rng = np.random.default_rng(seed)
    pmap = ParameterMap.for_kind("full")
    reg = PayloadRegressor(robot, pmap)
    q, qd, qdd = rng.uniform(-3, 3, robot.n), rng.normal(size=robot.n), rng.normal(size=robot.n)
    theta = pmap.theta_of(payload)
    tau0 = robot.inverse_dynamics(q, qd, qdd)
    assert robot.with_payload(payload).inverse_dynamics(q, qd, qdd) == pytest.approx(
        tau0 + reg.Y_theta(q, qd, qdd) @ theta, abs=1e-9
    )


@SETTINGS
@given(random_arm(), random_payload())
def test_property_with_payload_leaves_the_robot_unchanged(robot, payload):
    q = np.linspace(-1, 1, robot.n)
    before = (
        robot.mass_matrix(q).copy(),
        robot.gravity(q).copy(),
        [robot.model.inertias[j].toDynamicParameters().copy() for j in range(1, robot.n + 1)],
    )
    loaded = robot.with_payload(payload)
    assert robot.payload is None and loaded.payload is payload
    assert np.array_equal(robot.mass_matrix(q), before[0]) and np.array_equal(robot.gravity(q), before[1])
    for j in range(1, robot.n + 1):
        assert np.array_equal(robot.model.inertias[j].toDynamicParameters(), before[2][j - 1])


@SETTINGS
@given(random_arm(), random_payload())
def test_property_unforced_random_arm_conserves_energy(robot, payload):
    plant = robot.with_payload(payload)

    class Zero:
        name, signals = "zero", {}

        def reset(self, *a):
            self.tau = np.zeros(robot.n)

        def step(self, *a):
            return self.tau

    q0 = np.linspace(-0.5, 0.7, robot.n)
    res = simulate(
        plant,
        Zero(),
        Hold(q0),
        duration_s=0.5,
        sample_period_s=1e-3,
        plant_step_s=2.5e-4,
        qd0_rad_s=np.full(robot.n, 0.3),
    )
    e = np.array([plant.energy(q, v) for q, v in zip(res.q, res.qd, strict=True)])
    scale = max(1.0, float(np.abs(e).max()))
    assert np.abs(e - e[0]).max() / scale < 1e-7


@SETTINGS
@given(random_arm(), random_payload(), st.floats(1.0, 1e5), st.sampled_from(["ct", "egeland", "slotine"]))
def test_property_controllers_never_return_nan_silently(robot, payload, gain, kind):
    plant = robot.with_payload(payload)
    if kind == "ct":
        c = ComputedTorque(robot, kp_per_s2=gain, kd_per_s=2 * np.sqrt(gain))
    elif kind == "egeland":
        c = EgelandAdaptiveCT(
            robot,
            ParameterMap.for_kind("mass"),
            RPEMEstimator([0.0], 1.0, 0.01, 0.01),
            mode="position_velocity",
            kp_per_s2=gain,
            kd_per_s=2 * np.sqrt(gain),
        )
    else:
        c = SlotineLi(robot, ParameterMap.for_kind("mass"), gamma=gain / 100)
    ref = SumOfSines(np.zeros(robot.n), np.full(robot.n, 0.3), (0.5,))
    res = simulate(plant, c, ref, duration_s=0.3, sample_period_s=2e-3)
    if res.status != "diverged":  # the run finished: every logged value is finite
        for arr in (res.q, res.qd, res.tau, *res.signals.values()):
            assert np.all(np.isfinite(arr))
        assert "diverged" not in res.flags and res.status in STATUSES
    else:
        assert res.status == "diverged" and "diverged at t =" in res.message


def test_reference_outside_joint_limits_is_refused():
    robot = robots.get("puma600")
    ref = SumOfSines(robot.poses["flat"], np.full(3, 2.0), (0.5,))
    with pytest.raises(
        ConfigError, match="reference: leaves the joint limits: joint 3 at -45.20 deg at t = 0.232 s"
    ):
        simulate(robot, ComputedTorque(robot), ref, duration_s=2.0, sample_period_s=1e-3)


# ------------------------------------------------------------------ atomic outputs
def _complete(path: Path) -> bool:
    if path.suffix == ".json":
        json.loads(path.read_text())
        return True
    if path.suffix == ".csv":
        lines = path.read_text().split("\n")
        assert lines[-1] == ""
        width = lines[0].count(",")
        return all(line.count(",") == width for line in lines[:-1])
    if path.suffix == ".png":
        return path.read_bytes().endswith(b"IEND\xaeB`\x82")
    return True


@pytest.mark.parametrize("delay_s", [0.8, 1.2, 1.6, 2.0, 2.6])
def test_killing_adaptarm_run_leaves_only_complete_files(tmp_path, delay_s):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "adaptarm.cli",
            "run",
            str(ROOT / "scenarios/kim-shin-step.toml"),
            "--out",
            str(out),
            "--set",
            "simulation.duration_s=20",
            "--set",  # the Python loop: natively the 20 s run ends before the first kill
            "simulation.backend=python",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    time.sleep(delay_s)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if out.exists():
        for f in out.iterdir():
            if f.name == MARKER:  # a complete folder, renamed into place before the kill
                continue
            if f.name.startswith("."):  # an abandoned temporary, never a target name
                assert f.name.endswith(".tmp")
                continue
            assert _complete(f), f


def _start_sweep(out: Path, workers: str, *, sweep: Path | None = None, **popen) -> subprocess.Popen:
    """The installed console script, as a user runs it."""
    exe = Path(sys.executable).parent / "adaptarm"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "adaptarm.cli"]
    spec = sweep or ROOT / "sweeps/small.toml"
    return subprocess.Popen([*cmd, "sweep", str(spec), "--out", str(out), "--workers", workers], **popen)


def _integrity_ok(db: Path) -> bool:
    con = sqlite3.connect(db)
    try:
        return con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        con.close()


def test_interrupted_sweep_keeps_a_consistent_database_and_resumes(tmp_path):
    out = tmp_path / "sweep"
    proc = _start_sweep(out, "1", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    db = out / "results.sqlite"
    deadline = time.time() + 60
    while time.time() < deadline:
        if db.exists():
            try:
                con = sqlite3.connect(db)
                n = con.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
                con.close()
                if n >= 3:
                    break
            except sqlite3.Error:
                pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert _integrity_ok(db)
    con = sqlite3.connect(db)
    done = con.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    con.close()
    assert 3 <= done <= 20
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "adaptarm.cli",
            "sweep",
            str(ROOT / "sweeps/small.toml"),
            "--out",
            str(out),
            "--workers",
            "1",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0
    assert f"{20 - done} new, {done} already done" in res.stdout


# ------------------------------------------------------------------ the long run
class Waypoints:
    """Quintic moves between poses with dwells (the long run's reference; no scenario uses it).

    ``poses[k]`` is reached at ``arrive_s[k]``.

    The arm rests at ``poses[0]`` until ``depart_s[0]``, moves to ``poses[1]`` by
    ``arrive_s[0]``, rests until ``depart_s[1]``, and so on.
    """

    def __init__(self, poses_rad, depart_s, arrive_s) -> None:
        self.poses = np.asarray(poses_rad, dtype=float)
        self.depart = np.asarray(depart_s, dtype=float)
        self.arrive = np.asarray(arrive_s, dtype=float)
        k = len(self.poses) - 1
        if self.poses.ndim != 2 or k < 1 or self.depart.shape != (k,) or self.arrive.shape != (k,):
            raise ConfigError("reference.waypoints", "need K+1 poses and K departure and arrival times")
        if np.any(self.arrive <= self.depart) or np.any(self.depart[1:] < self.arrive[:-1]):
            raise ConfigError("reference.waypoints", "times must increase: depart < arrive <= next depart")
        self.n = self.poses.shape[1]
        self._moves = [
            Quintic(self.poses[i], self.poses[i + 1], self.depart[i], self.arrive[i] - self.depart[i])
            for i in range(k)
        ]

    def sample_many(self, t_s):
        t = np.asarray(t_s, dtype=float)
        q = np.tile(self.poses[0], (len(t), 1))
        qd, qdd = np.zeros_like(q), np.zeros_like(q)
        for i, mv in enumerate(self._moves):
            sel = t >= self.depart[i]
            if sel.any():
                a, b, c, _ = mv.sample_many(t[sel])
                q[sel], qd[sel], qdd[sel] = a, b, c
        return q, qd, qdd, q.copy()


LONG_CHANGES = [(7.5, 2.0), (16.5, 0.0), (25.5, 1.5), (34.5, 3.0), (43.5, 0.0)]


def _long_run(controller, sample_period_s):
    robot = robots.get("egeland3")
    depart = np.arange(3.0, 57.0, 6.0)
    target = np.array([40.0, -60.0, 70.0]) * DEG
    poses = [robot.poses["start"] if i % 2 == 0 else target for i in range(len(depart) + 1)]
    events = [PayloadEvent(t, Payload.point_mass(m) if m > 0 else None) for t, m in LONG_CHANGES]
    return simulate(
        robot,
        controller,
        Waypoints(poses, depart, depart + 3.0),
        duration_s=60.0,
        sample_period_s=sample_period_s,
        events=events,
    )


def _recovery_times(res) -> list[float]:
    th, tr, t = res.signals["theta_hat"][:, 0], res.signals["theta_true"][:, 0], res.t
    ends = [c[0] for c in LONG_CHANGES[1:]] + [60.1]
    out = []
    for (tc, m), end in zip(LONG_CHANGES, ends, strict=True):
        sel = (t >= tc) & (t < end)
        bad = np.flatnonzero(np.abs(th[sel] - tr[sel]) > 0.02 * max(m, 1.0))  # 2 %, floor 0.02 kg
        out.append(0.0 if bad.size == 0 else float(t[sel][bad[-1]] - tc))
    return out


def _assert_finite(res) -> None:
    assert res.status == "ok"
    for arr in (res.q, res.qd, res.tau, *res.signals.values()):
        assert np.all(np.isfinite(arr))


def test_long_run_egeland_rpem():
    robot = robots.get("egeland3")
    est = RPEMEstimator([0.0], 1.0, 0.01, 0.01)
    res = _long_run(
        EgelandAdaptiveCT(robot, ParameterMap.for_kind("mass"), est, mode="position_velocity"), 5e-3
    )
    assert res.status == "ok"
    for arr in (res.q, res.qd, res.tau, *res.signals.values()):
        assert np.all(np.isfinite(arr))
    assert res.signals["P_diag"].max() <= est.trace_limit and res.signals["P_diag"][-1, 0] < 1.0  # bounded
    assert max(_recovery_times(res)) < 1.0


def test_long_run_slotine_li():
    robot = robots.get("egeland3")
    res = _long_run(
        SlotineLi(robot, ParameterMap.for_kind("mass"), gamma=20.0, lambda_per_s=20.0, kd_Nms_per_rad=40.0),
        1e-3,
    )
    _assert_finite(res)
    assert max(_recovery_times(res)) < 1.0


def test_pinocchio_data_is_not_shared_between_plant_stages():
    from adaptarm.sim.plant import Plant

    p = Plant(robots.get("puma600"))
    assert len({id(d) for d in p._datas}) == 4
    assert isinstance(p._datas[0], pin.Data)


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_stops_a_sweep_cleanly_and_keeps_results(tmp_path, workers):
    out = tmp_path / "sweep"
    long = tmp_path / "long.toml"  # runs long enough that the interrupt lands mid-sweep
    text = (ROOT / "sweeps/small.toml").read_text().replace("../scenarios", str(ROOT / "scenarios"))
    grid = '[grid]\n"simulation.duration_s" = [30.0]\n"simulation.backend" = ["python"]\n'
    long.write_text(text.replace("[grid]\n", grid))
    proc = _start_sweep(out, workers, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, sweep=long)
    db = out / "results.sqlite"
    deadline = time.time() + 60
    while time.time() < deadline and not (db.exists() and db.stat().st_size > 0):
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    stdout, err = proc.communicate(timeout=60)
    if proc.returncode == 0 or "runs:" in stdout:  # finished (an interrupt during exit kills it: -2)
        pytest.skip("the sweep finished before the interrupt arrived")
    assert proc.returncode == 130
    assert "interrupted; completed runs are kept" in err and "Traceback" not in err
    assert _integrity_ok(db)
