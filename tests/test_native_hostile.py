"""Every binding of the native core refuses a wrong size, kind or non-finite value with a one-line
ValueError and never crashes the interpreter (issue #25: "segfaults and unchecked native calls").

The calls run in a child process (:mod:`support.native_attacks`): a crash (exit 139) there is
reported with the call that caused it instead of killing the test run.
"""

import pytest
from support import native_attacks

from adaptarm.sim import native

pytestmark = pytest.mark.skipif(not native.available(), reason=native.IMPORT_ERROR)

# The issue's examples: each is one call of the catalogue.
ISSUE_EXAMPLES = (
    "Plant friction 1 viscous empty",
    "Plant friction 1 smoothing empty",
    "Plant friction 2 a empty",
    "Plant.friction_kind = 99",
    "ComputedTorque.step before reset",
    "KimShinAMFC.H empty",
    "run: LoopInput.steps_per_sample = -1",
    "run: LoopInput.plant_step_s = nan",
    "EgelandAdaptiveCT.P0 one row and column more",
)


@pytest.fixture(scope="module")
def results():
    return native_attacks.run_fixed()


def test_no_binding_call_crashes(results):
    crashes = [(label, outcome) for _, _, outcome, label in results if outcome.startswith("crash")]
    assert crashes == []


def test_every_violation_is_refused_with_a_value_error(results):
    missed = [(label, outcome) for _, refuse, outcome, label in results if refuse and outcome != "refused"]
    assert missed == []


def test_legal_edge_values_run_or_are_refused_cleanly(results):
    bugs = [
        (label, outcome)
        for _, _, outcome, label in results
        if outcome.startswith("traceback") or outcome == "nan"
    ]
    assert bugs == []


def test_the_catalogue_covers_every_binding_and_the_issue_examples(results):
    labels = {label for _, _, _, label in results}
    for example in ISSUE_EXAMPLES:
        assert example in labels, example
    bindings = {label.split(".")[0].split(" ")[0] for label in labels}
    for name in native_attacks.CASES:
        assert name.split(" ")[0] in bindings
    assert {"Plant", "run:", "floor_step_us", "format_csv_rows"} <= bindings
    assert sum(refuse for _, refuse, _, _ in results) > 1000


def test_the_driver_reports_a_crash_and_carries_on():
    """The harness itself: a call that segfaults is reported as a crash (exit -11, SIGSEGV) at its
    index, and the calls after it still run."""
    out = native_attacks._drive(["selftest"])
    assert [(i, o) for i, _, o, _ in out] == [(0, "refused"), (1, "crash (exit -11)"), (2, "ran")]


# ------------------------------------------------------------------ the Python side of the twin rules
def test_supports_says_why_not_and_both_backends_ask_it():
    """One check: a plan whose controller has no twin (a user's subclass) is not native; ``auto``
    falls back with that reason, ``native`` refuses with it, ``run_plan`` too. Torque limits are
    no reason: every estimator.clipped_torque mode has its twin (issue 23 item 2)."""
    from adaptarm.base.errors import ConfigError
    from adaptarm.control.controllers.computed_torque import ComputedTorque
    from adaptarm.sim.loop import simulate

    class UserCT(ComputedTorque):
        pass

    for mode in ("freeze", "applied", "ignore"):
        clipped = native_attacks.plan_of(
            "EgelandAdaptiveCT", **{"simulation.torque_limits": "clip", "estimator.clipped_torque": mode}
        )
        assert native.supports(clipped) and native.supports(clipped).reason is None, mode
    plan = native_attacks.plan_of("ComputedTorque", **{"simulation.torque_limits": "clip"})
    plan.controller = UserCT(plan.controller.robot)
    support = native.supports(plan)
    assert not support and "UserCT" in support.reason and "no native twin" in support.reason
    with pytest.raises(ConfigError, match="no native twin"):
        native.run_plan(plan)
    args = dict(
        duration_s=0.03,
        sample_period_s=plan.T,
        plant_step_s=plan.h,
        measurement=plan.meas_model,
        torque_limits="clip",
    )
    res = simulate(plan.plant, plan.controller, _reference(plan), backend="auto", **args)
    assert res.meta["backend"] == "python" and "no native twin" in res.meta["backend_reason"]
    with pytest.raises(ConfigError, match="native: .*no native twin"):
        simulate(plan.plant, plan.controller, _reference(plan), backend="native", **args)


def _reference(plan):
    from adaptarm.model.trajectories import Hold

    return Hold(plan.q0)


def test_a_refusal_of_the_core_is_a_one_line_config_error():
    """What Python lets through and the core refuses (here a NaN speed limit) is a ConfigError
    naming the core's argument, not a ValueError traceback."""
    from adaptarm.base.errors import ConfigError

    plan = native_attacks.plan_of("ComputedTorque")
    plan.max_speed_rad_s = float("nan")
    with pytest.raises(
        ConfigError, match=r"^simulation.backend: the native core refused max_speed_rad_s: "
    ) as exc:
        native.run_plan(plan)
    assert "\n" not in str(exc.value)


def test_the_exported_case_is_the_loop_input_and_the_controllers_arguments(tmp_path):
    """write_case writes every LoopInput field under its name and the controller's own filter
    cut-off (it wrote 50 Hz whatever the controller's before)."""
    import numpy as np

    from adaptarm.control.controllers.computed_torque import ComputedTorque

    plan = native_attacks.plan_of("ComputedTorque")
    ct = ComputedTorque(plan.controller.robot, velocity_filter_cutoff_hz=30.0)
    loop = native.loop_input(plan)
    native.write_case(tmp_path, plan.robots, ct, loop)
    rows = {ln.split(" ", 1)[0]: ln.split(" ") for ln in (tmp_path / "arrays.txt").read_text().splitlines()}
    assert set(type(loop).FIELDS) <= set(rows)
    assert float.fromhex(rows["velocity_filter_cutoff_hz"][3]) == 30.0
    times = [float.fromhex(x) for x in rows["times"][3:]]
    assert np.array_equal(times, loop.times)
