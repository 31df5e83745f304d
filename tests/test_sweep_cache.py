"""Per-worker caching, threads and the memory of a run: faster, never different.

A sweep worker caches what does not change between runs (parsed scenario files, robots,
references and their samples) and may run native runs in threads; the rows and the time
series are the same bit for bit as built afresh one after the other. The speed and memory
targets themselves are benchmarks (``adaptarm bench``), not tests.
"""

import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from adaptarm.model.trajectories import SumOfSines
from adaptarm.scenario import build, scenarios
from adaptarm.scenario.cache import BuildCache
from adaptarm.sim import native
from adaptarm.sim.metrics import any_per_row, peak_abs
from adaptarm.sim.samples import SampleMemo, memoized_samples, sample_reference
from adaptarm.sim.verdict import _jumps, _worst_judged
from adaptarm.studies.montecarlo import SCENARIO_TOML, SWEEP_TOML
from adaptarm.studies.sweep import (
    MAX_AUTO_BATCH,
    TIMING_METRICS,
    batches,
    load_sweep,
    run_sweep,
    thread_count,
)
from adaptarm.studies.sweep.executor import run_batch

ROOT = Path(__file__).resolve().parents[1]
NATIVE = pytest.mark.skipif(not native.available(), reason="needs the native extension")


def _strip(row: dict) -> dict:
    out = {k: v for k, v in row.items() if k != "wall_time_s"}
    out["metrics"] = {k: v for k, v in row["metrics"].items() if k not in TIMING_METRICS}
    return out


@pytest.fixture()
def mc_sweep(tmp_path):
    (tmp_path / "scenario.toml").write_text(SCENARIO_TOML.replace("duration_s = 5.0", "duration_s = 0.3"))
    (tmp_path / "montecarlo.toml").write_text(SWEEP_TOML.format(runs=6))
    return load_sweep(tmp_path / "montecarlo.toml")


def test_cached_and_uncached_batches_give_the_same_rows(mc_sweep):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        plain = run_batch(mc_sweep.runs, cache=False)
        cached = run_batch(mc_sweep.runs, cache=True)
        again = run_batch(mc_sweep.runs, cache=True)  # every cache warm now
    assert [_strip(r) for r in cached] == [_strip(r) for r in plain] == [_strip(r) for r in again]
    assert len({r["metrics"]["theta_hat_final"][0] for r in plain}) == len(plain)  # the runs differ


def test_a_python_backend_sweep_is_the_same_through_the_cache_and_runs_unthreaded(tmp_path):
    (tmp_path / "py.toml").write_text(
        f'name = "py"\nbase = "{ROOT}/scenarios/egeland-velocity.toml"\n[grid]\n'
        '"payload.mass_kg" = [0.5, 2.0, 3.0]\n"simulation.duration_s" = [0.1]\n"simulation.backend" = ["python"]\n'
    )
    runs = load_sweep(tmp_path / "py.toml").runs
    plain = run_batch(runs, cache=False)
    assert [_strip(r) for r in run_batch(runs, cache=True)] == [_strip(r) for r in plain]
    assert [_strip(r) for r in run_batch(runs, threads=2)] == [_strip(r) for r in plain]
    assert {r["backend"] for r in plain} == {"python"}


@NATIVE
def test_a_threaded_batch_equals_the_sequential_one(mc_sweep):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        seq = run_batch(mc_sweep.runs, threads=1)
        par = run_batch(mc_sweep.runs, threads=3)
    assert [r["run_id"] for r in par] == [r["run_id"] for r in seq]
    assert [_strip(r) for r in par] == [_strip(r) for r in seq]
    assert all(r["backend"] == "native" for r in seq)


@NATIVE
def test_native_runs_in_threads_are_bit_for_bit_the_sequential_time_series(mc_sweep):
    cache = BuildCache()

    def one(spec):
        return build.run(cache.load(spec.base, spec.overrides))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        seq = [build.run(scenarios.load(s.base, s.overrides)) for s in mc_sweep.runs]
        with cache.active(), ThreadPoolExecutor(max_workers=3) as pool:  # as run_batch: entered once
            par = list(pool.map(one, mc_sweep.runs))
    for a, b in zip(seq, par, strict=True):
        for name in ("q", "qd", "tau", "q_ref", "qd_ref", "qdd_ref", "r"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), strict=True)
        for name, arr in a.signals.items():
            np.testing.assert_array_equal(arr, b.signals[name], strict=True)


