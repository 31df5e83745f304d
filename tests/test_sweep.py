"""Sweeps: local and Dask engines agree bit for bit, resume, failures recorded, worker loss tolerated."""

import json
import os
import signal
import sqlite3
import threading
from pathlib import Path

import pytest

from adaptarm.sim.verdict import is_failure
from adaptarm.studies.sweep import TIMING_METRICS, load_sweep, read_rows, run_sweep

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "sweeps" / "small.toml"


def _strip(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in TIMING_METRICS}


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=40,
    ) as c:
        yield c


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    info = run_sweep(SMALL, out, workers=2)
    assert info["new"] == 20
    return {r["run_id"]: r for r in read_rows(out / "results.sqlite")}


def test_small_sweep_has_20_runs_and_resumes_with_zero_new(tmp_path, local_rows):
    assert len(load_sweep(SMALL).runs) == 20
    assert len(local_rows) == 20 and all(not is_failure(r["status"]) for r in local_rows.values())
    out = tmp_path / "again"
    run_sweep(SMALL, out, workers=1)
    again = run_sweep(SMALL, out, workers=1)
    assert again["new"] == 0 and again["skipped"] == 20


def test_dask_cluster_equals_local_engine_bit_for_bit(tmp_path, cluster, local_rows):
    info = run_sweep(SMALL, tmp_path, scheduler=cluster.scheduler_address)
    assert info["new"] == 20
    dask_rows = {r["run_id"]: r for r in read_rows(tmp_path / "results.sqlite")}
    assert dask_rows.keys() == local_rows.keys()
    for rid, row in dask_rows.items():
        assert json.dumps(_strip(row["metrics"]), sort_keys=True) == json.dumps(
            _strip(local_rows[rid]["metrics"]), sort_keys=True
        )


def test_losing_a_worker_still_completes_every_run_exactly_once(tmp_path, cluster):
    from dask.distributed import Client

    client = Client(cluster.scheduler_address)
    killed = threading.Event()

    def kill_one(_written):
        if not killed.is_set():
            pids = client.run(os.getpid)
            os.kill(next(iter(pids.values())), signal.SIGKILL)
            killed.set()

    try:
        sw = tmp_path / "one_per_task.toml"
        sw.write_text(
            SMALL.read_text()
            .replace("batch_size = 2", "batch_size = 1")
            .replace('"../scenarios/', f'"{ROOT}/scenarios/')
        )
        info = run_sweep(sw, tmp_path / "out", scheduler=cluster.scheduler_address, on_batch=kill_one)
    finally:
        client.close()
    assert killed.is_set()
    con = sqlite3.connect(tmp_path / "out" / "results.sqlite")
    ids = [r[0] for r in con.execute("SELECT run_id FROM runs")]
    con.close()
    assert info["new"] == 20 and len(ids) == 20 and len(set(ids)) == 20


def test_a_refused_value_stops_the_sweep_before_any_run(tmp_path):
    from adaptarm.base.errors import ConfigError

    sw = tmp_path / "bad.toml"
    sw.write_text(
        f'base = "{ROOT}/scenarios/egeland-velocity.toml"\n[grid]\n"payload.mass_kg" = [1.0, -1.0, 2.0]\n'
    )
    with pytest.raises(ConfigError, match=r"payload.mass_kg: must be >= 0.*in the run payload.mass_kg=-1.0"):
        run_sweep(sw, tmp_path / "out", workers=2)
    assert not (tmp_path / "out").exists()


def test_an_exception_inside_a_run_is_recorded(tmp_path, monkeypatch):
    def boom(sc, **kwargs):
        if sc.payload.mass_kg == 2.0:
            raise RuntimeError("injected failure")
        from adaptarm.scenario.build import build

        return build(sc).run(**kwargs)

    import adaptarm.scenario.build

    monkeypatch.setattr(adaptarm.scenario.build, "run", boom)
    sw = tmp_path / "s.toml"
    sw.write_text(
        f'base = "{ROOT}/scenarios/egeland-velocity.toml"\n[grid]\n"payload.mass_kg" = [1.0, 2.0]\n'
    )
    run_sweep(sw, tmp_path / "out", workers=1)
    rows = {r["params"]["payload.mass_kg"]: r for r in read_rows(tmp_path / "out" / "results.sqlite")}
    assert rows[2.0]["status"] == "failed" and rows[2.0]["error"] == "RuntimeError: injected failure"
    assert not is_failure(rows[1.0]["status"])


