"""Egeland (1987): RPEM estimator and the adaptive computed-torque controller."""

import numpy as np
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.control.controllers.egeland import EgelandAdaptiveCT
from adaptarm.control.estimators.rpem import RPEMEstimator
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.trajectories import Quintic, SumOfSines
from adaptarm.output.paths import scenario_path
from adaptarm.scenario import build, scenarios
from adaptarm.sim.loop import simulate
from adaptarm.sim.measurement import MeasurementModel
from adaptarm.sim.verdict import is_failure
from adaptarm.studies.experiments.egeland1987 import mass_error_after, tip_metrics


def paper(mode: str, **overrides):
    stem = "egeland-position" if mode == "position" else "egeland-velocity"
    return build.run(scenarios.load(scenario_path(stem), overrides))


@pytest.mark.parametrize("mode", ["position", "velocity"])
def test_paper_scenario_acceptance(mode):
    res = paper(mode)
    m = res.metrics()
    assert m["estimate_within_2pct_after_s"] is not None and m["estimate_within_2pct_after_s"] <= 0.5
    assert abs(m["theta_hat_final"][0] - 2.0) <= 0.02
    z = tip_metrics(res)["z"]
    assert np.abs(z[res.t >= 0.3] - 1.0).max() <= 0.01


def test_velocity_measurement_is_better_than_position_only():
    assert mass_error_after(paper("velocity")) < mass_error_after(paper("position"))


@pytest.mark.parametrize(
    "mode, noise",
    [
        ("position", {"measurement.position_noise_std_rad": 1e-4}),
        (
            "velocity",
            {"measurement.position_noise_std_rad": 1e-4, "measurement.velocity_noise_std_rad_s": 1e-3},
        ),
    ],
)
def test_acceptance_holds_under_seeded_noise(mode, noise):
    res = paper(mode, **noise, **{"simulation.seed": 7})
    m = res.metrics()
    assert m["estimate_within_2pct_after_s"] <= 0.5
    assert abs(m["theta_hat_final"][0] - 2.0) <= 0.02
    assert np.abs(tip_metrics(res)["z"][res.t >= 0.3] - 1.0).max() <= 0.01


@pytest.mark.parametrize("mode", ["position", "velocity"])
@pytest.mark.parametrize("theta0", [0.0, 5.0])
def test_estimate_converges_from_below_and_above(mode, theta0):
    res = paper(mode, **{"estimator.theta0": [theta0]})
    th = res.signals["theta_hat"][:, 0]
    assert abs(th[-1] - 2.0) < 0.02
    assert res.metrics()["estimate_within_2pct_after_s"] <= 0.5
    assert np.abs(tip_metrics(res)["z"][res.t >= 0.3] - 1.0).max() <= 0.01


def test_printed_sign_of_eq_23b_makes_the_estimate_run_away():
    """Evidence for the sign correction: with Z2 = +T M^-1 Y (as printed) the estimate diverges."""
    robot = robots.get("egeland3")
    plant = robot.with_payload(Payload.point_mass(2.0))
    ref = SumOfSines(robot.poses["start"], np.full(3, 0.2), (0.5,))

    class Printed(EgelandAdaptiveCT):
        def step(self, t_s, measurement, reference):
            tau = super().step(t_s, measurement, reference)
            self.predictor.Z2 *= -1.0  # the printed (23b) without its minus sign
            return tau

    def run(cls):
        est = RPEMEstimator([0.0], 1.0, 0.01, 0.01, trace_limit=1e6)
        c = cls(robot, ParameterMap.for_kind("mass"), est, mode="position_velocity")
        return simulate(plant, c, ref, duration_s=2.0, sample_period_s=5e-3, plant_step_s=1e-3)

    good, bad = run(EgelandAdaptiveCT), run(Printed)
    assert abs(good.signals["theta_hat"][-1, 0] - 2.0) < 0.02
    assert bad.status == "diverged" or abs(bad.signals["theta_hat"][-1, 0] - 2.0) > 1.0


