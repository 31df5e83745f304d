"""A sweep file: parsing, validation of every axis and of every expanded run, and run IDs.

Nothing runs until the whole spec is valid: a bad axis, a misspelled grid key or a grid
value that a scenario key refuses is a one-line :class:`~adaptarm.base.errors.ConfigError`
naming the key (and, for a run, the overrides that produced it).

A run's ID hashes its base file (path and contents), its overrides, and the contents of
every other file the run reads (a URDF), so editing any of them makes exactly the affected
runs new.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.output.outputs import check_name
from adaptarm.scenario.loaders import read_toml
from adaptarm.studies.sweep.cases import (
    Cases,
    _err,
    _plain,
    combinations,
    parse_cases,
    parse_subsets,
    select,
)

__all__ = [
    "check_axis",
    "DISTRIBUTIONS",
    "expand",
    "KEYS",
    "load_sweep",
    "MAX_AXIS_VALUES",
    "MAX_RUNS",
    "parse_sweep",
    "RANDOM_KEYS",
    "RunSpec",
    "Sweep",
]

KEYS = ("name", "description", "base", "metrics", "batch_size", "grid", "random", "cases", "subsets")
RANDOM_KEYS = ("samples", "seed", "axes")
DISTRIBUTIONS = ("uniform", "loguniform", "integers", "choice")
MAX_RUNS = 100_000  # runs in one sweep
MAX_AXIS_VALUES = 10_000  # values on one grid axis or in one choice


@dataclass(frozen=True)
class RunSpec:
    """One run: a base scenario file, the overrides applied to it, and its case names."""

    run_id: str
    base: str
    overrides: dict[str, Any]
    cases: dict[str, str] = field(default_factory=dict)

    @property
    def params(self) -> dict[str, Any]:
        """What the store records: the case names (as ``case.AXIS``), then the overrides."""
        return {f"case.{a}": c for a, c in self.cases.items()} | self.overrides


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its axes and its expanded runs."""

    name: str
    path: Path
    bases: tuple[str, ...]
    grid: dict[str, list]
    random_axes: dict[str, dict]
    samples: int
    seed: int
    metrics: tuple[str, ...]
    batch_size: int | None = None
    runs: tuple[RunSpec, ...] = field(default=())
    cases: Cases = field(default_factory=dict)  # the selected cases (see :mod:`.cases`)
    subsets: dict[str, dict[str, list[str]]] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)  # overrides applied last, to every run


def _number_or_numbers(v) -> bool:
    def num(x) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    return num(v) or (isinstance(v, list) and bool(v) and all(num(x) for x in v))


def _positive_int(raw: dict, key: str, where: str, path: Path, default: int | None) -> int | None:
    v = raw.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise _err(where, f"must be a positive integer, got {v!r}", path)
    return v


def check_axis(field_name: str, kind: str, arg: Any, path: Path) -> None:
    """Validate one random axis ``{kind = arg}``."""
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise _err(field_name, f"expected a non-empty list of values, got {arg!r}", path)
        if len(arg) > MAX_AXIS_VALUES:
            raise _err(field_name, f"at most {MAX_AXIS_VALUES} values", path)
        if not all(_plain(x) for x in arg):
            raise _err(field_name, "values must be numbers, strings, booleans or lists of them", path)
        return
    if not isinstance(arg, list) or len(arg) != 2:
        raise _err(field_name, f"expected [low, high], got {arg!r}", path)
    if kind == "integers":
        if any(isinstance(x, bool) or not isinstance(x, int) for x in arg) or arg[0] > arg[1]:
            raise _err(field_name, f"expected integers [low, high] with low <= high, got {arg!r}", path)
        return
    if not all(_number_or_numbers(b) for b in arg):
        raise _err(field_name, f"bounds must be numbers or equal-length lists of numbers, got {arg!r}", path)
    lo, hi = np.asarray(arg[0], dtype=float), np.asarray(arg[1], dtype=float)
    if lo.shape != hi.shape or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise _err(field_name, "bounds must be finite numbers or equal-length lists of them", path)
    if np.any(lo > hi):
        raise _err(field_name, f"low must be <= high, got {arg!r}", path)
    if kind == "loguniform" and not np.all(lo > 0):
        raise _err(field_name, "bounds must be > 0", path)


