"""What a sweep worker builds once and reuses: parsed scenario files, robots and references.

The runs of a sweep differ in a few keys (a payload, a gain, a seed); most of what a run
builds does not depend on them. A :class:`BuildCache` keeps, for the life of one worker:

- the parsed tables of each scenario file (by path, inode, modification time and size; each run
  gets its own copy to apply its overrides to);
- the built robot of each ``[robot]`` section (a :class:`~adaptarm.model.robots.Robot` is
  immutable: ``with_payload`` returns a new one), which spares the model's construction and
  its inertia checks;
- the reference of each (``[robot]``, ``[reference]``) pair, and, through
  :func:`adaptarm.sim.samples.memoized_samples`, its samples at the run's instants;
- through :func:`adaptarm.base.memo.memoizing`, what is derived from those objects alone: the
  controller gains' inertias, the regressor's arrays, model text archives, the reference check
  and the native models (:mod:`adaptarm.base.memo`).

Keys are the sections' full values (their ``repr``) plus, for files they name, the file's
path, inode, modification time and size, so an edited or replaced file is read again. A run
built through the cache is the run built without it, bit for bit (``tests/test_sweep_cache.py``).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from adaptarm.base.memo import LRU, Memo, memoizing
from adaptarm.scenario import build as _build
from adaptarm.scenario import scenarios
from adaptarm.scenario.loaders import read_toml
from adaptarm.sim.results import SimResult
from adaptarm.sim.samples import SampleMemo, memoized_samples

__all__ = ["BuildCache", "reset_worker_cache", "worker_cache"]


def _stamp(path: Path) -> tuple[str, int, int, int, int]:
    """A file's identity for a cache key: the path, the file it names (device and inode: a file
    replaced under the same name is another), its modification time and size. One ``stat``, no
    path resolution (a link or a relative path names the file its inode says)."""
    try:
        st = path.stat()
    except OSError:
        return str(path), -1, -1, -1, -1  # missing: the build refuses it, with its key named
    return str(path), st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size


def _copy_tables(value: Any) -> Any:
    """A copy of parsed TOML: new tables and arrays all the way down, the same (immutable) leaves
    (str, numbers, booleans, dates): what ``copy.deepcopy`` gives, several times faster."""
    if isinstance(value, dict):
        return {k: _copy_tables(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy_tables(v) for v in value]
    return value


class BuildCache:
    """Per-worker caches of scenario files, robots, references, reference samples and what is derived from them.

    Parameters
    ----------
    size : int
        Entries kept per kind (files, robots, references, samples); the least recently used
        goes first.
    """

    def __init__(self, size: int = 8) -> None:
        self._files = LRU(size)
        self._robots = LRU(size)
        self._references = LRU(size)
        self.samples = SampleMemo(size)
        self.memo = Memo(size)

    def read(self, path: Path) -> dict[str, Any]:
        """The parsed tables of a scenario file, read once per version; a copy the caller may change."""
        path = Path(path)
        return _copy_tables(self._files.get(_stamp(path), lambda: read_toml(path)))

    def load(self, path: str | Path, overrides: dict[str, Any] | None = None) -> scenarios.Scenario:
        """:func:`adaptarm.scenario.scenarios.load` through the cached file."""
        return scenarios.load(path, overrides, read=self.read)

    def _robot_key(self, sc: scenarios.Scenario) -> tuple:
        if not sc.robot.urdf:
            return (repr(sc.robot),)
        files = [_build.resolve_input(sc, sc.robot.urdf)]
        files += [_build.resolve_input(sc, v) for v in sc.robot.package_dirs.values()]
        return (repr(sc.robot), str(Path(sc.source).parent) if sc.source else "", *map(_stamp, files))

    def robot(self, sc: scenarios.Scenario):
        """The bare robot of ``sc`` (:func:`adaptarm.scenario.build.build_robot`), built once per section."""
        return self._robots.get(self._robot_key(sc), lambda: _build.build_robot(sc))

    def reference(self, sc: scenarios.Scenario, robot):
        """The reference of ``sc`` on ``robot`` (:func:`adaptarm.scenario.build.build_reference`), built once."""
        key = (self._robot_key(sc), repr(sc.reference))
        if sc.reference.type == "file" and sc.reference.file:
            key += (_stamp(_build.resolve_input(sc, sc.reference.file)),)
        return self._references.get(key, lambda: _build.build_reference(sc, robot))

    @contextlib.contextmanager
    def active(self) -> Iterator[BuildCache]:
        """Within the block, :func:`adaptarm.scenario.build.build` and the simulator use this cache."""
        with _build.caching(self), memoized_samples(self.samples), memoizing(self.memo):
            yield self

    def run(self, path: str | Path, overrides: dict[str, Any] | None = None) -> SimResult:
        """Load, build and simulate one run through the caches."""
        with self.active():
            return _build.run(self.load(path, overrides))

    def stats(self) -> dict[str, dict[str, int]]:
        """Hits and misses per cache (a worker's figures, for profiling)."""
        kinds = {"files": self._files, "robots": self._robots, "references": self._references}
        out = {k: {"hits": c.hits, "misses": c.misses} for k, c in kinds.items()}
        out["samples"] = {"hits": self.samples.hits, "misses": self.samples.misses}
        return out | self.memo.stats()


_worker: BuildCache | None = None
_worker_lock = threading.Lock()


def worker_cache() -> BuildCache:
    """This process's :class:`BuildCache` (made on first use; a sweep worker keeps it for its life)."""
    global _worker
    with _worker_lock:
        if _worker is None:
            _worker = BuildCache()
        return _worker


def reset_worker_cache() -> None:
    """Forget this process's :class:`BuildCache` (a sweep starts with a fresh one)."""
    global _worker
    with _worker_lock:
        _worker = None