def test_rows_record_the_code_version(local_rows):
    versions = {r["code_version"] for r in local_rows.values()}
    assert len(versions) == 1 and next(iter(versions)).startswith("0.1.0")


@pytest.mark.parametrize(
    "text, message",
    [
        ('base = "nope.toml"\n', "scenario file not found"),
        ('base = "x.toml"\nfoo = 1\n', "foo: unknown key"),
        ("base = 3\n", "base: must be a scenario file path"),
    ],
)
def test_bad_sweep_files_get_clear_errors(tmp_path, text, message):
    from adaptarm.base.errors import ConfigError

    p = tmp_path / "s.toml"
    p.write_text(text.replace("BASE", str(ROOT / "scenarios" / "egeland-velocity.toml")))
    with pytest.raises(ConfigError, match=message):
        load_sweep(p)


def test_run_ids_follow_the_base_file_path_and_contents(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d, mass in ((a, 1.0), (b, 2.0)):
        d.mkdir()
        (d / "s.toml").write_text(
            (ROOT / "scenarios" / "egeland-velocity.toml")
            .read_text()
            .replace("mass_kg = 2.0", f"mass_kg = {mass}")
            .replace('name = "egeland-velocity"', 'name = "x"')
        )
    sw = tmp_path / "sw.toml"
    sw.write_text('base = ["a/s.toml", "b/s.toml"]\n[grid]\n"simulation.duration_s" = [0.05]\n')
    info = run_sweep(sw, tmp_path / "out", workers=1)
    assert info["new"] == 2  # same file name, different folders: two runs
    (a / "s.toml").write_text((a / "s.toml").read_text().replace("mass_kg = 1.0", "mass_kg = 4.0"))
    again = run_sweep(sw, tmp_path / "out", workers=1)
    assert again["new"] == 1 and again["skipped"] == 1  # the edited base is a new run


def _die(batch):
    os._exit(3)  # the worker process dies, as in a crash in native code


def test_a_batch_whose_worker_dies_alone_again_is_recorded_as_failed():
    from adaptarm.studies.sweep.executor import MAX_SHARED_DEATHS, execute

    lost = []
    stream = execute([["a"], ["b"]], 2, None, fn=_die, lost=lambda b, msg: lost.append(b) or [{"msg": msg}])
    rows = [r for batch in stream for r in batch]
    assert sorted(lost) == [["a"], ["b"]] and MAX_SHARED_DEATHS == 2
    assert all("died while running this batch, alone" in r["msg"] for r in rows)


def test_compare_on_dask_equals_compare_on_local_workers(tmp_path, cluster):
    from adaptarm.studies.compare import run_compare

    settings = ROOT / "scenarios" / "compare"
    spec = tmp_path / "tiny.toml"
    spec.write_text(
        f'base = "{settings / "base.toml"}"\n'
        '[cases.robot.egeland3]\n"robot.name" = "egeland3"\n"simulation.duration_s" = 0.2\n'
        '"simulation.pre_roll_s" = 0.0\n"reference.start_deg" = [0.0, -90.0, 90.0]\n'
        '"reference.target_deg" = [5.0, -85.0, 85.0]\n"reference.type" = "quintic"\n'
        '"reference.move_time_s" = 0.2\n'
        + "".join(
            f'[cases.controller.{c}]\ninclude = "{settings / c}.toml"\n'
            for c in ("pd_gravity", "computed_torque", "slotine_li")
        )
    )
    local = run_compare(tmp_path / "local", spec=spec, workers=1)
    dask = run_compare(tmp_path / "dask", spec=spec, scheduler=cluster.scheduler_address)
    assert dask.new == 3 and [r["status"] for r in dask.rows] == ["ok"] * 3
    strip = [{k: v for k, v in r.items() if k != "step_median_us"} for r in local.rows]
    assert [{k: v for k, v in r.items() if k != "step_median_us"} for r in dask.rows] == strip
