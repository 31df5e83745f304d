"""The run status, judged over the whole run (issue 23): every bullet of the issue's "Why" and
the closed-form definitions of each verdict, where it applies and where it does not."""

import json

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.trajectories import Hold, Step
from adaptarm.output.paths import scenario_path
from adaptarm.scenario import build, scenarios
from adaptarm.sim.loop import simulate
from adaptarm.sim.verdict import (
    EXIT_CODES,
    FAILURES,
    STATUSES,
    Verdict,
    exit_code,
    is_failure,
    judge,
    judge_estimate,
    judge_stall,
    judge_tracking,
    settling_mask,
)

DEG = np.pi / 180


# ---------------------------------------------------------------------- the runs
def test_the_load_change_cut_just_after_the_drop_is_unsettled_not_diverged():
    """Cut at 2.6 s, 0.1 s after the 2 kg drop: the estimate is on its way to 0 kg."""
    res = build.run(scenarios.load(scenario_path("egeland-load-change"), {"simulation.duration_s": 2.6}))
    th = res.signals["theta_hat"][:, 0]
    assert 0.5 < th[-1] < 2.0  # still far from 0 kg: the old final-sample rule called it diverged
    assert res.status == "estimate_unsettled" and "estimate_diverged" not in res.flags
    assert "falling from" in res.reasons["estimate_unsettled"]
    full = build.run(scenarios.load(scenario_path("egeland-load-change"), {}))
    assert full.status == "ok" and full.flags == ()  # the full 4 s run settles


def test_a_slowly_converging_estimate_is_unsettled_not_diverged():
    """1 kg true, 4 kg start, P0 = 1e-6: the estimate falls steadily, 4.00 -> 3.83 kg."""
    ov = {"payload.mass_kg": 1.0, "estimator.theta0": [4.0], "estimator.P0": 1e-6}
    res = build.run(scenarios.load(scenario_path("egeland-velocity"), ov))
    th = res.signals["theta_hat"][:, 0]
    assert th[0] == 4.0 and 3.5 < th[-1] < 3.95 and np.all(np.diff(th) <= 1e-12)
    assert "estimate_diverged" not in res.flags and "estimate_unsettled" in res.flags
    assert exit_code(res.status) == 0


def test_the_position_only_transient_to_five_times_the_load_is_not_ok():
    """Egeland's position-only run from 5 kg, unprojected as in the paper: the estimate swings to
    -4 and 10.5 kg on 2 kg."""
    ov = {"estimator.theta0": [5.0], "estimator.project": False}
    res = build.run(scenarios.load(scenario_path("egeland-position"), ov))
    th = res.signals["theta_hat"][:, 0]
    assert th.max() > 2.0 + 3.0 + 2.0  # beyond entry error (3 kg) + load scale (2 kg)
    assert res.status == "estimate_diverged" and "torque_limited" in res.flags
    assert abs(th[-1] - 2.0) < 0.04  # it came back: only the trajectory shows the runaway


def _nan_estimator_run(k_nan: int):
    """A controller whose mass estimate becomes NaN at sample ``k_nan`` (it holds the arm)."""
    robot = robots.get("puma600")
    q = robot.poses["flat"]

    class NanLater:
        name = "nan_later"
        parameter_map = ParameterMap.for_kind("mass")

        def reset(self, t_s, measurement, sample_period_s):
            self.k, self.signals = 0, {"theta_hat": np.array([0.0])}

        def step(self, t_s, measurement, reference):
            self.k += 1
            theta = np.nan if self.k > k_nan else 2.0  # right (the true 2 kg), then NaN
            self.signals = {"theta_hat": np.array([theta])}
            return plant.gravity(measurement.q)

    plant = robot.with_payload(Payload(mass_kg=2.0))
    return simulate(plant, NanLater(), Hold(q), duration_s=0.01, sample_period_s=1e-3)


def test_a_nan_estimate_never_converges():
    res = _nan_estimator_run(k_nan=2)
    m = res.metrics()
    assert res.status == "diverged" and np.isnan(res.signals["theta_hat"][-1, 0])
    assert m["estimate_within_2pct_after_s"] is None
    assert res.estimate_within_after_s() is None


def test_a_nan_sample_is_outside_every_band():
    from adaptarm.sim.metrics import band_entry_time_s, relative_band_entry_time_s

    t = np.arange(4) * 1e-3
    x = np.array([5.0, 2.0, 2.0, np.nan])
    assert band_entry_time_s(t, x, 2.0, 0.1) is None
    assert relative_band_entry_time_s(t, x[:, None], np.full((4, 1), 2.0), 0.02, 1e-3) is None
    assert band_entry_time_s(t[:3], x[:3], 2.0, 0.1) == pytest.approx(1e-3)


