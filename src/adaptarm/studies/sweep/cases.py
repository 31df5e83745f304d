"""Named cases: sweep axes whose values are named sets of scenario overrides.

A sweep file may hold, next to ``[grid]`` and ``[random]``::

    [cases.robot.puma600]                  # axis "robot", case "puma600"
    "robot.name" = "puma600"
    "reference.start_deg" = [-60.0, -180.0, 90.0]

    [cases.payload.nominal]                # a value that depends on another axis's case
    "payload.mass_kg" = { by = "robot", egeland3 = 2.0, puma600 = 2.5 }

    [cases.controller.egeland]             # a scenario file's sections as overrides
    include = "../scenarios/compare/egeland.toml"

    [cases.controller."egeland+rls"]       # later files replace whole sections
    include = ["../scenarios/compare/egeland.toml", "../scenarios/compare/rls.toml"]

    [subsets.quick]                        # adaptarm sweep FILE --subset quick
    robot = ["puma600"]

The runs are the product of the axes, in the file's order (then the grid, then the random
samples). A case's overrides are its included files' keys (flattened to ``section.key``),
then its own keys; when two axes set the same key, the later axis wins. Every case name,
``by`` table, included file and subset is checked here, before anything runs; the overrides
of each expanded run are then validated as a scenario by :func:`adaptarm.studies.sweep.spec.expand`.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adaptarm.base.errors import ConfigError
from adaptarm.scenario.loaders import read_toml

__all__ = [
    "AXIS_NAME",
    "By",
    "CASE_NAME",
    "combinations",
    "flatten",
    "MAX_CASES",
    "parse_cases",
    "parse_subsets",
    "resolve",
    "select",
]

AXIS_NAME = re.compile(r"[a-z][a-z0-9_]*")
CASE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_+.-]*")
MAX_CASES = 10_000  # cases on one axis


@dataclass(frozen=True)
class By:
    """A value chosen by the case of another axis: ``{ by = "robot", puma600 = 2.5, ... }``."""

    axis: str
    values: dict[str, Any]


Cases = dict[str, dict[str, dict[str, Any]]]  # axis -> case -> dotted key -> value or By


def _err(key: str, problem: str, source: Path) -> ConfigError:
    return ConfigError(key, problem, str(source))


def _plain(v) -> bool:
    if isinstance(v, (bool, int, float, str)):
        return True
    return isinstance(v, list) and all(_plain(x) for x in v)


def flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as dotted keys: ``{"controller": {"kp": 1}}`` -> ``{"controller.kp": 1}``.

    A table with a ``by`` key is a value (:class:`By`'s raw form), not a section.
    """
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and "by" not in v:
            out |= flatten(v, key + ".")
        else:
            out[key] = v
    return out


def _includes(spec: Any, where: str, path: Path) -> dict[str, Any]:
    """The merged sections of the included scenario files (a later file replaces whole sections)."""
    files = [spec] if isinstance(spec, str) else spec
    if not files or not isinstance(files, list) or not all(isinstance(f, str) and f for f in files):
        raise _err(where, "must be a scenario file path or a non-empty list of them", path)
    merged: dict[str, Any] = {}
    for f in files:
        p = (path.parent / f).resolve()
        if not p.is_file():
            raise _err(where, f"scenario file not found: {f}", path)
        merged |= read_toml(p, "scenario")
    from adaptarm.scenario import scenarios

    try:  # each include must be a valid scenario fragment on its own
        fragment = dict(merged)
        if "controller" not in fragment and isinstance(fragment.get("estimator"), dict):
            fragment.pop("estimator")  # its keys depend on the run's controller: checked per run
        scenarios.from_dict(fragment, source=str(p))
    except ConfigError as exc:
        raise _err(where, f"{exc.field}: {exc.problem}", path) from None
    return flatten(merged)


def _value(key: str, v: Any, where: str, axes: dict[str, Any], axis: str, path: Path) -> Any:
    if not isinstance(v, dict):
        if not _plain(v):
            raise _err(where, f"values must be numbers, strings, booleans or lists of them, got {v!r}", path)
        return v
    by = v.get("by")
    if not isinstance(by, str) or by == axis or by not in axes:
        others = ", ".join(a for a in axes if a != axis) or "none"
        raise _err(f"{where}.by", f"must name another case axis (the file has: {others}), got {by!r}", path)
    values = {k: x for k, x in v.items() if k != "by"}
    names = list(axes[by])
    for k, x in values.items():
        if k not in names:
            raise _err(f"{where}.{k}", f"is not a case of axis {by!r} ({', '.join(names)})", path)
        if not _plain(x):
            raise _err(
                f"{where}.{k}", f"values must be numbers, strings, booleans or lists of them, got {x!r}", path
            )
    missing = [n for n in names if n not in values]
    if missing:
        raise _err(where, f"no value for the {by} case(s) {', '.join(missing)}", path)
    return By(by, values)