def _bases(raw: dict, path: Path) -> tuple[str, ...]:
    base = raw.get("base")
    bases = [base] if isinstance(base, str) else base
    if not bases or not isinstance(bases, list) or not all(isinstance(b, str) and b for b in bases):
        raise _err("base", "must be a scenario file path or a non-empty list of them", path)
    resolved = []
    for b in bases:
        p = (path.parent / b).resolve()
        if not p.is_file():
            raise _err("base", f"scenario file not found: {b}", path)
        resolved.append(str(p))
    if len(set(resolved)) != len(resolved):
        raise _err("base", "lists the same scenario file twice", path)
    return tuple(resolved)


def _grid(raw: dict, path: Path) -> dict[str, list]:
    grid = raw.get("grid", {})
    if not isinstance(grid, dict):
        raise _err("grid", "must be a table of key = [values]", path)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise _err(f"grid.{key}", f"must be a non-empty list of values, got {values!r}", path)
        if len(values) > MAX_AXIS_VALUES:
            raise _err(f"grid.{key}", f"at most {MAX_AXIS_VALUES} values", path)
        for v in values:
            if not _plain(v):
                raise _err(
                    f"grid.{key}",
                    f"values must be numbers, strings, booleans or lists of them, got {v!r}",
                    path,
                )
    return grid


def _random(raw: dict, path: Path) -> tuple[dict[str, dict], int, int]:
    rnd = raw.get("random", {})
    if not isinstance(rnd, dict):
        raise _err("random", "must be a table", path)
    for k in rnd:
        if k not in RANDOM_KEYS:
            raise _err(f"random.{k}", f"unknown key; [random] has {', '.join(RANDOM_KEYS)}", path)
    axes = rnd.get("axes", {})
    if not isinstance(axes, dict):
        raise _err("random.axes", "must be a table of key = {distribution = ...}", path)
    samples = _positive_int(rnd, "samples", "random.samples", path, 1)
    if axes and "samples" not in rnd:
        raise _err("random.samples", "is required when random.axes is given", path)
    seed = rnd.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _err("random.seed", f"must be an integer >= 0, got {seed!r}", path)
    for key, spec in axes.items():
        if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
            raise _err(
                f"random.axes.{key}",
                "must be one of {uniform = [lo, hi]}, {loguniform = [lo, hi]}, "
                "{integers = [lo, hi]}, {choice = [...]}",
                path,
            )
        ((kind, arg),) = spec.items()
        check_axis(f"random.axes.{key}.{kind}", kind, arg, path)
    return axes, samples or 1, seed


def load_sweep(
    path: str | Path, *, subset: str | None = None, overrides: dict[str, Any] | None = None
) -> Sweep:
    """Read and validate a sweep file and expand it into its runs.

    Every expanded run's scenario is loaded and its timing checked, so a misspelled grid
    key or a refused value stops the sweep before the first run.

    Parameters
    ----------
    path : path-like
        The sweep file.
    subset : str, optional
        The name of a ``[subsets.NAME]`` table: run only its cases.
    overrides : dict, optional
        Dotted scenario keys set last in every run (part of the run IDs).
    """
    sw = parse_sweep(path, subset=subset, overrides=overrides)
    return dataclasses.replace(sw, runs=tuple(expand(sw)))