@pytest.mark.parametrize("kind, p", [("mass", 1), ("mass_first_moment", 4), ("full", 10)])
def test_any_robot_any_parameterization_finds_the_mass(kind, p):
    """puma560, n = 6: a payload inside each map's range is found while the arm moves."""
    robot = robots.get("puma560")
    box = Payload(1.5, np.array([0.02, -0.01, 0.06]), np.diag([2e-3, 2e-3, 1e-3]))
    if kind == "mass":
        payload, pmap = Payload.point_mass(1.5), ParameterMap.for_kind("mass")
    elif kind == "mass_first_moment":
        i_origin = box.dynamic_parameters()[4:]
        sym = np.array(
            [
                [i_origin[0], i_origin[1], i_origin[3]],
                [i_origin[1], i_origin[2], i_origin[4]],
                [i_origin[3], i_origin[4], i_origin[5]],
            ]
        )
        payload, pmap = box, ParameterMap.for_kind(kind, inertia_about_origin_kgm2=sym)
    else:
        payload, pmap = box, ParameterMap.for_kind("full")
    plant = robot.with_payload(payload)
    est = RPEMEstimator(np.zeros(p), 1.0, 1e-8, 1e-4)
    c = EgelandAdaptiveCT(robot, pmap, est, mode="position_velocity", kp_per_s2=400, kd_per_s=40)
    ref = SumOfSines(robot.poses["qn"], np.full(6, 0.4), (0.3, 0.7))
    res = simulate(plant, c, ref, duration_s=3.0, sample_period_s=2e-3)
    assert not is_failure(res.status)
    assert abs(res.signals["theta_hat"][-1, 0] - payload.mass_kg) < 0.05 * payload.mass_kg


def test_rpem_update_matches_scalar_kalman_formula():
    est = RPEMEstimator([0.0], 2.0, 0.1, 0.5)
    est.reset(1)
    psi, eps = np.array([[3.0]]), np.array([1.2])
    est.update(eps, psi)
    k = 2.0 * 3.0 / (3.0 * 2.0 * 3.0 + 0.5)
    assert est.K[0, 0] == pytest.approx(k)
    assert est.theta[0] == pytest.approx(k * 1.2)
    assert est.P[0, 0] == pytest.approx((1 - k * 3.0) * 2.0 + 0.1)


def test_covariance_stays_bounded_without_excitation():
    est = RPEMEstimator([0.0], 1.0, 0.01, 1e-6)
    est.reset(3)
    for _ in range(100000):
        est.update(np.zeros(3), np.zeros((1, 3)))
    assert np.trace(est.P) <= est.trace_limit + 1e-9


def test_projection_and_dead_zone():
    est = RPEMEstimator([0.0], 1.0, 0.0, 1.0, theta_min=[0.0], theta_max=[3.0])
    est.reset(1)
    est.update(np.array([-10.0]), np.array([[1.0]]))
    assert est.theta[0] == 0.0
    est.update(np.array([100.0]), np.array([[1.0]]))
    assert est.theta[0] == 3.0
    dz = RPEMEstimator([1.0], 1.0, 0.0, 1.0, dead_zone=0.5)
    dz.reset(1)
    dz.update(np.array([0.1]), np.array([[1.0]]))
    assert dz.theta[0] == 1.0


@pytest.mark.parametrize(
    "field, kwargs, message",
    [
        ("estimator.P0", {"P0": -1.0}, "positive definite"),
        ("estimator.V", {"V": [[0.0, 1.0], [1.0, 0.0]]}, "estimator.V"),
        ("estimator.W", {"W": 0.0}, "estimator.W: must be > 0"),
    ],
)
def test_estimator_validation(field, kwargs, message):
    args = {"theta0": [0.0], "P0": 1.0, "V": 0.01, "W": 1e-6} | kwargs
    if field == "estimator.V":
        args["theta0"] = [0.0, 0.0]
    with pytest.raises(ConfigError, match=message):
        RPEMEstimator(**args)