def test_the_cli_exit_code_follows_the_status(tmp_path, capsys):
    path = scenario_path("egeland-load-change")
    assert main(["run", str(path), "--out", str(tmp_path / "a"), "--set", "simulation.duration_s=2.6"]) == 0
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m["status"] == "estimate_unsettled" and m["flags"] == ["estimate_unsettled"]
    assert m["flag_reasons"]["estimate_unsettled"].startswith(
        "estimate_unsettled: the mass estimate ended at"
    )
    assert "warning: estimate_unsettled" in capsys.readouterr().err
    args = ["run", str(path), "--out", str(tmp_path / "b"), "--set", "simulation.tracking_tolerance_deg=0.01"]
    assert main(args) == 1  # the same run held to 0.01 deg fails
    m = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert m["status"] == "tracking_failed" and m["tracking_tolerance_deg"] == pytest.approx(0.01)
    assert "adaptarm: tracking_failed: joint" in capsys.readouterr().err


def test_a_bad_tracking_tolerance_is_refused_with_its_key(tmp_path, capsys):
    path = scenario_path("egeland-load-change")
    args = ["run", str(path), "--out", str(tmp_path / "a"), "--set", "simulation.tracking_tolerance_deg=0"]
    assert main(args) == 2
    assert "simulation.tracking_tolerance_deg" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()


# ---------------------------------------------------------------------- closed forms
def test_status_order_and_exit_codes():
    assert STATUSES[0] == "diverged" and STATUSES[-1] == "ok"
    assert {s for s, c in EXIT_CODES.items() if c} == FAILURES
    assert FAILURES == {"diverged", "estimate_diverged", "tracking_failed", "estimate_stalled"}
    v = Verdict(("tracking_failed", "torque_limited"), {"tracking_failed": "a", "torque_limited": "b"})
    assert v.status == "tracking_failed" and v.message == "a; b"
    assert Verdict().status == "ok" and exit_code("ok") == 0 and exit_code("torque_limited") == 0


T = np.linspace(0.0, 1.0, 11)


def test_estimate_converging_from_far_is_not_diverged():
    true = np.full(11, 1.0)
    slow = np.linspace(4.0, 3.84, 11)  # 3 kg off and falling: unsettled
    kind, why = judge_estimate(T, slow, true)
    assert kind == "estimate_unsettled" and "falling" in why
    assert judge_estimate(T, np.linspace(4.0, 1.0, 11), true) is None  # settled


def test_estimate_moving_away_from_the_truth_is_diverged():
    true = np.full(11, 2.0)
    # Starts right; away by more than the load (2 kg) at t = 0.8 s, even though it comes back.
    est = np.array([2.0, 2.0, 2.5, 3.0, 3.5, 3.8, 3.9, 3.95, 4.5, 3.0, 2.0])
    kind, why = judge_estimate(T, est, true)
    assert kind == "estimate_diverged" and "at t = 0.8 s" in why
    below = est.copy()
    below[8] = 3.99  # never beyond entry error 0 + 2 kg: no runaway; it ends at the truth
    assert judge_estimate(T, below, true) is None
    # A light load: the scale is 1 kg, so 0.1 kg true with an estimate of -0.9 kg is not diverged...
    assert judge_estimate(T, np.linspace(0.1, -0.9, 11), np.full(11, 0.1))[0] == "estimate_unsettled"
    # ... but -1.2 kg is a negative mass beyond the scale.
    assert judge_estimate(T, np.linspace(0.1, -1.2, 11), np.full(11, 0.1))[0] == "estimate_diverged"
    # From far away (entry error 18 kg), a negative mass is still implausible.
    assert judge_estimate(T, np.linspace(20.0, -3.0, 11), true)[0] == "estimate_diverged"
    nan = est.copy()
    nan[5] = np.nan
    assert judge_estimate(T, nan, true)[0] == "estimate_diverged"


def test_estimate_segments_restart_at_each_payload_event():
    true = np.array([2.0] * 6 + [0.0] * 5)
    est = np.array([0.0, 1.0, 1.8, 1.95, 2.0, 2.0, 1.7, 1.3, 0.9, 0.6, 0.4])  # after the drop: falling
    kind, why = judge_estimate(T, est, true)
    assert kind == "estimate_unsettled" and "from 2 kg at t = 0.6 s" in why
    away = est.copy()
    away[8] = 3.2  # after the drop: entered 2 kg off, now 3.2 kg > 2 + 1 kg scale
    assert judge_estimate(T, away, true)[0] == "estimate_diverged"


