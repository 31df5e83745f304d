"""What a sweep worker derives once from the objects its runs share: the same values, never stale.

Inside :func:`adaptarm.base.memo.memoizing` (a sweep worker's ``BuildCache.active``) the
controller gains' inertias, the regressor's arrays, the reference check and the native models
are computed once per robot, model or sampled reference; every other input is part of the key,
so that a changed one is computed afresh. The native plant of a robot with a payload is the
bare model read once with the tool body's inertia set: the same model, bit for bit, as its text.
"""

import gc
import warnings

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.base.memo import LRU, Memo, memoized, memoizing
from adaptarm.control.controllers.base import bandwidth_gains
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.regressor import PayloadRegressor, regressor_native_args
from adaptarm.model.trajectories import SumOfSines
from adaptarm.sim import native
from adaptarm.sim.loop import plan_loop

NATIVE = pytest.mark.skipif(not native.available(), reason="needs the native extension")


@pytest.fixture(scope="module")
def puma():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return robots.get("puma560")


def test_the_lru_holds_its_objects_and_never_answers_for_another_one():
    lru, calls = LRU(2), []

    def make(v):
        calls.append(v)
        return v

    a = object()
    assert lru.get((id(a), 1), lambda: make("a1"), held=(a,)) == "a1"
    assert lru.get((id(a), 1), lambda: make("again"), held=(a,)) == "a1"  # a hit
    b = object()
    assert lru.get((id(a), 1), lambda: make("b1"), held=(b,)) == "b1"  # same key, another object
    lru.get(2, lambda: make("two"))
    lru.get(3, lambda: make("three"))  # the oldest entry goes
    assert lru.get((id(a), 1), lambda: make("b1 again"), held=(b,)) == "b1 again"
    assert calls == ["a1", "b1", "two", "three", "b1 again"]
    assert (lru.hits, lru.misses) == (1, 5)


def test_memoized_computes_afresh_outside_the_block_and_once_inside():
    obj, calls = object(), []

    def make():
        calls.append(1)
        return len(calls)

    assert memoized("k", (obj,), 1, make) == 1
    assert memoized("k", (obj,), 1, make) == 2  # no memo: afresh
    with memoizing(Memo()) as memo:
        assert memoized("k", (obj,), 1, make) == 3
        assert memoized("k", (obj,), 1, make) == 3
        assert memoized("k", (obj,), 2, make) == 4  # another key
        assert memoized("other", (obj,), 1, make) == 5  # another kind
    assert memo.stats() == {"k": {"hits": 1, "misses": 2}, "other": {"hits": 0, "misses": 1}}


def test_an_object_that_dies_cannot_lend_its_identity_to_the_next(puma):
    memo = Memo(4)
    with memoizing(memo):
        first = memoized("robot", (puma.with_payload(None),), (), lambda: "first")
        gc.collect()
        second = memoized("robot", (puma.with_payload(None),), (), lambda: "second")
    assert (first, second) == ("first", "second")  # the memo held the first robot: a new id


def _gains(robot, **kw):
    return bandwidth_gains(robot, 20.0, 1.0, None, sample_period_s=1e-3, **kw)


def test_bandwidth_gains_are_the_same_through_the_memo_and_a_changed_input_misses(puma):
    plain = _gains(puma)
    loaded = _gains(puma, design_load_kg=2.0)
    other_pose = bandwidth_gains(puma, 20.0, 1.0, np.full(puma.n, 0.1), sample_period_s=1e-3)
    with memoizing(Memo()) as memo:
        for _ in range(2):
            for want, got in ((plain, _gains(puma)), (loaded, _gains(puma, design_load_kg=2.0))):
                assert want.keys() == got.keys()
                assert all(np.array_equal(want[k], got[k]) for k in want)
            got = bandwidth_gains(puma, 20.0, 1.0, np.full(puma.n, 0.1), sample_period_s=1e-3)
            assert all(np.array_equal(other_pose[k], got[k]) for k in other_pose)
        unsampled = bandwidth_gains(puma, 20.0, 1.0, None)
    assert memo.stats()["design_inertias"] == {"hits": 3, "misses": 4}
    assert not np.array_equal(plain["kd_Nms_per_rad"], loaded["kd_Nms_per_rad"])
    assert not np.array_equal(plain["inertia"], other_pose["inertia"])
    assert np.array_equal(unsampled["inertia"], plain["inertia"])
    plain["inertia"][0] = -1.0  # the caller's copy: the memo's value is not touched
    with memoizing(memo):
        assert _gains(puma)["inertia"][0] > 0