def parse_cases(raw: Any, path: Path) -> Cases:
    """Validate ``[cases.AXIS.CASE]`` tables into overrides per case (included files read)."""
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise _err("cases", "must be a table of [cases.AXIS.CASE] tables", path)
    for axis, table in raw.items():
        if not AXIS_NAME.fullmatch(axis):
            raise _err(f"cases.{axis}", "axis names are lower-case letters, digits and _", path)
        if not isinstance(table, dict) or not table or not all(isinstance(c, dict) for c in table.values()):
            raise _err(f"cases.{axis}", "must hold one or more [cases.AXIS.CASE] tables", path)
        if len(table) > MAX_CASES:
            raise _err(f"cases.{axis}", f"at most {MAX_CASES} cases", path)
        for case in table:
            if not CASE_NAME.fullmatch(case):
                raise _err(
                    f"cases.{axis}.{case}",
                    "case names are letters, digits and _ + . - (no spaces or /)",
                    path,
                )
    out: Cases = {}
    for axis, table in raw.items():
        out[axis] = {}
        for case, body in table.items():
            where = f"cases.{axis}.{case}"
            ov = _includes(body["include"], f"{where}.include", path) if "include" in body else {}
            own = flatten({k: v for k, v in body.items() if k != "include"})
            for key, v in own.items():
                if "." not in key and key not in ("name", "description"):
                    raise _err(
                        f"{where}.{key}", "case keys are scenario keys like payload.mass_kg, or include", path
                    )
                ov[key] = _value(key, v, f"{where}.{key}", raw, axis, path)
            out[axis][case] = ov
    return out


def parse_subsets(raw: Any, cases: Cases, path: Path) -> dict[str, dict[str, list[str]]]:
    """Validate ``[subsets.NAME]`` tables: for some case axes, the cases to keep."""
    if raw is None:
        return {}
    if not isinstance(raw, dict) or not all(isinstance(t, dict) for t in raw.values()):
        raise _err("subsets", "must be a table of [subsets.NAME] tables of AXIS = [case names]", path)
    for name, table in raw.items():
        for axis, names in table.items():
            where = f"subsets.{name}.{axis}"
            if axis not in cases:
                raise _err(where, f"is not a case axis (the file has: {', '.join(cases) or 'none'})", path)
            if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
                raise _err(where, "must be a non-empty list of case names", path)
            for n in names:
                if n not in cases[axis]:
                    raise _err(
                        where, f"{n!r} is not a case of axis {axis!r} ({', '.join(cases[axis])})", path
                    )
            if len(set(names)) != len(names):
                raise _err(where, "lists a case twice", path)
    return raw


def select(cases: Cases, subsets: dict[str, dict[str, list[str]]], subset: str | None, path: Path) -> Cases:
    """The cases of one subset (every case when ``subset`` is None)."""
    if subset is None:
        return cases
    if subset not in subsets:
        have = ", ".join(subsets) or "none"
        raise _err("--subset", f"no subset {subset!r} in this sweep file (it has: {have})", path)
    keep = subsets[subset]
    return {a: {c: ov for c, ov in t.items() if a not in keep or c in keep[a]} for a, t in cases.items()}


def combinations(cases: Cases) -> Iterator[tuple[dict[str, str], dict[str, Any]]]:
    """Every combination of one case per axis: ``(axis -> case name, overrides)`` with ``by`` resolved."""
    axes = list(cases)
    for names in itertools.product(*(cases[a] for a in axes)) if axes else [()]:
        labels = dict(zip(axes, names, strict=True))
        yield labels, resolve(cases, labels)


def resolve(cases: Cases, labels: dict[str, str]) -> dict[str, Any]:
    """The overrides of one combination of cases (later axes win on a shared key)."""
    ov: dict[str, Any] = {}
    for axis, name in labels.items():
        for key, v in cases[axis][name].items():
            ov[key] = v.values[labels[v.axis]] if isinstance(v, By) else v
    return ov
