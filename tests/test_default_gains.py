"""Default gains that fit every built-in arm (issue 23): every built-in controller, with its
defaults, on every built-in arm's ``adaptarm inspect --scenario-out`` starter, at 0 kg and at
the arm's rated payload."""

import tomllib

import numpy as np
import pytest

from adaptarm.control.controllers.kim_shin import ADAPTATION_PER_INERTIA
from adaptarm.model import robots
from adaptarm.output.paths import scenario_path
from adaptarm.scenario import build, scenarios
from adaptarm.tools.inspection import inspect, starter_scenario


def _starter(tmp_path, name: str) -> dict:
    path = tmp_path / f"{name}.toml"
    path.write_text(starter_scenario(inspect(name), path))
    return tomllib.loads(path.read_text())


@pytest.mark.parametrize("name", robots.names())
def test_every_controller_with_defaults_runs_on_every_arms_starter(tmp_path, name):
    raw0 = _starter(tmp_path, name)
    rated = robots.get(name).rated_payload_kg
    bad = []
    for controller in scenarios.CONTROLLERS:
        for mass in (0.0, rated):
            raw = {k: dict(v) if isinstance(v, dict) else v for k, v in raw0.items()}
            raw["controller"] = {"type": controller}
            raw["payload"] = {"mass_kg": mass}
            if controller != "egeland":
                raw.pop("estimator", None)
            res = build.run(scenarios.from_dict(raw))
            allowed = {"ok", "torque_limited"}
            if mass > 0:
                allowed |= {"estimate_unsettled"}  # still converging at the end of the 3 s starter
            assert "diverged" not in res.flags and "estimate_diverged" not in res.flags, (
                name,
                controller,
                mass,
            )
            if res.status not in allowed:
                bad.append((controller, mass, res.status, res.message))
    assert bad == []


def test_kim_shin_default_adaptation_gains_scale_with_the_arm():
    """F_i = M_i = 2000 D_ii(q_design): the adaptive gains move at the same rate relative to
    K_p = omega^2 D on every joint; omega is the 20 rad/s bandwidth for a non-model reference."""
    sc = scenarios.from_dict(
        {
            "robot": {"name": "panda"},
            "controller": {"type": "kim_shin"},
            "reference": {
                "type": "quintic",
                "start_pose": "ready",
                "target_pose": "reach",
                "move_time_s": 1.0,
            },
        }
    )
    setup = build.build(sc)
    c = setup.controller
    d = np.diag(setup.model_robot.with_payload(None).mass_matrix(c.q_design_rad))
    np.testing.assert_allclose(c.F, ADAPTATION_PER_INERTIA * d)
    np.testing.assert_allclose(c.M, ADAPTATION_PER_INERTIA * d)
    np.testing.assert_allclose(c.omega, 20.0)
    np.testing.assert_allclose(c.K_y[:, : c.n], np.diag(400.0 * d))
    explicit = build.build(
        sc.with_overrides({"controller.F": 2000.0, "controller.natural_frequency_rad_s": 3.0})
    )
    np.testing.assert_allclose(explicit.controller.F, 2000.0)
    np.testing.assert_allclose(explicit.controller.omega, 3.0)


def test_kim_shin_defaults_follow_a_reference_model():
    sc = scenarios.load(scenario_path("kim-shin-step"), {})
    raw = {
        "robot": {"name": "puma600"},
        "controller": {"type": "kim_shin"},
        "reference": {
            "type": "reference_model",
            "command": "step",
            "start_pose": "flat",
            "target_pose": "raised",
            "natural_frequency_rad_s": 4.0,
        },
    }
    c = build.build(scenarios.from_dict(raw)).controller
    np.testing.assert_allclose(c.omega, 4.0)  # the reference model's own, no mismatch error
    assert sc.controller.F == 2000.0  # the paper's scenario pins its gains


@pytest.mark.parametrize("name", ["panda", "iiwa14"])
def test_kim_shin_with_2_kg_on_the_panda_and_iiwa14_starters_no_longer_diverges(tmp_path, name):
    """The issue's runs: they diverged at 1.95 s (Panda) and 1.23 s (iiwa14) with the fixed gains."""
    raw = _starter(tmp_path, name)
    raw["controller"] = {"type": "kim_shin"}
    raw["payload"] = {"mass_kg": 2.0}
    raw.pop("estimator", None)
    res = build.run(scenarios.from_dict(raw))
    assert res.status == "ok", res.message
    assert np.degrees(np.abs(res.error[res.t >= 0.5])).max() < 10.0


