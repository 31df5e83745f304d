"""The typed-key machinery behind scenarios and controller configs.

A key is a dataclass field declared with :func:`key`: its default, kind, unit, one-line
meaning and bounds. :func:`coerce` validates one value against its declaration and
:func:`parse_section` a whole table against a frozen dataclass, so a scenario section and a
controller's ``Config`` are parsed, refused and documented by the same code.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import field
from typing import Any

from adaptarm.base.errors import ConfigError

__all__ = ["coerce", "key", "KINDS", "markdown_rows", "parse_section"]

KINDS = (
    "float",
    "int",
    "bool",
    "str",
    "floats",
    "vector",
    "matrix",
    "changes",
    "joint_values",
    "friction",
    "names",
)


def key(
    default: Any,
    kind: str,
    unit: str,
    doc: str,
    *,
    choices: tuple[str, ...] | None = None,
    optional: bool = False,
    min_value: float | None = None,
    max_value: float | None = None,
):
    """Declare a scenario key: its default, kind, unit and one-line meaning."""
    meta = {
        "kind": kind,
        "unit": unit,
        "doc": doc,
        "choices": choices,
        "optional": optional,
        "min": min_value,
        "max": max_value,
    }
    if isinstance(default, list):
        return field(default_factory=lambda d=tuple(default): list(d), metadata=meta)
    if isinstance(default, dict):
        items = tuple(default.items())
        return field(default_factory=lambda d=items: dict(d), metadata=meta)
    return field(default=default, metadata=meta)


def _err(key: str, problem: str, source: str) -> ConfigError:
    return ConfigError(key, problem, source or None)


def _number(key: str, v: Any, source: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(key, f"expected a number, got {type(v).__name__} {_short(v)}", source)
    f = float(v)
    if f != f or f in (float("inf"), float("-inf")):
        raise _err(key, "must be finite", source)
    return f


def _short(v: Any) -> str:
    """``repr(v)``, at most 60 characters (a 200 000-character value is not echoed back)."""
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _with_unit(x: float, unit: str) -> str:
    return f"{x:.6g} {unit}" if unit and unit != "-" else f"{x:.6g}"


def _bounded(key: str, meta: dict, f: float, source: str) -> float:
    """``f`` within the declared ``[min, max]``; the message gives the bound and the value with the unit."""
    unit = meta.get("unit", "")
    if meta["min"] is not None and f < meta["min"]:
        raise _err(key, f"must be >= {_with_unit(meta['min'], unit)}, got {_with_unit(f, unit)}", source)
    if meta["max"] is not None and f > meta["max"]:
        raise _err(key, f"must be <= {_with_unit(meta['max'], unit)}, got {_with_unit(f, unit)}", source)
    return f


def _numbers(key: str, meta: dict, v: list | tuple, source: str) -> list[float]:
    return [_bounded(f"{key}[{i}]", meta, _number(f"{key}[{i}]", x, source), source) for i, x in enumerate(v)]


def _str(key: str, meta: dict, v: Any, source: str) -> str:
    if not isinstance(v, str):
        raise _err(key, f"expected a string, got {type(v).__name__} {_short(v)}", source)
    if meta["choices"] and v not in meta["choices"]:
        hint = difflib.get_close_matches(v, meta["choices"], n=1)
        extra = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise _err(key, f"{_short(v)} is not one of {', '.join(meta['choices'])}{extra}", source)
    return v


def _bool(key: str, meta: dict, v: Any, source: str) -> bool:
    if not isinstance(v, bool):
        raise _err(key, f"expected true or false, got {_short(v)}", source)
    return v


def _int(key: str, meta: dict, v: Any, source: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _err(key, f"expected an integer, got {_short(v)}", source)
    if meta["min"] is not None and v < meta["min"]:
        raise _err(key, f"must be >= {meta['min']:g}, got {_with_unit(v, '')}", source)
    if meta["max"] is not None and v > meta["max"]:
        raise _err(key, f"must be <= {meta['max']:g}, got {_with_unit(v, '')}", source)
    return v


def _float(key: str, meta: dict, v: Any, source: str) -> float:
    return _bounded(key, meta, _number(key, v, source), source)


def _floats(key: str, meta: dict, v: Any, source: str) -> float | list[float]:
    if isinstance(v, (list, tuple)):
        return _numbers(key, meta, v, source)
    return _float(key, meta, v, source)


def _vector(key: str, meta: dict, v: Any, source: str) -> list[float]:
    if not isinstance(v, (list, tuple)):
        raise _err(key, f"expected a list of numbers, got {type(v).__name__} {_short(v)}", source)
    return _numbers(key, meta, v, source)


def _matrix(key: str, meta: dict, v: Any, source: str) -> float | list:
    if not isinstance(v, (list, tuple)):
        return _float(key, meta, v, source)
    if not v:
        raise _err(key, "expected a number, a diagonal or a square matrix, got an empty list", source)
    if not any(isinstance(r, (list, tuple)) for r in v):
        return _numbers(key, meta, v, source)
    if not all(isinstance(r, (list, tuple)) and len(r) == len(v) for r in v):
        raise _err(key, "a matrix must be a square list of equal-length rows", source)
    return [_numbers(f"{key}[{i}]", meta, r, source) for i, r in enumerate(v)]


def _joint_values(key: str, meta: dict, v: Any, source: str) -> dict[str, float]:
    if not isinstance(v, dict):
        raise _err(key, "expected a table {joint_name = value, ...}", source)
    return {str(k): _float(f"{key}.{k}", meta, x, source) for k, x in v.items()}


def _friction(key: str, meta: dict, v: Any, source: str) -> bool | dict[str, Any]:
    if isinstance(v, bool):
        return v
    if not isinstance(v, dict):
        raise _err(key, "expected true, false or a [robot.friction] table", source)
    out: dict[str, Any] = {}
    for k, x in v.items():
        if k == "model":
            if not isinstance(x, str):
                raise _err(f"{key}.model", "expected a string", source)
            out[k] = x
        elif isinstance(x, (list, tuple)):
            out[k] = _numbers(f"{key}.{k}", meta, x, source)
        else:
            out[k] = _float(f"{key}.{k}", meta, x, source)
    return out


MAX_CHANGE_MASS_KG = 1e4  # the payload.mass_kg bound


def _changes(key: str, meta: dict, v: Any, source: str) -> list[dict[str, float]]:
    if not isinstance(v, list):
        raise _err(key, "expected a list of tables {t_s = ..., mass_kg = ...}", source)
    out = []
    for i, item in enumerate(v):
        if not isinstance(item, dict) or set(item) != {"t_s", "mass_kg"}:
            raise _err(f"{key}[{i}]", "expected a table with exactly t_s and mass_kg", source)
        t = _number(f"{key}[{i}].t_s", item["t_s"], source)
        m = _number(f"{key}[{i}].mass_kg", item["mass_kg"], source)
        if t < 0 or m < 0:
            raise _err(f"{key}[{i}]", "t_s and mass_kg must be >= 0", source)
        if m > MAX_CHANGE_MASS_KG:
            raise _err(f"{key}[{i}].mass_kg", f"must be <= {MAX_CHANGE_MASS_KG:g} kg, got {m:.6g} kg", source)
        out.append({"t_s": t, "mass_kg": m})
    return out


def _names(key: str, meta: dict, v: Any, source: str) -> dict[str, str]:
    """``{name = "text"}``: package folders, xacro arguments (numbers and booleans as text)."""
    if not isinstance(v, dict):
        raise _err(key, 'expected a table {name = "value", ...}', source)
    bad = [k for k, x in v.items() if not isinstance(x, (str, bool, int, float))]
    if bad:
        raise _err(f"{key}.{bad[0]}", "expected a string, number or boolean", source)
    return {str(k): (str(x).lower() if isinstance(x, bool) else str(x)) for k, x in v.items()}


_COERCE = {
    "str": _str,
    "bool": _bool,
    "int": _int,
    "float": _float,
    "floats": _floats,
    "vector": _vector,
    "matrix": _matrix,
    "joint_values": _joint_values,
    "friction": _friction,
    "changes": _changes,
    "names": _names,
}


def coerce(key: str, meta: dict, v: Any, source: str) -> Any:
    """Validate one value against its declaration (kind, choices, bounds); a one-line error names ``key``.

    Bounds (``min_value``, ``max_value``) apply to a number and to every element of a list,
    matrix or table of numbers; the message gives the bound and the value in the key's unit.
    """
    if v is None:
        if meta["optional"]:
            return None
        raise _err(key, "must not be empty", source)
    try:
        fn = _COERCE[meta["kind"]]
    except KeyError:
        raise AssertionError(meta["kind"]) from None
    return fn(key, meta, v, source)


def parse_section(
    name: str, cls: type, raw: Any, source: str, *, replaced: dict[str, str] | None = None, owner: str = ""
):
    """Validate the table ``raw`` into ``cls(**raw)``; ``owner`` names whose keys they are in errors."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise _err(name, "must be a table", source)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in raw.items():
        dotted = f"{name}.{key}"
        if replaced and dotted in replaced:
            raise _err(dotted, replaced[dotted], source)
        if key not in fields:
            hint = difflib.get_close_matches(key, list(fields), n=1)
            extra = f" (did you mean {name}.{hint[0]}?)" if hint else ""
            if owner:
                valid = ", ".join(sorted(fields))
                raise _err(dotted, f"not a key of {owner}{extra}; its keys are {valid}", source)
            raise _err(dotted, f"unknown key{extra}", source)
        kwargs[key] = coerce(dotted, fields[key].metadata, value, source)
    return cls(**kwargs)


def markdown_rows(cls: type) -> list[str]:
    """One table row per key of ``cls``: key, kind, unit, default, meaning."""
    lines = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        kind = meta["kind"] + (f" ({' / '.join(meta['choices'])})" if meta["choices"] else "")
        shown = "unset" if default is None else repr(default).replace("'", '"').replace("|", "\\|")
        lines.append(f"| `{f.name}` | {kind} | {meta['unit'] or '-'} | `{shown}` | {meta['doc']} |")
    return lines