def parse_sweep(
    path: str | Path, *, subset: str | None = None, overrides: dict[str, Any] | None = None
) -> Sweep:
    """Read and validate a sweep file without expanding it (:func:`load_sweep` also expands)."""
    path = Path(path)
    raw = read_toml(path, "sweep")
    for k in raw:
        if k not in KEYS:
            raise _err(k, f"unknown key; a sweep has {', '.join(KEYS)}", path)
    name = raw.get("name", path.stem)
    if not isinstance(name, str):
        raise _err("name", "expected a string", path)
    check_name("name", name, str(path))
    bases = _bases(raw, path)
    grid = _grid(raw, path)
    axes, samples, seed = _random(raw, path)
    metrics = raw.get("metrics", ["max_abs_tracking_error_deg", "rms_tracking_error_deg"])
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise _err("metrics", "must be a non-empty list of metric names", path)
    batch = _positive_int(raw, "batch_size", "batch_size", path, None)
    all_cases = parse_cases(raw.get("cases"), path)
    subsets = parse_subsets(raw.get("subsets"), all_cases, path)
    chosen = select(all_cases, subsets, subset, path)
    total = (
        len(bases)
        * math.prod(len(v) for v in grid.values())
        * math.prod(len(v) for v in chosen.values())
        * (samples if axes else 1)
    )
    if total > MAX_RUNS:
        where = "cases" if chosen else "grid" if grid else "random.samples"
        raise _err(where, f"{total} runs; at most {MAX_RUNS} per sweep", path)
    extra = dict(overrides or {})
    return Sweep(
        name, path, bases, grid, axes, samples, seed, tuple(metrics), batch, (), chosen, subsets, extra
    )


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def _samples(sw: Sweep) -> list[dict[str, Any]]:
    rng = np.random.default_rng(sw.seed)
    out: list[dict[str, Any]] = []
    for _ in range(sw.samples if sw.random_axes else 1):
        sample = {}
        for key, spec in sw.random_axes.items():
            ((kind, arg),) = spec.items()
            if kind == "uniform":
                sample[key] = _jsonable(rng.uniform(np.asarray(arg[0], float), np.asarray(arg[1], float)))
            elif kind == "loguniform":
                lo, hi = np.log(np.asarray(arg[0], float)), np.log(np.asarray(arg[1], float))
                sample[key] = _jsonable(np.exp(rng.uniform(lo, hi)))
            elif kind == "integers":
                sample[key] = int(rng.integers(int(arg[0]), int(arg[1]) + 1))
            else:
                sample[key] = _jsonable(arg[int(rng.integers(len(arg)))])
        out.append(sample)
    return out


def _file_digest(path: str | Path) -> str:
    from adaptarm.scenario.record import sha256_file

    try:
        return sha256_file(Path(path))
    except OSError as exc:
        raise ConfigError(str(path), f"cannot read: {exc.strerror or exc}") from None


def _describe(ov: dict[str, Any]) -> str:
    text = ", ".join(f"{k}={json.dumps(v)}" for k, v in ov.items())
    return text if len(text) <= 120 else text[:117] + "..."


def expand(sw: Sweep) -> list[RunSpec]:
    """All runs of a sweep, in a deterministic order, each validated and hashed.

    The order is: base files, then the product of the case axes, then the grid, then the
    random samples.
    """
    from adaptarm.scenario.cache import BuildCache

    random_sets = _samples(sw)
    keys = list(sw.grid)
    runs = []
    digests: dict[str, str] = {}
    read = BuildCache().read  # each base file parsed once (by path, time and size), a copy a run
    combos = list(combinations(sw.cases))
    for base in sw.bases:
        digests.setdefault(base, _file_digest(base))
        for labels, case_ov in combos:
            for combo in itertools.product(*(sw.grid[k] for k in keys)) if keys else [()]:
                for sample in random_sets:
                    own = dict(zip(keys, combo, strict=True)) | sample
                    runs.append(_run(sw, base, labels, case_ov | own | sw.extra, own, digests, read))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        raise _err("grid", "two runs are identical (the same base, cases and overrides)", sw.path)
    return runs


def _run(
    sw: Sweep, base: str, labels: dict[str, str], ov: dict[str, Any], own: dict, digests, read=None
) -> RunSpec:
    """One validated, hashed run (``own``: its grid and random overrides, named in errors;
    ``read``: the scenario files' reader, as :func:`adaptarm.scenario.scenarios.load` takes it)."""
    from adaptarm.scenario import scenarios
    from adaptarm.scenario.build import check_timing, input_files

    try:
        sc = scenarios.load(base, ov, read=read)
        check_timing(sc, 6)
        files = {}
        for key, p in input_files(sc).items():
            if not p.is_file():
                raise ConfigError(key, f"file not found: {p}")
            files[key] = digests.setdefault(str(p), _file_digest(p))
    except ConfigError as exc:
        where = " ".join(f"{a}={c}" for a, c in labels.items())
        what = ", ".join(x for x in (where, _describe(own)) if x) or "with no overrides"
        raise ConfigError(exc.field, f"{exc.problem} (in the run {what})", str(sw.path)) from None
    ident = {"base": base, "content": digests[base], "overrides": ov, "inputs": files}
    if labels:  # a sweep without cases keeps the run IDs it had before cases existed
        ident["cases"] = labels
    digest = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]
    return RunSpec(digest, base, ov, labels)
