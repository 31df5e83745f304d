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
    assert {"Plant", "run:", "floor_step_us"} <= bindings
    assert sum(refuse for _, refuse, _, _ in results) > 1000


def test_the_driver_reports_a_crash_and_carries_on():
    """The harness itself: a call that segfaults is reported as a crash (exit -11, SIGSEGV) at its
    index, and the calls after it still run."""
    out = native_attacks._drive(["selftest"])
    assert [(i, o) for i, _, o, _ in out] == [(0, "refused"), (1, "crash (exit -11)"), (2, "ran")]
