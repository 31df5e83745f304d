"""simulation.torque_limits: clip saturates and counts, flag counts without changing anything."""

import json
from pathlib import Path

import numpy as np
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.cli import main
from adaptarm.model import robots
from adaptarm.model.trajectories import Hold
from adaptarm.output.paths import scenario_path
from adaptarm.scenario import build, scenarios
from adaptarm.sim.loop import simulate

ROOT = Path(__file__).resolve().parents[1]


def _kim_shin(mode: str):
    """Kim & Shin's step with 5 kg and no pre-roll, shortened to the first 0.6 s (joint 2 saturates)."""
    sc = scenarios.load(
        scenario_path("kim-shin-step"),
        {
            "payload.mass_kg": 5.0,
            "simulation.pre_roll_s": 0.0,
            "simulation.duration_s": 0.6,
            "simulation.torque_limits": mode,
        },
    )
    return build.run(sc)


def test_kim_shin_clipped_torque_never_exceeds_the_limit_and_every_clipped_sample_is_counted():
    res = _kim_shin("clip")
    lim = np.asarray(res.robot.torque_limits_Nm)
    m = res.metrics()
    assert res.status == "torque_limited" and m["flags"] == ["torque_limited"]
    assert np.all(np.abs(res.tau) <= lim)
    # A clipped sample holds exactly +-limit; an unclipped one lands there with probability zero.
    at_limit = (np.abs(res.tau) == lim).sum(axis=0)
    assert m["saturated_samples"] == at_limit.tolist()
    assert at_limit[1] > 10 and m["torque_limit_exceeded"] is True and m["torque_limits"] == "clip"


def test_flag_applies_the_torque_unclipped_and_counts_the_samples_over_the_limit():
    flag, off = _kim_shin("flag"), _kim_shin("off")
    np.testing.assert_array_equal(flag.tau, off.tau)  # flag changes nothing that is applied
    np.testing.assert_array_equal(flag.q, off.q)
    over = (np.abs(flag.tau) > flag.robot.torque_limits_Nm).sum(axis=0)
    assert flag.metrics()["saturated_samples"] == over.tolist() and over[1] > 10
    assert off.metrics()["saturated_samples"] is None and off.metrics()["torque_limit_exceeded"] is None


def test_an_unknown_torque_limit_mode_is_refused():
    robot = robots.get("puma600")
    with pytest.raises(ConfigError, match="simulation.torque_limits: must be one of clip, flag, off"):
        simulate(
            robot, None, Hold(robot.poses["flat"]), duration_s=0.01, sample_period_s=1e-3,
            torque_limits="saturate",
        )  # fmt: skip


def test_run_warns_once_when_a_torque_limit_is_exceeded(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(ROOT / "scenarios/egeland-velocity.toml"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert m["torque_limit_exceeded"] is True and m["saturated_samples"][2] > 0
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "over the limit, applied unclipped" in warnings[0]
    counts = ", ".join(str(c) for c in m["saturated_samples"])
    assert f"in {counts} samples per joint" in warnings[0]


# ---------------------------------------------------------------------------- estimators under clipping
def _panda_overloaded(controller: str, freeze: bool, duration_s: float = 3.0):
    """15 kg on the Panda (rated 3 kg): joints 2, 4 and 6 saturate for most of the move."""
    raw = {
        "robot": {"name": "panda"},
        "payload": {"mass_kg": 15.0},
        "controller": {"type": controller},
        "estimator": {"freeze_while_clipped": freeze},
        "reference": {"type": "quintic", "start_pose": "ready", "target_pose": "reach", "move_time_s": 2.0},
        "simulation": {"duration_s": duration_s, "torque_limits": "clip"},
    }
    return build.run(scenarios.from_dict(raw))


@pytest.mark.parametrize("controller", ["egeland", "slotine_li"])
def test_an_estimate_that_runs_away_under_clipping_is_reported_and_freezing_prevents_it(controller):
    learning = _panda_overloaded(controller, freeze=False)
    th = learning.signals["theta_hat"][:, 0]
    assert learning.status == "estimate_diverged"
    assert {"estimate_diverged", "torque_limited"} <= set(learning.flags)
    assert np.max(np.abs(th - 15.0)) > 15.0 + 15.0  # away from the truth by more than the load
    assert learning.message.startswith("estimate_diverged: the mass estimate reached")
    assert "torque_limited: torque clipped on" in learning.message
    frozen = _panda_overloaded(controller, freeze=True)
    m = frozen.metrics()
    th = frozen.signals["theta_hat"][:, 0]
    assert np.all(np.isfinite(th)) and 0.0 <= th.min() and th.max() <= 2 * 15.0
    # Frozen, it does not run away; but the arm sags under 5x its rated load and the estimator
    # is held for most of the run: not "ok" (issue 23).
    assert frozen.meta["backend"] == "native" and m["torque_limited"]  # freeze has its twin (issue 23)
    assert frozen.status == "tracking_failed" and "torque_limited" in frozen.flags
    if controller == "egeland":  # held at its start for almost the whole run while the arm sags
        assert set(frozen.flags) == {"tracking_failed", "estimate_stalled", "torque_limited"}


def test_the_cli_exits_1_with_one_line_when_the_estimate_runs_away(tmp_path, capsys):
    text = (
        'name = "overload"\n[robot]\nname = "panda"\n[payload]\nmass_kg = 15.0\n'
        '[controller]\ntype = "egeland"\n[estimator]\nfreeze_while_clipped = false\n'
        '[reference]\ntype = "quintic"\nstart_pose = "ready"\ntarget_pose = "reach"\nmove_time_s = 2.0\n'
        '[simulation]\nduration_s = 3.0\ntorque_limits = "clip"\n'
    )
    (tmp_path / "s.toml").write_text(text)
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("adaptarm: estimate_diverged: the mass estimate reached")
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["status"] == "estimate_diverged" and m["torque_limited"] is True  # it was clipped
    assert m["flags"][0] == "estimate_diverged" and "torque_limited" in m["flags"]


def test_the_controller_is_told_when_the_torque_it_held_was_clipped():
    """Measurement.torque_clipped at sample k is whether tau(k-1) was clipped."""
    robot = robots.get("puma600")

    class Bang:
        name, signals = "bang", {}

        def reset(self, t_s, measurement, sample_period_s):
            self.k, self.flags = 0, []

        def step(self, t_s, measurement, reference):
            self.flags.append(measurement.torque_clipped)
            self.k += 1
            big = 10.0 * np.asarray(robot.torque_limits_Nm)
            return big if self.k % 3 == 0 else np.zeros(robot.n)  # every third command is clipped

    c = Bang()
    simulate(robot, c, Hold(robot.poses["flat"]), duration_s=0.02, sample_period_s=1e-3, torque_limits="clip")
    expected = [False] + [(k % 3 == 0) for k in range(1, len(c.flags))]
    assert c.flags == expected
    c2 = Bang()
    simulate(
        robot, c2, Hold(robot.poses["flat"]), duration_s=0.02, sample_period_s=1e-3, torque_limits="flag"
    )
    assert not any(c2.flags)  # nothing is clipped under "flag"