def test_tracking_windows_and_tolerance():
    t = np.arange(0.0, 2.0, 0.01)
    q_ref = np.zeros((len(t), 2))
    err = np.zeros((len(t), 2))
    err[t < 0.4, 0] = 30 * DEG  # a start transient inside the window
    assert judge_tracking(t, err, q_ref, (), 10 * DEG, 0.5) is None
    err[(t >= 1.0) & (t < 1.2), 1] = 12 * DEG  # 12 deg at 1 s: outside every window
    why = judge_tracking(t, err, q_ref, (), 10 * DEG, 0.5)
    assert why.startswith("tracking_failed: joint 2 is 12 deg off the reference at t = 1 s")
    assert judge_tracking(t, err, q_ref, (), 15 * DEG, 0.5) is None
    assert judge_tracking(t, err, q_ref, (0.9,), 10 * DEG, 0.5) is None  # a payload event at 0.9 s
    q_ref[t >= 0.95, 1] = 20 * DEG  # or a reference step of 20 deg at 0.95 s
    assert judge_tracking(t, err, q_ref, (), 10 * DEG, 0.5) is None
    mask = settling_mask(t, q_ref, (), 0.5, 10 * DEG)
    assert not mask[t < 0.5].any() and not mask[(t >= 0.95) & (t < 1.45)].any() and mask[t >= 1.45].all()


def test_stall_needs_a_held_estimate_and_a_large_error():
    n = 100
    held = np.zeros((n, 1))
    large = np.full((n, 2), 20 * DEG)
    small = np.full((n, 2), 1 * DEG)
    assert judge_stall(held, large, 10 * DEG).startswith("estimate_stalled: the estimate was held")
    assert judge_stall(held, small, 10 * DEG) is None  # nothing to learn from
    moving = np.linspace(0.0, 1.0, n)[:, None]
    assert judge_stall(moving, large, 10 * DEG) is None
    half = np.where(np.arange(n)[:, None] < 40, moving, 0.4)  # held on 59 samples of 100
    assert judge_stall(half, large, 10 * DEG) is not None
    assert judge_stall(np.where(np.arange(n)[:, None] < 55, moving, 0.55), large, 10 * DEG) is None


def test_judge_collects_every_flag_and_a_diverged_run_is_only_diverged_and_torque_limited():
    t = np.arange(0.0, 2.0, 0.01)
    z = np.zeros((len(t), 1))
    v = judge(
        t_s=t,
        error_rad=np.full((len(t), 1), 30 * DEG),
        q_ref=z,
        diverged=None,
        saturated_samples=[3],
        torque_limits="clip",
        theta_hat=z,
        theta_true=z + 5.0,
        mass_index=0,
    )
    assert v.flags == ("tracking_failed", "estimate_stalled", "torque_limited")
    d = judge(
        t_s=t,
        error_rad=z,
        q_ref=z,
        diverged="diverged at t = 1 s",
        saturated_samples=[3],
        torque_limits="flag",
    )
    assert d.flags == ("diverged", "torque_limited") and d.status == "diverged"
    off = judge(t_s=t, error_rad=z, q_ref=z, diverged=None, saturated_samples=None, torque_limits="off")
    assert off.flags == ()


def test_a_step_reference_restarts_the_window_in_a_real_run():
    """PD-free check on the loop: a 0.5 rad step at 1 s under a computed-torque controller."""
    from adaptarm.control.controllers.computed_torque import ComputedTorque

    robot = robots.get("puma600")
    q0 = robot.poses["flat"]
    ref = Step(q0, q0 + 0.5, t_step_s=1.0)
    res = simulate(
        robot,
        ComputedTorque(robot, kp_per_s2=100.0, kd_per_s=20.0),
        ref,
        duration_s=2.0,
        sample_period_s=1e-3,
    )
    assert np.max(np.abs(res.error)) > 0.4  # the step itself
    assert "tracking_failed" not in res.flags
    assert res.meta["tracking_tolerance_deg"] == pytest.approx(20.0)


@pytest.mark.parametrize("backend", ["python", "native"])
def test_the_projected_mass_estimate_never_goes_negative_and_the_swing_is_gone(backend):
    """The default keeps m_hat >= 0, so M_hat >= M_bare stays positive definite: the same run
    swings by less than the load scale, ends on the load, and only the torque limit is flagged."""
    ov = {"estimator.theta0": [5.0], "simulation.backend": backend}
    res = build.run(scenarios.load(scenario_path("egeland-position"), ov))
    th = res.signals["theta_hat"][:, 0]
    assert res.meta["backend"] == backend
    assert th.min() >= 0.0 and th.max() < 2.0 + 3.0 + 2.0
    assert "estimate_diverged" not in res.flags and not is_failure(res.status)
    assert abs(th[-1] - 2.0) < 0.04