def test_controller_rejects_unstable_estimator_gains_and_missing_velocity():
    robot = robots.get("egeland3")
    est = RPEMEstimator([0.0], 1.0, 0.01, 1e-6)
    with pytest.raises(ConfigError, match="controller.kp_per_s2"):
        EgelandAdaptiveCT(robot, ParameterMap.for_kind("mass"), est, kp_per_s2=-1000.0)
    with pytest.raises(ConfigError, match="position estimator is unstable"):
        EgelandAdaptiveCT(robot, ParameterMap.for_kind("mass"), est, K1=1.5, K2_times_T=1.0)
    c = EgelandAdaptiveCT(robot, ParameterMap.for_kind("mass"), est, mode="position_velocity")
    with pytest.raises(ConfigError, match="needs velocity"):
        simulate(
            robot,
            c,
            Quintic(robot.poses["start"], robot.poses["start"], 0, 1),
            duration_s=0.1,
            sample_period_s=5e-3,
            measurement=MeasurementModel("position"),
        )


@pytest.mark.parametrize("mode", ["position_velocity", "position"])
def test_sensitivity_equations_are_the_derivative_of_the_prediction(mode):
    """Z2's new term is d xbar2(k+1) / d theta of the closed loop (7b), by central differences.

    Computed torque on theta_hat = 1 kg applies tau_hat = RNEA(q, qd, u; theta_hat); a plant
    carrying theta accelerates by FD(q, qd, tau_hat; theta), so the Euler prediction is
    xbar2(theta) = xhat2 + T FD(...). The predictor's (19b)/(23b) increment must equal its slope
    (with the printed sign of (23b) it would be the negative).
    """
    from adaptarm.control.estimators.prediction import SensitivityPredictor
    from adaptarm.model.regressor import PayloadRegressor

    robot = robots.get("puma560")
    point_m = [0.01, 0.0, 0.05]
    pmap = ParameterMap.for_kind("mass", point_m=point_m)
    rng = np.random.default_rng(3)
    q, qd, u = robot.home_pose + rng.uniform(-0.3, 0.3, 6), rng.uniform(-1, 1, 6), rng.uniform(-2, 2, 6)
    T, theta_hat = 1e-3, np.array([1.0])
    reg = PayloadRegressor(robot, pmap)
    reg.set_theta(theta_hat)
    tau_hat, y_theta = reg.torque_and_regressor(q, qd, u, theta_hat)
    pred = SensitivityPredictor(6, 1, mode=mode, K1=np.ones(6), K2_times_T=np.full(6, 0.2))
    pred.reset(q, qd, T)
    pred.xhat1[:], pred.xhat2[:] = q, qd
    z2_before = pred.Z2.copy()
    pred.propagate(u, reg.solve_mass(q, y_theta, np.zeros((6, 1))))

    def xbar2(mass_kg: float) -> np.ndarray:
        plant = robot.with_payload(Payload.point_mass(mass_kg, point_m))
        return qd + T * plant.forward_dynamics(q, qd, tau_hat)

    h = 1e-4
    slope = (xbar2(1.0 + h) - xbar2(1.0 - h)) / (2 * h)
    np.testing.assert_allclose(xbar2(1.0), pred.xbar2, rtol=0, atol=1e-12)  # at theta_hat, qdd = u
    np.testing.assert_allclose(pred.Z2[:, 0] - z2_before[:, 0], slope, rtol=1e-6, atol=1e-12)
    assert np.linalg.norm(slope) > 1e-6


# ---------------------------------------------------------------- learning under saturation (issue 23)
def _overload(mass_kg: float, mode: str, duration_s: float = 3.0, **est):
    raw = {
        "robot": {"name": "panda"},
        "payload": {"mass_kg": mass_kg},
        "controller": {"type": "egeland", "mode": "position_velocity"},
        "estimator": {"clipped_torque": mode, **est},
        "reference": {"type": "quintic", "start_pose": "ready", "target_pose": "reach", "move_time_s": 2.0},
        "simulation": {"duration_s": duration_s, "torque_limits": "clip"},
    }
    return build.run(scenarios.from_dict(raw))