def _design_inertias(robot, q, load_kg):
    from adaptarm.model.payload import Payload

    loaded = robot.with_payload(Payload.point_mass(load_kg)) if load_kg else robot
    return np.diag(robot.mass_matrix(q)), np.diag(loaded.mass_matrix(q))


@pytest.mark.parametrize("name", ["iiwa14", "panda", "puma560"])
def test_fixed_model_gains_give_the_bandwidth_at_the_rated_load(name):
    """Torque stiffness of every fixed-model loop is w^2 m_i(rated load), unless the sample
    period caps it (then kd h / m_eff = 1/2 exactly and the damping ratio is kept)."""
    from adaptarm.control.controllers.base import (
        SAMPLED_DAMPING_LIMIT,
        bandwidth_gains,
        lightest_joint_inertias,
    )

    robot = robots.get(name)
    q = robot.home_pose
    w, h, load = 20.0, 1e-3, robot.rated_payload_kg
    m0, m = _design_inertias(robot, q, load)
    free = bandwidth_gains(robot, w, 1.0, q, design_load_kg=load)
    np.testing.assert_allclose(m0 * free["kp_per_s2"], w * w * np.maximum(m, m0), rtol=1e-12)
    np.testing.assert_allclose(free["kp_Nm_per_rad"], w * w * m, rtol=1e-12)
    np.testing.assert_allclose(free["kd_Nms_per_rad"] ** 2 / (4 * m * free["kp_Nm_per_rad"]), 1.0, rtol=1e-12)
    capped = bandwidth_gains(robot, w, 1.0, q, design_load_kg=load, sample_period_s=h)
    m_eff = lightest_joint_inertias(robot, q)
    assert np.all(m_eff <= (1 + 1e-9) / np.diag(np.linalg.inv(robot.mass_matrix(q))))
    assert np.all(m_eff > 0)
    ratio = capped["kd_Nms_per_rad"] * h / m_eff
    assert np.all(ratio <= SAMPLED_DAMPING_LIMIT * (1 + 1e-12))
    cut = capped["kd_Nms_per_rad"] < free["kd_Nms_per_rad"]
    np.testing.assert_allclose(ratio[cut], SAMPLED_DAMPING_LIMIT, rtol=1e-12)
    zeta2 = capped["kd_Nms_per_rad"] ** 2 / (4 * m * capped["kp_Nm_per_rad"])
    np.testing.assert_allclose(zeta2, 1.0, rtol=1e-12)  # same damping ratio at the design load
    assert np.all(capped["kd_per_s"] * h <= SAMPLED_DAMPING_LIMIT * (1 + 1e-12))


def test_design_load_zero_is_the_bare_robot_design_of_the_papers():
    from adaptarm.control.controllers.base import bandwidth_gains, design_inertia

    robot = robots.get("iiwa14")
    g = bandwidth_gains(robot, 20.0, 1.0, robot.home_pose, design_load_kg=0.0)
    np.testing.assert_array_equal(g["kp_per_s2"], np.full(robot.n, 400.0))
    np.testing.assert_array_equal(g["kp_Nm_per_rad"], 400.0 * design_inertia(robot, robot.home_pose))


def test_rated_design_load_is_the_default_and_zero_turns_it_off(tmp_path):
    raw = _starter(tmp_path, "iiwa14")
    raw["controller"] = {"type": "computed_torque"}
    raw.pop("estimator", None)
    default = build.build(scenarios.from_dict(raw)).controller
    raw["controller"]["design_load_kg"] = 0.0
    bare = build.build(scenarios.from_dict(raw)).controller
    np.testing.assert_array_equal(bare.kp, 400.0)
    assert np.all(default.kp >= bare.kp) and default.kp.max() > 4 * 400.0  # the light wrist


def test_without_the_design_load_the_rated_iiwa14_is_a_tracking_failure(tmp_path):
    """The verdict is not always ok: the bare-robot design (the papers' choice) sags under 14 kg."""
    raw = _starter(tmp_path, "iiwa14")
    raw["controller"] = {"type": "computed_torque", "design_load_kg": 0.0}
    raw["payload"] = {"mass_kg": 14.0}
    raw.pop("estimator", None)
    res = build.run(scenarios.from_dict(raw))
    assert res.status == "tracking_failed", res.message
