"""The estimator protocol: one predictor, several estimators; one estimator, several callers."""

from pathlib import Path

import numpy as np
import pytest

from adaptarm import build, scenarios
from adaptarm.errors import ConfigError
from adaptarm.estimators import (
    GradientEstimator,
    ParameterEstimator,
    PhysicalProjection,
    RLSEstimator,
    RPEMEstimator,
)
from adaptarm.payload import ParameterMap, inertia_problem

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "kind, extra",
    [
        ("rpem", {}),
        # RLS has no random walk V to keep P alive while the predictor is re-linearised about
        # theta_hat every sample: it needs forgetting (memory 1 / (1 - 0.95) = 20 samples = 0.1 s).
        ("rls", {"estimator.forgetting": 0.95}),
    ],
)
def test_egelands_predictor_converges_on_egeland3_with_rpem_and_with_rls(kind, extra):
    overrides = {"estimator.type": kind, "estimator.W": 0.01, **extra}
    sc = scenarios.load(ROOT / "scenarios/egeland-velocity.toml", overrides)
    assert sc.payload.mass_kg == 2.0 and sc.robot.name == "egeland3"
    setup = build.build(sc)
    est = setup.controller.estimator
    assert isinstance(est, RLSEstimator if kind == "rls" else RPEMEstimator)
    res = setup.run()
    m = res.metrics()
    assert res.status == "ok"
    assert abs(m["theta_hat_final"][0] - 2.0) < 0.02 * 2.0, m["theta_hat_final"]
    assert m["estimate_within_2pct_after_s"] is not None and m["estimate_within_2pct_after_s"] < 1.5


def test_every_estimator_follows_the_protocol():
    pmap = ParameterMap.for_kind("mass")
    for est in (
        RPEMEstimator([0.0], 1.0, 0.0, 0.01),
        RLSEstimator([0.0], 1.0, 0.01),
        GradientEstimator([0.0], 2.0, 1e-3, projection=PhysicalProjection(pmap)),
    ):
        assert isinstance(est, ParameterEstimator)
        est.reset(3)
        est.update(np.ones(3), np.ones((1, 3)))
        assert est.theta.shape == (1,) and isinstance(est.signals, dict)


def test_rls_in_prediction_error_form_is_batch_least_squares():
    rng = np.random.default_rng(3)
    phi = rng.standard_normal((200, 2, 3))
    theta = np.array([1.0, -2.0, 0.5])
    y = phi @ theta + 0.01 * rng.standard_normal((200, 2))
    est = RLSEstimator(np.zeros(3), 1e8, 1.0)
    est.reset(2)
    for k in range(200):
        est.update(y[k] - phi[k] @ est.theta, phi[k].T)
    batch = np.linalg.lstsq(phi.reshape(-1, 3), y.reshape(-1), rcond=None)[0]
    np.testing.assert_allclose(est.theta, batch, atol=1e-6)


def test_gradient_law_is_theta_plus_T_gamma_psi_eps():
    est = GradientEstimator([1.0, 2.0], [[2.0, 0.0], [0.0, 3.0]], 0.01)
    est.update(np.array([1.0, -1.0]), np.array([[1.0, 0.0], [0.0, 2.0]]))
    np.testing.assert_allclose(est.theta, [1.0 + 0.01 * 2.0 * 1.0, 2.0 + 0.01 * 3.0 * -2.0])


def test_physical_projection_restores_a_consistent_full_payload():
    pmap = ParameterMap.for_kind("full")
    proj = PhysicalProjection(pmap)
    theta = np.array([-0.5, 0.1, 0.0, 0.0, 0.2, 0.0, -0.1, 0.0, 0.0, 0.05])
    proj(theta)
    assert theta[0] == 0.0
    theta = np.array([2.0, 0.2, 0.0, 0.1, 0.01, 0.0, 0.5, 0.0, 0.0, 0.01])
    proj(theta)
    c = theta[1:4] / theta[0]
    i_o = np.array(
        [[theta[4], theta[5], theta[7]], [theta[5], theta[6], theta[8]], [theta[7], theta[8], theta[9]]]
    )
    i_c = i_o - theta[0] * (c @ c * np.eye(3) - np.outer(c, c))
    assert inertia_problem(i_c) is None
    np.testing.assert_allclose(theta[:4], [2.0, 0.2, 0.0, 0.1])  # mass and first moment kept


def test_an_estimator_a_controller_cannot_take_is_refused_when_parsed():
    with pytest.raises(ConfigError, match="estimator.type: 'gradient' cannot feed controller 'egeland'"):
        scenarios.load(ROOT / "scenarios/egeland-velocity.toml", {"estimator.type": "gradient"})
    with pytest.raises(ConfigError, match="'rpem' cannot feed controller 'kim_shin'; it takes no estimator"):
        scenarios.from_dict({"controller": {"type": "kim_shin"}, "estimator": {"type": "rpem"}})


@pytest.mark.parametrize(
    "controller, estimator, key, owner",
    [
        ("egeland", {}, "gamma", "estimator type 'rpem'"),  # auto -> rpem has no Gamma
        ("egeland", {"type": "rls"}, "V", "estimator type 'rls'"),
        ("slotine_li", {}, "W", "estimator type 'gradient'"),
        ("computed_torque", {}, "P0", "controller 'computed_torque'"),
    ],
)
def test_estimator_keys_are_a_tagged_union_on_type(controller, estimator, key, owner):
    """A key the chosen estimator type lacks is refused, naming the type and its keys."""
    raw = {"controller": {"type": controller}, "estimator": {**estimator, key: 1.0}}
    with pytest.raises(ConfigError, match=rf"estimator\.{key}: not a key of {owner}.*; its keys are"):
        scenarios.from_dict(raw)


def test_switching_types_keeps_only_the_shared_estimator_keys():
    """A sweep over controller or estimator types shares one base file (P0 and W survive, V goes)."""
    base = ROOT / "scenarios/egeland-velocity.toml"
    rls = scenarios.load(base, {"estimator.type": "rls", "estimator.forgetting": 0.99})
    assert type(rls.estimator).KIND == "rls" and rls.estimator.W == 0.01 and rls.estimator.forgetting == 0.99
    assert not hasattr(rls.estimator, "V")
    sl = scenarios.load(base, {"controller.type": "slotine_li"})
    assert type(sl.estimator).KIND == "gradient" and sl.estimator.theta0 == [0.0]
    ct = scenarios.load(base, {"controller.type": "computed_torque"})
    assert type(ct.estimator).KIND == "none" and ct.estimator.parameters == "mass"
    with pytest.raises(ConfigError, match="estimator.V: not a key of estimator type 'rls'"):
        scenarios.load(base, {"estimator.type": "rls", "estimator.V": 0.1})
