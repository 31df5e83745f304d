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

# Fixed-gain or slow controllers that do not hold the iiwa14's rated 14 kg on its light wrist
# (D_77 = 0.001 kg m^2) within the 20 deg tracking tolerance: the arm sags or lags; it never
# diverges. Every other (arm, controller, load) must end ok or torque_limited.
RATED_TRACKING_FAILURES = {
    ("iiwa14", "computed_torque"),  # nominal model, payload unknown: the wrist sags
    ("iiwa14", "pd_gravity"),
    ("iiwa14", "slotine_li"),
    ("iiwa14", "kim_shin"),
}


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
                if (name, controller) in RATED_TRACKING_FAILURES:
                    allowed |= {"tracking_failed"}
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