def test_the_build_cache_builds_once_and_reads_an_edited_file_again(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO_TOML.replace("duration_s = 5.0", "duration_s = 0.05"))
    cache = BuildCache()
    with warnings.catch_warnings(), cache.active():
        warnings.simplefilter("ignore", UserWarning)
        a = build.build(cache.load(path, {"payload.mass_kg": 1.0}))
        b = build.build(cache.load(path, {"payload.mass_kg": 2.0}))
        assert a.model_robot is b.model_robot and a.reference is b.reference
        assert a.plant is not b.plant and b.plant.payload.mass_kg == 2.0
        path.write_text(path.read_text().replace('name = "puma560"', 'name = "puma600"') + "\n")
        c = build.build(cache.load(path))
    assert c.model_robot.name == "puma600"
    stats = cache.stats()
    assert stats["files"] == {"hits": 1, "misses": 2} and stats["robots"] == {"hits": 1, "misses": 2}


def test_a_scenario_file_replaced_with_the_same_size_and_time_is_read_again(tmp_path):
    import os

    path, other = tmp_path / "s.toml", tmp_path / "t.toml"
    text = SCENARIO_TOML.replace("duration_s = 5.0", "duration_s = 0.05")
    path.write_text(text)
    other.write_text(text.replace("mass_kg = 1.0", "mass_kg = 2.0"))  # the same size
    st = path.stat()
    cache = BuildCache()
    assert cache.load(path).payload.mass_kg == 1.0
    os.utime(other, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.replace(other, path)  # another inode under the same name, time and size
    assert path.stat().st_mtime_ns == st.st_mtime_ns and path.stat().st_size == st.st_size
    assert cache.load(path).payload.mass_kg == 2.0
    assert cache.stats()["files"] == {"hits": 0, "misses": 2}


def test_the_sample_memo_returns_read_only_equal_samples():
    ref = SumOfSines(np.zeros(2), np.full(2, 0.1), (0.5,))
    other = SumOfSines(np.ones(2), np.full(2, 0.1), (0.5,))
    t = np.arange(100) * 1e-3
    memo = SampleMemo(size=2)
    with memoized_samples(memo):
        first = sample_reference(ref, t)
        second = sample_reference(ref, t)
        shifted = sample_reference(ref, t + 1.0)
        theirs = sample_reference(other, t)
    assert first is second and memo.hits == 1 and memo.misses == 3
    for got, want in zip(first, ref.sample_many(t), strict=True):
        np.testing.assert_array_equal(got, want)
        assert not got.flags.writeable
    assert not np.array_equal(shifted[0], first[0]) and not np.array_equal(theirs[0], first[0])
    assert sample_reference(ref, t)[0].flags.writeable  # outside the block: sampled afresh


def test_the_executor_chooses_threads_and_batch_sizes():
    runs = list(range(10_000))
    sizes = {len(b) for b in batches(runs, None, 2)}
    assert max(sizes) == MAX_AUTO_BATCH and sum(map(len, batches(runs, None, 2))) == 10_000
    assert len(batches(list(range(8)), None, 2)) == 8  # four per worker, one run each
    assert {len(b) for b in batches(list(range(8)), None, 2, threads=4)} == {4}  # work for every thread
    assert {len(b) for b in batches(list(range(8)), 3, 2, threads=4)} == {3, 2}  # the file's batch_size wins
    assert thread_count(3, 2) == 3 and thread_count(None, 2, "tcp://h:1") == 1
    assert thread_count(None, 1) >= 1 and thread_count(None, 10_000) == 1


def test_run_sweep_reports_its_threads_and_batches(tmp_path, mc_sweep):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        info = run_sweep(mc_sweep, tmp_path / "out", workers=1, threads=2)
        plain = run_sweep(mc_sweep, tmp_path / "plain", workers=1, threads=1, cache=False)
    assert info["new"] == plain["new"] == 6 and info["threads"] == 2 and info["batches"] >= 1
    assert info["summary"]["status"] == plain["summary"]["status"]


@NATIVE
def test_the_native_loop_input_adopts_the_reference_without_changing_it(tmp_path):
    from adaptarm.sim.loop import plan_loop

    setup = build.build(scenarios.load(ROOT / "scenarios" / "egeland-velocity.toml"))
    sim = setup.scenario.simulation
    plan = plan_loop(
        setup.plant, setup.controller, setup.reference, duration_s=0.05, sample_period_s=sim.sample_period_s
    )
    before = tuple(np.array(a) for a in plan.refs)
    loop = native.loop_input(plan, adopt_refs=True)
    for got, want, name in zip(plan.refs, before, ("ref_q", "ref_qd", "ref_qdd", "ref_r"), strict=True):
        np.testing.assert_array_equal(got, want)
        assert np.shares_memory(got, getattr(loop, name))  # a view of the loop's copy, not a second one


def test_the_blockwise_verdict_helpers_equal_the_whole_array_forms():
    rng = np.random.default_rng(5)
    for trial in range(60):
        n = int(rng.integers(2, 20_000))
        t = np.cumsum(rng.uniform(1e-4, 1e-2, n))
        q, qd = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
        step = np.diff(q, axis=0) - 0.5 * np.diff(t)[:, None] * (qd[1:] + qd[:-1])
        np.testing.assert_array_equal(_jumps(t, q, qd, 1.0), np.any(np.abs(step) > 1.0, axis=1))
        np.testing.assert_array_equal(
            _jumps(t, q, None, 1.0), np.any(np.abs(np.diff(q, axis=0)) > 1.0, axis=1)
        )
        err = rng.normal(size=(n, 3))
        if trial % 3 == 0:
            err[rng.integers(0, n, 2), rng.integers(0, 3, 2)] = np.nan
        judged, tol = rng.random(n) > 0.3, float(rng.uniform(0.0, 4.0))
        worst = np.where(judged[:, None], np.abs(err), 0.0)
        want = None
        if np.any(worst > tol):
            k, j = np.unravel_index(int(np.argmax(worst)), worst.shape)
            want = (float(worst[k, j]), int(k), int(j))
        got = _worst_judged(err, judged, tol)
        assert (got is None) == (want is None)
        if want is not None:
            assert got[1:] == want[1:] and (got[0] == want[0] or (np.isnan(got[0]) and np.isnan(want[0])))


def test_the_fast_reductions_equal_numpys_over_the_rows_and_columns():
    rng = np.random.default_rng(11)
    for trial in range(60):
        n, k = int(rng.integers(1, 20_000)), int(rng.integers(1, 9))
        x = rng.normal(size=(n, k)) * 10.0 ** rng.uniform(-6, 6, k)
        if trial % 4 == 0:
            x[rng.integers(0, n, 3), rng.integers(0, k, 3)] = [np.nan, np.inf, -np.inf]
        np.testing.assert_array_equal(peak_abs(x), np.abs(x).max(axis=0))
        np.testing.assert_array_equal(peak_abs(x[:, 0]), np.abs(x[:, 0]).max(axis=0))
        mask = np.abs(x) > float(rng.uniform(0.0, 3.0)) * 10.0 ** rng.uniform(-6, 6)
        np.testing.assert_array_equal(any_per_row(mask), np.any(mask, axis=1))
    assert any_per_row(np.zeros((4, 0), dtype=bool)).tolist() == [False] * 4
    one = rng.normal(size=(50, 1))
    before = one.copy()
    np.testing.assert_array_equal(peak_abs(one), np.abs(before).max(axis=0))
    np.testing.assert_array_equal(one, before)  # the caller's array is not touched


def test_the_build_caches_copy_of_a_scenario_file_is_a_deep_copy():
    import copy

    from adaptarm.scenario.cache import _copy_tables
    from adaptarm.scenario.loaders import read_toml

    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        tables = read_toml(path)
        got = _copy_tables(tables)
        assert got == copy.deepcopy(tables)
        stack = [(tables, got)]
        while stack:  # no table or array shared with the cached original
            a, b = stack.pop()
            if isinstance(a, (dict, list)):
                assert a is not b
                stack += (
                    zip(a.values(), b.values(), strict=True)
                    if isinstance(a, dict)
                    else zip(a, b, strict=True)
                )


def test_the_bench_sweep_row_has_its_keys():
    from adaptarm.studies.user_costs import sweep_cost

    row = sweep_cost(runs=4, repeat=2)
    assert row["runs"] == 4
    walls = row["wall_s"]
    assert len(walls["one_worker"]) == 2 and len(walls["two_workers"]) == 2
    # the headline is the best one-worker sweep; the first one (imports included) is beside it
    assert row["runs_per_s_per_worker"] == pytest.approx(4 / min(walls["one_worker"]))
    assert row["first_sweep_runs_per_s"] == pytest.approx(4 / walls["one_worker"][0])
    assert row["two_worker_speedup"] == pytest.approx(min(walls["one_worker"]) / min(walls["two_workers"]))
    floors = row["floor_bound_runs_per_s_before_after"]
    if not np.isnan(row["floor_bound_runs_per_s"]):  # the higher floor: the fraction is not flattered
        assert len(floors) == 2 and row["floor_bound_runs_per_s"] == max(floors)
        assert row["fraction_of_floor"] == pytest.approx(row["runs_per_s_per_worker"] / max(floors))
    for key in (
        "first_sweep_runs_per_s",
        "runs_per_s_per_worker",
        "floor_bound_runs_per_s",
        "two_worker_speedup",
        "two_thread_speedup",
    ):
        assert isinstance(row[key], float) and (
            row[key] > 0 or (key == "floor_bound_runs_per_s" and np.isnan(row[key]))
        )
    assert isinstance(row["two_cores_free"], bool) and isinstance(row["note"], str)
    assert isinstance(row["load_1min_before"], float) and row["cpus"] >= 1