def test_regressor_args_are_the_same_through_the_memo_and_a_changed_map_misses(puma):
    at_origin = ParameterMap.for_kind("mass")
    offset = ParameterMap.for_kind("mass", point_m=(0.0, 0.0, 0.05))
    with memoizing(Memo()) as memo:
        for pmap in (at_origin, offset, ParameterMap.for_kind("mass"), offset):
            want = PayloadRegressor(puma, pmap).native_args()
            got = regressor_native_args(puma, pmap)
            assert want.keys() == got.keys()
            for k, v in want.items():
                assert np.array_equal(v, got[k]) if isinstance(v, np.ndarray) else v == got[k]
    assert memo.stats()["regressor_args"] == {"hits": 2, "misses": 2}
    assert not np.array_equal(
        regressor_native_args(puma, at_origin)["TS"], regressor_native_args(puma, offset)["TS"]
    )


def _plan(robot, ref, max_speed_rad_s):
    return plan_loop(
        robot,
        None,
        ref,
        duration_s=0.05,
        sample_period_s=1e-3,
        max_speed_rad_s=max_speed_rad_s,
    )


def test_the_reference_check_is_remembered_only_for_the_bound_it_passed(puma):
    from adaptarm.sim.samples import memoized_samples

    ref = SumOfSines(puma.home_pose, np.full(puma.n, 0.3), (0.5,))
    with memoized_samples(), memoizing(Memo()) as memo:
        _plan(puma, ref, 1e3)
        _plan(puma, ref, 1e3)
        with pytest.raises(ConfigError, match="asks for a velocity"):
            _plan(puma, ref, 1e-3)  # the same samples against a lower speed bound: checked again
        _plan(puma, SumOfSines(puma.home_pose, np.full(puma.n, 0.3), (0.5,)), 1e3)  # another reference
    assert memo.stats()["reference_checked"] == {"hits": 1, "misses": 2}  # a refusal stores nothing


@NATIVE
def test_a_native_model_with_the_tool_inertia_set_is_the_robots_model_bit_for_bit(puma):
    rng = np.random.default_rng(5)
    bare = native._native.Model(puma.bare_model.saveToString())
    j = puma.tool_joint_id
    for _ in range(20):
        com = rng.uniform(-0.05, 0.05, 3)
        a = rng.uniform(0.0, 0.01, 3)
        inertia = np.diag(a + a.sum())  # a physical inertia about the centre of mass
        loaded = puma.with_payload(Payload(rng.uniform(0.1, 5.0), com, inertia))
        body = loaded.model.inertias[j]
        got = bare.with_inertia(j, body.mass, np.asarray(body.lever), np.asarray(body.inertia))
        assert got.to_string() == loaded.model.saveToString()
    assert bare.to_string() == puma.bare_model.saveToString()  # the base model is not changed
    with pytest.raises(ValueError, match="joint"):
        bare.with_inertia(puma.model.njoints, 1.0, np.zeros(3), np.zeros((3, 3)))


@NATIVE
def test_the_plant_twin_is_the_same_through_the_memo(puma):
    loaded = puma.with_payload(Payload.point_mass(2.5, (0.01, -0.02, 0.03)))
    q, v, tau = puma.home_pose, np.full(puma.n, 0.2), np.full(puma.n, 1.5)
    want = {id(r): native.plant_twin(r).rk4(q, v, tau, 1e-3) for r in (loaded, puma)}
    assert not np.array_equal(want[id(loaded)][1], want[id(puma)][1])  # the payload matters
    with memoizing(Memo()) as memo:
        for robot in (loaded, puma, loaded):
            got = native.plant_twin(robot).rk4(q, v, tau, 1e-3)
            assert all(np.array_equal(a, b) for a, b in zip(want[id(robot)], got, strict=True))
    assert memo.stats()["native_model"] == {"hits": 2, "misses": 1}  # the bare model, read once


