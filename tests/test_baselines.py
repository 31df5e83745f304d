"""Slotine-Li and Craig-Hsu-Sastry: Lyapunov decrease, regressor identity, convergence."""

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.control.controllers.base import Measurement
from adaptarm.control.controllers.baselines import CraigHsuSastry, SlotineLi
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.trajectories import SumOfSines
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
