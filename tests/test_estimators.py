"""The estimator protocol: one predictor, several estimators; one estimator, several callers."""

import dataclasses
import typing
from pathlib import Path

import numpy as np
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.control.estimators import (
    GradientEstimator,
    ParameterEstimator,
    PhysicalProjection,
    RLSEstimator,
    RPEMEstimator,
)
from adaptarm.model.payload import ParameterMap, inertia_problem
from adaptarm.scenario import build, scenarios
from adaptarm.sim.verdict import is_failure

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
    assert not is_failure(res.status)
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


def test_a_record_written_before_the_tagged_union_still_loads(tmp_path):
    """Old scenario.json files hold every estimator key for every controller; they are migrated."""
    import json

    from adaptarm.scenario.record import load_record, scenario_record

    for base, extra in (("egeland-velocity", {"forgetting": 1.0, "gamma": 5.0, "project": True}),
                        ("kim-shin-step", {"P0": 1.0, "V": 0.01, "W": 1e-6, "gamma": 5.0})):  # fmt: skip
        sc = scenarios.load(ROOT / f"scenarios/{base}.toml")
        rec = scenario_record(sc)
        rec["estimator"] |= extra  # what the flat [estimator] section wrote
        run = tmp_path / base
        run.mkdir()
        (run / "scenario.json").write_text(json.dumps(rec))
        (run / ".adaptarm-run").write_text("")
        assert load_record(run).estimator == sc.estimator
    rec["estimator"]["P00"] = 1.0  # a key of no estimator is still refused
    (run / "scenario.json").write_text(json.dumps(rec))
    with pytest.raises(ConfigError, match="estimator.P00"):
        load_record(run)


def test_a_scenario_built_in_code_gets_its_controllers_estimator():
    from adaptarm.control.controllers.baselines import SlotineLiConfig
    from adaptarm.control.controllers.egeland import EgelandConfig

    assert type(scenarios.Scenario(controller=EgelandConfig()).estimator).KIND == "rpem"
    assert type(scenarios.Scenario(controller=SlotineLiConfig()).estimator).KIND == "gradient"
    sc = scenarios.load(ROOT / "scenarios/egeland-velocity.toml")
    swapped = dataclasses.replace(sc, controller=SlotineLiConfig())
    assert type(swapped.estimator).KIND == "gradient" and swapped.estimator.theta0 == [0.0]


def test_a_typo_survives_a_type_switch_and_is_refused(tmp_path):
    text = (ROOT / "scenarios/egeland-velocity.toml").read_text().replace("P0 = 1.0", "P00 = 1.0")
    (tmp_path / "typo.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"estimator.P00: not a key of estimator type 'rls' \(did you mean"):
        scenarios.load(tmp_path / "typo.toml", {"estimator.type": "rls"})
    bad_type = text.replace("P00 = 1.0", 'type = "rpme"')  # an unknown type is not dropped by a switch
    (tmp_path / "type.toml").write_text(bad_type)
    with pytest.raises(ConfigError, match="estimator.type: 'rpme' is not one of"):
        scenarios.load(tmp_path / "type.toml", {"controller.type": "slotine_li"})


def test_a_plugin_listing_an_unknown_estimator_gets_a_config_error():
    from adaptarm.base.schema import key
    from adaptarm.scenario import registry

    @dataclasses.dataclass(frozen=True)
    class OddConfig:
        ESTIMATORS: typing.ClassVar[tuple[str, ...]] = ("ekf",)
        type: str = key("odd", "str", "", "Controller type.")

    registry.register_controller("odd", OddConfig, lambda ctx, cfg: None)
    try:
        with pytest.raises(ConfigError, match=r"lists unknown estimator types \['ekf'\]"):
            scenarios.from_dict({"controller": {"type": "odd"}})
    finally:
        registry.unregister_controller("odd")


def test_a_sweep_case_may_include_an_estimator_only_fragment(tmp_path):
    from adaptarm.studies.sweep.spec import load_sweep

    (tmp_path / "tight.toml").write_text("[estimator]\nV = 1e-4\n")
    (tmp_path / "rls.toml").write_text('[estimator]\ntype = "rls"\nforgetting = 0.99\n')
    (tmp_path / "s.toml").write_text(
        f'name = "est"\nbase = "{ROOT / "scenarios/egeland-velocity.toml"}"\n'
        '[cases.estimator.tight]\ninclude = "tight.toml"\n[cases.estimator.rls]\ninclude = "rls.toml"\n'
    )
    sweep = load_sweep(tmp_path / "s.toml")
    assert len(sweep.runs) == 2
    (tmp_path / "tight.toml").write_text("[estimator]\nVV = 1e-4\n")  # checked per run, with its controller
    with pytest.raises(ConfigError, match="estimator.VV"):
        load_sweep(tmp_path / "s.toml")
