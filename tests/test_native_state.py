"""Issue 25: a controller's state after a run is the same whichever backend ran.

After a native run the Python object is reset as the loop resets it and loaded with its C++
twin's final state (:meth:`adaptarm.control.twin_state.TwinState.load_native_state`). Here every
twinned controller type runs the same scenario once per backend, on two objects built alike, and
the *whole* state of the two objects (every attribute reachable from them) is compared; then each
object runs again on the other backend and must give the first run's result.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from test_native import KIM_SHIN_FULL_MATRICES

from adaptarm.base.errors import ConfigError
from adaptarm.output.paths import scenario_dir
from adaptarm.scenario import build, scenarios
from adaptarm.sim import native

pytestmark = pytest.mark.skipif(not native.available(), reason=native.IMPORT_ERROR)

TOL = 1e-9
ZERO_SCALE = 1e-12  # as tests/test_native.py: rounding noise on a quantity that is exactly zero


def _short(path: str, **over) -> scenarios.Scenario:
    base = {"simulation.duration_s": 0.4, "simulation.pre_roll_s": 0.0}
    return scenarios.load(scenario_dir() / path).with_overrides({**base, **over})


_POSITION = "egeland-position.toml"
# Kim-Shin with a load and its pre-roll (the gains adapt from the first sample), as tests/test_native.py.
_KIM_SHIN = {"payload.mass_kg": 2.5, "simulation.pre_roll_s": 0.3, "simulation.duration_s": 0.6}
# One scenario per twinned controller type (and estimator), position-only and clipped where the
# law has state that depends on it; each with measurement noise so that the filters see it.
SCENARIOS = {
    "computed_torque": _short(_POSITION, **{"controller.type": "computed_torque"}),
    "pd_gravity": _short(
        _POSITION, **{"controller.type": "pd_gravity", "measurement.position_noise_std_rad": 1e-5}
    ),
    "egeland_rpem_applied": _short(_POSITION, **{"simulation.torque_limits": "clip"}),
    "egeland_rpem_freeze_information": _short(
        "egeland-puma560-p4.toml",
        **{"simulation.torque_limits": "clip", "estimator.clipped_torque": "freeze"},
    ),
    "egeland_rls_pv": _short("egeland-velocity.toml", **{"estimator.type": "rls"}),
    "slotine_li": _short(
        _POSITION,
        **{
            "controller.type": "slotine_li",
            "estimator.type": "gradient",
            "measurement.position_noise_std_rad": 1e-5,
        },
    ),
    "craig_hsu_sastry_clipped": _short(
        _POSITION,
        **{
            "controller.type": "craig_hsu_sastry",
            "estimator.type": "gradient",
            "simulation.torque_limits": "clip",
        },
    ),
    "kim_shin": _short("kim-shin-step.toml", **{"measurement.mode": "position", **_KIM_SHIN}),
    "kim_shin_full": _short("kim-shin-step.toml", **{**_KIM_SHIN, **KIM_SHIN_FULL_MATRICES}),
}


def _tree(obj, path: str = "", out: dict | None = None, seen: set | None = None) -> dict:
    """Every attribute reachable from ``obj``, flattened to ``{path: leaf}``: arrays, numbers,
    strings and ``None`` as they are; a Pinocchio model as its inertias (the regressor's follows
    the estimate); Pinocchio data (the caches of the last call) and the arm's description (the
    configuration, shared) by type only; anything else without attributes by type."""
    out = {} if out is None else out
    seen = set() if seen is None else seen
    if isinstance(obj, np.ndarray) or obj is None or isinstance(obj, (bool, int, float, str, np.generic)):
        out[path] = obj
    elif isinstance(obj, pin.Model):
        out[path] = np.array([np.asarray(i.toDynamicParameters()) for i in obj.inertias])
    elif isinstance(obj, (dict, list, tuple)):
        items = obj.items() if isinstance(obj, dict) else enumerate(obj)
        out[path] = type(obj).__name__
        for k, v in items:
            _tree(v, f"{path}[{k}]", out, seen)
    elif isinstance(obj, pin.Data) or type(obj).__name__ == "Robot" or not hasattr(obj, "__dict__"):
        out[path] = type(obj).__name__
    elif id(obj) not in seen:
        seen.add(id(obj))
        out[path] = type(obj).__name__
        for k, v in vars(obj).items():
            _tree(v, f"{path}.{k}", out, seen)
    return out


def _same_leaf(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        if a.shape != b.shape:
            return False
        if a.size == 0:
            return True
        scale = max(np.abs(a).max(), np.abs(b).max(), ZERO_SCALE)
        return bool(np.all(np.abs(a - b) <= TOL * scale))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or abs(a - b) <= TOL * max(abs(a), abs(b))
    return type(a) is type(b) and a == b


def _assert_same_state(a, b) -> None:
    ta, tb = _tree(a), _tree(b)
    assert ta.keys() == tb.keys(), sorted(ta.keys() ^ tb.keys())
    different = [k for k in ta if not _same_leaf(ta[k], tb[k])]
    assert different == [], different


def _run(setup: build.Setup, backend: str):
    setup.rng = np.random.default_rng(setup.scenario.simulation.seed)  # the same noise every run
    res = setup.simulate(backend=backend)
    assert res.meta["backend"] == backend
    return res


def _same_result(ra, rb) -> None:
    assert ra.status == rb.status
    for name in ("q", "tau"):
        assert _same_leaf(getattr(ra, name), getattr(rb, name)), name
    for name in ra.signals:
        assert _same_leaf(ra.signals[name], rb.signals[name]), name


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_the_state_after_a_run_is_the_same_whichever_backend_ran(name):
    sc = SCENARIOS[name]
    py, nat = build.build(sc), build.build(sc)
    assert type(py.controller) is type(nat.controller)
    assert native.unsupported_reason(py.plant, py.controller) is None
    rp, rn = _run(py, "python"), _run(nat, "native")
    _same_result(rp, rn)
    _assert_same_state(py.controller, nat.controller)
    state = nat.controller.native_state()
    assert state.keys() == set(nat.controller.native_state_names())
    if "theta_hat" in rn.signals:  # the inspectable estimate is the run's last one, not theta0
        assert _same_leaf(state["estimator.theta"], rn.signals["theta_hat"][-1])
    # The same objects again, each on the other backend: the first run's result.
    _same_result(rp, _run(py, "native"))
    _same_result(rn, _run(nat, "python"))
    _assert_same_state(py.controller, nat.controller)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_without_the_twin_state_the_objects_differ(name, monkeypatch):
    """The comparison bites: a native run that only resets the object (the state of the twin
    not loaded) leaves it unlike the Python run's, in the twin's entries."""
    sc = SCENARIOS[name]
    py, nat = build.build(sc), build.build(sc)
    _run(py, "python")

    def reset_only(controller, twin, loop):
        m = native._first_measurement(loop)
        controller.reset(float(loop.times[0]), m, float(loop.sample_period_s))

    monkeypatch.setattr(native, "_adopt_twin_state", reset_only)
    _run(nat, "native")
    ta, tb = _tree(py.controller), _tree(nat.controller)
    different = {k for k in ta if k not in tb or not _same_leaf(ta[k], tb[k])}
    loaded = {f".{n}" for n in nat.controller.native_state_names()}
    assert len(different & loaded) >= len(loaded) // 2, (sorted(different), sorted(loaded))


def test_a_twin_out_of_step_is_refused_before_anything_is_written():
    """load_native_state checks the names first: a twin that names another state (an extension
    built from an older cpp/) is a one-line error, and the object is left as it was."""
    setup = build.build(SCENARIOS["egeland_rpem_applied"])
    _run(setup, "native")
    ctrl = setup.controller
    state = ctrl.native_state()
    before = ctrl.estimator.theta.copy()
    bad = dict(state, **{"estimator.theta": before + 1.0})
    del bad["predictor.Z1"]
    with pytest.raises(ConfigError, match="predictor.Z1"):
        ctrl.load_native_state(bad)
    assert np.array_equal(ctrl.estimator.theta, before)


def test_a_user_controller_is_never_touched():
    """A controller without a twin runs on python and keeps what it recorded (the reverted
    attempt reset every controller after a run)."""
    from adaptarm.control.controllers.computed_torque import ComputedTorque

    class Recording(ComputedTorque):
        def step(self, t_s, measurement, reference):
            self.steps = getattr(self, "steps", 0) + 1
            return super().step(t_s, measurement, reference)

    setup = build.build(SCENARIOS["computed_torque"])
    setup.controller = Recording(setup.model_robot, kp_per_s2=400.0, kd_per_s=40.0)
    res = setup.simulate(backend="auto")
    assert res.meta["backend"] == "python"
    assert setup.controller.steps == res.t.size


def test_keep_controller_state_false_skips_the_state_copy_and_leaves_the_result_alone():
    """A sweep worker discards the controller: the copy of the twin's final state is skipped (the
    object keeps its initial estimate, not the run's last), and the result is the same."""
    sc = SCENARIOS["egeland_rpem_applied"]
    kept, skipped = build.build(sc), build.build(sc)
    theta0 = skipped.controller.estimator.theta.copy()
    for s in (kept, skipped):
        s.rng = np.random.default_rng(s.scenario.simulation.seed)
    rk = kept.simulate(backend="native")
    rs = skipped.simulate(backend="native", keep_controller_state=False)
    _same_result(rk, rs)
    assert _same_leaf(kept.controller.estimator.theta, rk.signals["theta_hat"][-1])
    assert _same_leaf(skipped.controller.estimator.theta, theta0)
    assert not _same_leaf(theta0, rk.signals["theta_hat"][-1])
    with pytest.raises(TypeError, match="keep_controller_state"):
        skipped.simulate(backend="native", keep_controller_state="no")
