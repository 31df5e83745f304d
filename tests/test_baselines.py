"""Slotine-Li and Craig-Hsu-Sastry: Lyapunov decrease, regressor identity, convergence."""

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.control.controllers.base import Measurement
from adaptarm.control.controllers.baselines import CraigHsuSastry, SlotineLi
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.trajectories import SumOfSines
from adaptarm.scenario import build, scenarios
from adaptarm.sim.loop import simulate
from adaptarm.sim.verdict import is_failure


def test_slotine_li_regressor_equals_M_qddr_plus_C_qdr_plus_g(rng):
    """The polarised RNEA regressor matches Pinocchio's own M, C (computeCoriolisMatrix) and g."""
    robot = robots.get("puma560")
    payload = Payload(1.2, np.array([0.01, 0.02, 0.05]), np.diag([1e-3, 2e-3, 1.5e-3]))
    pmap = ParameterMap.for_kind("full")
    c = SlotineLi(robot, pmap, theta0=pmap.theta_of(payload))
    c.reset(0.0, Measurement(robot.poses["qn"], np.zeros(6)), 1e-3)
    loaded = robot.with_payload(payload)
    data = loaded.model.createData()
    for _ in range(3):
        q, qd, qd_r, qdd_r = rng.uniform(-2, 2, 6), rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
        y = c.regressor(q, qd, qd_r, qdd_r)
        lhs = y @ c.reg.pi_all + c.reg.armature * qdd_r
        M = pin.crba(loaded.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(loaded.model, data, q, qd)
        g = pin.computeGeneralizedGravity(loaded.model, data, q)
        assert lhs == pytest.approx(M @ qdd_r + C @ qd_r + g, abs=1e-9)


def test_slotine_li_lyapunov_function_is_non_increasing():
    robot = robots.get("puma600")
    plant = robot.with_payload(Payload.point_mass(2.5))
    gamma = 2.0
    c = SlotineLi(
        robot,
        ParameterMap.for_kind("mass"),
        gamma=gamma,
        kd_Nms_per_rad=40.0,
        lambda_per_s=5.0,
        project=False,
    )
    ref = SumOfSines(robot.poses["flat"], np.full(3, 0.3), (0.3, 0.7))
    res = simulate(plant, c, ref, duration_s=4.0, sample_period_s=2e-4)
    assert not is_failure(res.status)
    V = np.empty(len(res.t))
    for k in range(len(res.t)):
        s = res.signals["s"][k]
        err = res.signals["theta_hat"][k, 0] - 2.5
        V[k] = 0.5 * s @ plant.mass_matrix(res.q[k]) @ s + 0.5 * err * err / gamma
    increase = np.max(np.diff(V))
    assert V[-1] < 0.05 * V[0]
    assert increase <= 1e-3 * V[0]  # non-increasing up to the sampled-data approximation


def test_craig_hsu_sastry_converges_with_exact_accelerations():
    robot = robots.get("puma600")
    plant = robot.with_payload(Payload.point_mass(2.0))
    c = CraigHsuSastry(robot, ParameterMap.for_kind("mass"), gamma=1.0, acceleration_filter_cutoff_hz=None)
    ref = SumOfSines(robot.poses["flat"], np.full(3, 0.3), (0.3, 0.7))
    res = simulate(plant, c, ref, duration_s=10.0, sample_period_s=1e-3)
    assert abs(res.signals["theta_hat"][-1, 0] - 2.0) < 0.02


def test_projection_keeps_the_mass_non_negative():
    robot = robots.get("puma600")
    c = SlotineLi(robot, ParameterMap.for_kind("mass"), gamma=50.0)
    ref = SumOfSines(robot.poses["flat"], np.full(3, 0.3), (0.5,))
    res = simulate(robot, c, ref, duration_s=1.0, sample_period_s=1e-3)  # no payload: estimate pushed below 0
    assert res.signals["theta_hat"].min() >= 0.0


def test_compare_quick_has_every_controller_and_the_verdicts(compare_quick):
    from adaptarm.studies.compare import CONTROLLERS, verdicts

    board, out = compare_quick
    rows = board.rows
    assert {r["controller"] for r in rows} == set(CONTROLLERS)
    assert all(not is_failure(r["status"]) for r in rows)
    for line in verdicts(board):
        assert "beats nominal computed torque" in line
    text = (out / "leaderboard.md").read_text()
    assert "| puma600/nominal/smooth/ideal | kim_shin | ok |" in text
    assert (out / "leaderboard.csv").read_text().count("\n") == len(rows) + 1


@pytest.mark.parametrize("backend", ["python", "native"])
@pytest.mark.parametrize("gamma", [5.0, 0.5, 0.05])
def test_slotine_li_full_map_on_iiwa14_with_sines_does_not_diverge(tmp_path, gamma, backend):
    """Issue 23: it diverged within 4-13 ms for every gamma. Root cause: one scalar gain on kg, kg m
    and kg m^2 moved the wrist's inertia estimate to ~100x its own 0.001 kg m^2 in milliseconds, and
    the sampled loop's M_hat Lambda T / M went past 2. The gain is now unit-consistent."""
    from adaptarm.control.estimators.projection import unit_scaled_gain
    from adaptarm.tools.inspection import inspect, starter_scenario

    path = tmp_path / "iiwa14.toml"
    path.write_text(starter_scenario(inspect("iiwa14"), path))
    ov = {
        "controller.type": "slotine_li",
        "estimator.type": "gradient",
        "estimator.parameters": "full",
        "estimator.gamma": gamma,
        "reference.type": "sines",
        "reference.start_pose": "ready",
        "payload.mass_kg": 2.0,
        "simulation.duration_s": 1.0,
        "simulation.backend": backend,
    }
    setup = build.build(scenarios.load(str(path), ov))
    res = setup.run()
    assert "diverged" not in res.flags and "estimate_diverged" not in res.flags, res.message
    assert res.meta["backend"] == backend
    g = np.diag(setup.controller.gamma)
    np.testing.assert_allclose(g, unit_scaled_gain(gamma, setup.controller.parameter_map, 0.1))
    np.testing.assert_allclose(g[:4], [gamma, gamma * 1e-2, gamma * 1e-2, gamma * 1e-2])
    np.testing.assert_allclose(g[4:], gamma * 1e-4)
    m77 = setup.plant.mass_matrix(res.q[-1])[6, 6]
    lam = setup.controller.lam[6]
    # The sampled-loop margin the scalar gain destroyed: M_hat_77 Lambda T / M_77 stays below 2.
    assert lam * res.meta["sample_period_s"] * (m77 + abs(res.signals["theta_hat"][-1, 9])) / m77 < 2.0


def test_a_zero_gamma_length_keeps_the_scalar_gain_for_every_parameter():
    sc = scenarios.from_dict(
        {
            "robot": {"name": "ur5"},
            "controller": {"type": "slotine_li"},
            "estimator": {"type": "gradient", "parameters": "full", "gamma": 2.0, "gamma_length_m": 0.0},
        }
    )
    np.testing.assert_allclose(np.diag(build.build(sc).controller.gamma), 2.0)