@NATIVE
def test_a_plant_whose_model_differs_elsewhere_is_not_built_from_the_bare_model(puma):
    other = pin.Model(puma.bare_model)
    other.armature = np.full(puma.n, 0.5)
    odd = puma.with_payload(Payload.point_mass(1.0))
    object.__setattr__(odd, "model", other)  # not what with_payload makes: the text path
    assert native._plant_model(odd) == other.saveToString()


def test_the_settling_mask_of_a_memoized_reference_is_the_verdicts_and_a_changed_input_misses(puma):
    from adaptarm.model.trajectories import Step
    from adaptarm.sim import loop
    from adaptarm.sim.samples import memoized_samples, sample_reference
    from adaptarm.sim.verdict import settling_mask

    ref = Step(puma.home_pose, puma.home_pose + 0.2, 0.1)
    times = np.arange(-2, 400) * 1e-3
    times.setflags(write=False)  # as a worker's memoized instants
    with memoized_samples(), memoizing(Memo()) as memo:
        refs = sample_reference(ref, times)
        masks = []
        for tol, events in ((0.05, [0.2]), (0.5, [0.2]), (0.05, [0.2]), (0.05, [0.3])):
            got = loop._settling_mask(times, refs, 2, 398, events, 0.05, tol)
            want = settling_mask(times[2:400], refs[0][2:400], events, 0.05, tol, refs[1][2:400])
            np.testing.assert_array_equal(got, want)
            masks.append(got)
        assert loop._settling_mask(times, tuple(np.array(a) for a in refs), 2, 398, [0.2], 0.05, 0.05) is None
        assert loop._settling_mask(times.copy(), refs, 2, 398, [0.2], 0.05, 0.05) is None  # writable
        assert loop._settling_mask(times[:], refs, 2, 398, [0.2], 0.05, 0.05) is None  # a view
    assert memo.stats()["settling_mask"] == {"hits": 1, "misses": 3}
    assert not np.array_equal(masks[0], masks[1]) and not np.array_equal(
        masks[0], masks[3]
    )  # the jump, the event
    assert loop._settling_mask(times, refs, 2, 398, [0.2], 0.05, 0.05) is None  # no memo: the verdict's own


def test_a_workers_instants_are_shared_read_only_and_sample_the_reference_by_identity(puma):
    from adaptarm.sim.samples import SampleMemo, memoized_samples

    ref = SumOfSines(puma.home_pose, np.full(puma.n, 0.3), (0.5,))
    with memoized_samples(SampleMemo()) as samples, memoizing(Memo()) as memo:
        a, b = _plan(puma, ref, 1e3), _plan(puma, ref, 1e3)
        c = plan_loop(puma, None, ref, duration_s=0.06, sample_period_s=1e-3)  # other instants
    assert a.times is b.times and not a.times.flags.writeable and a.refs[0] is b.refs[0]
    assert len(c.times) == len(a.times) + 10 and c.refs[0] is not a.refs[0]
    plain = _plan(puma, ref, 1e3)
    assert plain.times.flags.writeable and np.array_equal(plain.times, a.times)
    assert all(np.array_equal(x, y) for x, y in zip(plain.refs, a.refs, strict=True))
    assert memo.stats()["sample_instants"] == {"hits": 1, "misses": 2}
    assert samples.hits >= 1


def test_the_final_tool_position_is_the_robots_through_the_memo_and_in_threads(puma):
    from concurrent.futures import ThreadPoolExecutor

    from adaptarm.sim.results import _tool_position

    rng = np.random.default_rng(3)
    cases = []
    for _ in range(30):
        robot = puma.with_payload(Payload.point_mass(rng.uniform(0.1, 5.0), rng.uniform(-0.05, 0.05, 3)))
        q = rng.uniform(-1.0, 1.0, puma.n)
        cases.append((robot, q, robot.tool_position(q).tolist()))
    with memoizing(Memo()) as memo, ThreadPoolExecutor(3) as pool:
        got = list(pool.map(lambda c: _tool_position(c[0], c[1]), cases * 3))
    assert got == [c[2] for c in cases] * 3
    assert 1 <= memo.stats()["kinematics_data"]["misses"] <= 3  # one Data per thread