def test_applied_predicts_with_the_clipped_torque_so_a_true_estimate_sees_no_error():
    """15 kg known (theta0 = theta, no process noise), clipped on every sample of the first 0.6 s:
    under "applied" the prediction error is only what the one-step predictor leaves, and the
    estimate stays near the truth; "ignore" predicts the unapplied torque and runs away."""
    runs = {m: _overload(15.0, m, theta0=[15.0], V=0.0, duration_s=0.6) for m in ("applied", "ignore")}
    for res in runs.values():
        assert max(res.meta["saturated_samples"]) > 500  # it clips almost every sample
    inn = {m: np.abs(r.signals["innovation"]).max() for m, r in runs.items()}
    assert inn["applied"] < 1e-2 * inn["ignore"]
    drift = {m: np.abs(r.signals["theta_hat"][:, 0] - 15.0).max() for m, r in runs.items()}
    assert drift["applied"] < 0.1 and drift["ignore"] > 10.0


def test_applied_learns_under_saturation_where_freeze_learns_nothing():
    applied, freeze = _overload(10.0, "applied"), _overload(10.0, "freeze")
    err = {
        k: abs(r.signals["theta_hat"][-1, 0] - 10.0) for k, r in (("applied", applied), ("freeze", freeze))
    }
    assert err["applied"] < err["freeze"]
    assert "estimate_diverged" not in applied.flags and "diverged" not in applied.flags


def test_applied_keeps_the_estimate_physical_on_an_overload_it_cannot_hold():
    """15 kg on the Panda: the first "applied" try went through a negative mass and diverged."""
    res = _overload(15.0, "applied")
    th = res.signals["theta_hat"][:, 0]
    assert "diverged" not in res.flags and np.all(np.isfinite(th)) and th.min() >= 0.0
    assert "tracking_failed" in res.flags  # the limits cannot hold 15 kg: the arm falls and spins


def test_applied_runs_on_the_native_loop_and_is_refused_for_gradient_laws():
    res = _overload(5.0, "applied")  # the native twin predicts with the applied torque (issue 23 item 2)
    assert res.meta["backend"] == "native" and res.meta["backend_reason"] is None
    sc = scenarios.from_dict(
        {
            "robot": {"name": "panda"},
            "controller": {"type": "slotine_li"},
            "estimator": {"clipped_torque": "applied"},
        }
    )
    with pytest.raises(
        ConfigError, match="estimator.clipped_torque: 'applied' needs a prediction-error estimator"
    ):
        build.build(sc)
    assert (
        build.build(
            scenarios.from_dict({"robot": {"name": "panda"}, "controller": {"type": "egeland"}})
        ).controller.clipped_torque
        == "applied"
    )
    old = scenarios.from_dict(
        {
            "robot": {"name": "panda"},
            "controller": {"type": "egeland"},
            "estimator": {"freeze_while_clipped": True},
        }
    )
    assert build.build(old).controller.clipped_torque == "freeze"  # the older spelling still works


def test_the_overload_matrix_in_the_docs_is_the_committed_csv_and_its_cells_reproduce():
    import sys
    from pathlib import Path

    from adaptarm.studies.experiments import egeland1987 as eg

    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root / "benchmarks"))
    import overload_matrix as om

    rows = om.read_rows()
    doc = (root / "docs" / "egeland1987.md").read_text()
    block = doc.split("<!-- generated:overload -->\n")[1].split("<!-- end:overload -->")[0]
    assert block.strip() == eg.overload_markdown(rows).strip()
    assert f'is "{eg.DEFAULT_CLIPPED_TORQUE}"' in block  # the default is the winner
    cases = eg.overload_cases()
    for r in rows:
        if r["case"] == "panda, 10 kg (rated 3 kg)" and r["clipped_torque"] in ("applied", "freeze"):
            fresh = eg.overload_row(r["case"], cases[r["case"]], r["clipped_torque"])
            assert fresh["status"] == r["status"] and fresh["flags"] == r["flags"]
            assert fresh["m_hat_final_kg"] == pytest.approx(float(r["m_hat_final_kg"]), rel=1e-9)
