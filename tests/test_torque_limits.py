"""simulation.torque_limits: clip saturates and counts, flag counts without changing anything."""

import json
from pathlib import Path

import numpy as np
import pytest

from adaptarm import build, robots, scenarios
from adaptarm.cli import main
from adaptarm.errors import ConfigError
from adaptarm.paths import scenario_path
from adaptarm.simulation import simulate
from adaptarm.trajectories import Hold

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
    assert res.status == "ok"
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
