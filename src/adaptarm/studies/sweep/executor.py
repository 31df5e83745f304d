"""Where a sweep's batches run: in this process, in local worker processes, or on a Dask cluster.

Each worker builds its runs through its :class:`~adaptarm.scenario.cache.BuildCache` (what
does not change between runs is built once per worker) and may run a batch's native runs in
threads (:func:`run_batch`): the native loop releases the GIL, so a worker with spare CPUs
runs several at once. :func:`adaptarm.studies.sweep.run_sweep` chooses the processes, the
threads per process and the batch size.

Local workers survive the loss of a worker: when a worker process dies (killed, out of
memory, a crash in native code) the pool is rebuilt and every batch that had not finished
runs again. A batch that is present at :data:`MAX_SHARED_DEATHS` pool losses is then run
alone; if its worker dies again it is recorded as ``failed`` so one poisonous run cannot
stall a sweep. On Ctrl-C or SIGTERM every worker is terminated before the error propagates.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any

from adaptarm.base.errors import ConfigError
from adaptarm.studies.sweep.spec import RunSpec

if TYPE_CHECKING:
    from adaptarm.scenario.cache import BuildCache

__all__ = [
    "check_scheduler",
    "DASK_ADDRESS",
    "execute",
    "free_cpus",
    "MAX_SHARED_DEATHS",
    "run_batch",
    "worker_count",
]

MAX_SHARED_DEATHS = 2
DASK_ADDRESS = re.compile(r"(tcp|tls|inproc|ucx|ws|wss)://[^\s/:]+(:(\d{1,5}))?/?")


def run_batch(batch: list[RunSpec], *, threads: int = 1, cache: bool = True) -> list[dict[str, Any]]:
    """Run a batch in this process, its rows in the batch's order; never raises for a single run's failure.

    Parameters
    ----------
    batch : list of RunSpec
    threads : int
        Runs at once in this process. Threads help only when the loop releases the GIL, which
        the native loop does: the batch's first run runs alone, and the rest run in
        ``threads`` threads only if it ran natively (else one after the other).
    cache : bool
        Build through this process's :class:`~adaptarm.scenario.cache.BuildCache` (the
        default): scenario files, robots, references and their samples are built once per
        worker. The rows are the same either way.
    """
    from threadpoolctl import threadpool_limits

    from adaptarm.scenario.cache import worker_cache

    build_cache = worker_cache() if cache else None
    # Parallelism is across runs: one BLAS thread per worker avoids two workers' BLAS
    # thread pools fighting over the same cores.
    with threadpool_limits(limits=1), build_cache.active() if build_cache else contextlib.nullcontext():
        if threads <= 1 or len(batch) <= 1:
            return [_run_one(spec, build_cache) for spec in batch]
        first = _run_one(spec=batch[0], cache=build_cache)
        if first.get("backend") != "native":
            return [first] + [_run_one(spec, build_cache) for spec in batch[1:]]
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=threads) as pool:
            return [first, *pool.map(lambda spec: _run_one(spec, build_cache), batch[1:])]


def _run_one(spec: RunSpec, cache: BuildCache | None = None) -> dict[str, Any]:
    from adaptarm.scenario import build, scenarios

    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": spec.run_id, "base": Path(spec.base).name, "params": spec.params}
    try:
        sc = scenarios.load(spec.base, spec.overrides, read=cache.read if cache is not None else None)
        res = build.run(sc, keep_controller_state=False)  # the controller is discarded
        row |= {"metrics": res.metrics(), "status": res.status, "error": res.message or None}
        row["backend"] = res.meta.get("backend")
    except ConfigError as exc:
        row |= {"metrics": {}, "status": "failed", "error": str(exc)}
    except Exception as exc:  # noqa: BLE001 - a failing run is recorded, the sweep goes on
        row |= {"metrics": {}, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def _failed_rows(batch: list[RunSpec], message: str) -> list[dict[str, Any]]:
    return [
        {
            "run_id": s.run_id,
            "base": Path(s.base).name,
            "params": s.params,
            "metrics": {},
            "status": "failed",
            "error": message,
            "wall_time_s": None,
        }
        for s in batch
    ]


def free_cpus() -> int:
    """The CPUs this process may run on (its affinity mask, else the machine's count)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def worker_count(requested: int | None, n_batches: int) -> int:
    """Workers to start: the request (default 2), capped by the CPUs and the number of batches."""
    want = requested or 2
    return max(1, min(want, os.cpu_count() or 1, n_batches))


def check_scheduler(address: str) -> str:
    """Refuse a ``--scheduler`` that is not a Dask address such as ``tcp://host:8786``."""
    m = DASK_ADDRESS.fullmatch(address.strip())
    if not m or (m.group(3) is not None and not 1 <= int(m.group(3)) <= 65535):
        raise ConfigError("--scheduler", f"{address!r} is not a Dask scheduler address like tcp://host:8786")
    return address.strip()


def execute(
    jobs: list[list[Any]],
    workers: int,
    scheduler: str | None,
    *,
    fn: Callable[[list[Any]], list[dict[str, Any]]] = None,
    lost: Callable[[list[Any], str], list[dict[str, Any]]] = None,
) -> Iterator[list[dict[str, Any]]]:
    r"""Yield each batch's rows as it completes (in completion order).

    ``fn(batch) -> rows`` runs one batch (default :func:`run_batch` on :class:`RunSpec`\ s) and
    must not raise for a single run's failure; ``lost(batch, message) -> rows`` records a batch
    whose worker died twice alone (default: ``failed`` rows of its run specs).
    """
    fn = fn or run_batch
    lost = lost or _failed_rows
    if not jobs:
        return
    if scheduler:
        yield from _dask(jobs, scheduler, fn)
    elif workers == 1:
        for b in jobs:
            yield fn(b)
    else:
        yield from _local(jobs, workers, fn, lost)


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: the parent stops the workers, which must not
    # each print a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Terminate every worker of ``pool`` now and reap them."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # CPython's pid -> Process map
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join(timeout=5)


def _local(jobs: list[list[Any]], workers: int, fn, lost) -> Iterator[list[dict[str, Any]]]:
    pending = dict(enumerate(jobs))
    deaths = dict.fromkeys(pending, 0)
    while pending:
        suspects = [i for i in pending if deaths[i] >= MAX_SHARED_DEATHS]
        group = suspects[:1] if suspects else list(pending)
        pool = ProcessPoolExecutor(
            max_workers=1 if suspects else min(workers, len(group)), initializer=_worker_init
        )
        futures = {pool.submit(fn, pending[i]): i for i in group}
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    rows = fut.result()
                except BrokenProcessPool:
                    continue  # the batch runs again in a new pool
                del pending[i]
                yield rows
        except BaseException:  # Ctrl-C, SIGTERM, or the consumer stopped: no worker outlives us
            _stop(pool)
            raise
        dead = [i for i in group if i in pending]
        if dead:
            _stop(pool)
        else:
            pool.shutdown(wait=True)
        for i in dead:
            deaths[i] += 1
            if suspects and deaths[i] > MAX_SHARED_DEATHS:
                yield lost(pending.pop(i), "the worker process died while running this batch, alone")


def _dask(jobs: list[list[Any]], scheduler: str, fn) -> Iterator[list[dict[str, Any]]]:
    address = check_scheduler(scheduler)
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ConfigError(
            "--scheduler", "needs dask[distributed]: pip install 'adaptarm[distributed]'"
        ) from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError("--scheduler", f"cannot connect to {address}: {exc}") from None
    try:
        futures = [client.submit(fn, b, pure=False, retries=3) for b in jobs]
        try:
            for fut in dask_completed(futures):
                yield fut.result()
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        client.close()
