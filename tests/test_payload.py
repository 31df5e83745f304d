"""Payload parameters, the theta -> pi maps and the regressor identity."""

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload, transform_matrix
from adaptarm.model.regressor import PayloadRegressor

ROBOTS = ["puma600", "puma560", "puma560-3", "egeland3"]


def _random_payload(rng):
    """A solid box of random size, mass and orientation: always physically consistent."""
    m = rng.uniform(0.1, 5.0)
    a, b, c = rng.uniform(0.01, 0.2, 3)
    moments = m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    rot = pin.SE3.Random().rotation
    return Payload(m, rng.uniform(-0.1, 0.1, 3), rot @ np.diag(moments) @ rot.T)


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("kind", ["mass", "mass_first_moment", "full"])
def test_regressor_identity_tau_theta_equals_tau0_plus_Y_theta(name, kind, rng):
    robot = robots.get(name)
    pmap = ParameterMap.for_kind(
        kind, point_m=(0.01, -0.02, 0.05), inertia_about_origin_kgm2=np.diag([1e-3, 2e-3, 3e-3])
    )
    reg = PayloadRegressor(robot, pmap)
    for _ in range(4):
        q = rng.uniform(-2, 2, robot.n)
        qd, qdd = rng.normal(size=robot.n), rng.normal(size=robot.n)
        theta = pmap.theta_of(_random_payload(rng)) if kind != "mass" else np.array([rng.uniform(0.1, 5)])
        tau0 = pin.rnea(*_model_with(robot, pmap, np.zeros(pmap.p)), q, qd, qdd).copy()
        tau_theta = pin.rnea(*_model_with(robot, pmap, theta), q, qd, qdd).copy()
        assert tau_theta == pytest.approx(tau0 + reg.Y_theta(q, qd, qdd) @ theta, abs=1e-10)


def _model_with(robot, pmap, theta):
    m = pin.Model(robot.bare_model)
    j = robot.tool_joint_id
    pi = m.inertias[j].toDynamicParameters() + transform_matrix(
        robot.tool_placement
    ) @ pmap.dynamic_parameters(theta)
    m.inertias[j] = pin.Inertia.FromDynamicParameters(pi)
    return m, m.createData()


def test_torque_and_regressor_in_one_call_matches_rnea(rng):
    robot = robots.get("puma560")
    pmap = ParameterMap.for_kind("full")
    reg = PayloadRegressor(robot, pmap)
    payload = _random_payload(rng)
    theta = pmap.theta_of(payload)
    q, qd, qdd = rng.uniform(-2, 2, 6), rng.normal(size=6), rng.normal(size=6)
    tau, y = reg.torque_and_regressor(q, qd, qdd, theta)
    assert tau == pytest.approx(robot.with_payload(payload).inverse_dynamics(q, qd, qdd), abs=1e-10)
    assert y == pytest.approx(reg.Y_theta(q, qd, qdd), abs=1e-12)


def test_transform_matrix_matches_pinocchio_act(rng):
    for _ in range(5):
        X = pin.SE3.Random()
        body = _random_payload(rng).inertia
        assert transform_matrix(X) @ body.toDynamicParameters() == pytest.approx(
            X.act(body).toDynamicParameters(), abs=1e-12
        )


def test_payload_round_trips_through_dynamic_parameters(rng):
    p = _random_payload(rng)
    q = Payload.from_dynamic_parameters(p.dynamic_parameters())
    assert q.mass_kg == pytest.approx(p.mass_kg)
    assert q.com_m == pytest.approx(p.com_m)
    assert q.inertia_about_com_kgm2 == pytest.approx(p.inertia_about_com_kgm2, abs=1e-12)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mass_kg": -1.0}, "payload.mass_kg: must be a finite number >= 0"),
        ({"mass_kg": float("nan")}, "payload.mass_kg"),
        ({"mass_kg": 1.0, "inertia_about_com_kgm2": np.diag([1.0, 1.0, 3.0])}, "triangle inequality"),
        ({"mass_kg": 1.0, "inertia_about_com_kgm2": np.diag([-1.0, 1.0, 1.0])}, "positive semidefinite"),
        ({"mass_kg": 1.0, "inertia_about_com_kgm2": [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]}, "not symmetric"),
        ({"mass_kg": 1.0, "com_m": [0, 0]}, "payload.com_m: expected shape 3"),
    ],
)
def test_payload_validation_errors_name_the_field(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        Payload(**kwargs)


def test_mass_map_is_a_point_mass():
    pmap = ParameterMap.for_kind("mass", point_m=(0.0, 0.0, 0.1))
    p = pmap.payload(np.array([2.0]))
    assert p.mass_kg == 2.0 and p.com_m == pytest.approx([0, 0, 0.1])
    assert p.inertia_about_com_kgm2 == pytest.approx(np.zeros((3, 3)), abs=1e-12)


def test_unknown_parameterization():
    with pytest.raises(ConfigError, match="estimator.parameters"):
        ParameterMap.for_kind("mass_and_colour")
