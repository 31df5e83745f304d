"""The one bounded reader of user files: TOML scenarios and sweeps, ``--set`` values, JSON run records.

Python's ``tomllib`` and ``json`` accept anything their grammar allows: a value nested a
thousand levels deep (``RecursionError``), a 400-digit integer (``OverflowError`` later, in
``float()``), a gigabyte-sized file. Every file or text adaptarm reads from a user goes
through :func:`parse_toml` or :func:`read_json`, which refuse such input with a one-line
:class:`~adaptarm.base.errors.ConfigError` before anything else looks at it.

Limits (all generous for real scenarios): :data:`MAX_FILE_BYTES`, :data:`MAX_DEPTH` levels of
nested tables and arrays, integers within +-:data:`MAX_ABS_INT` (exact in a float and in
JSON), strings of at most :data:`MAX_STRING_CHARS` characters.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from adaptarm.base.errors import ConfigError

__all__ = [
    "check_value",
    "MAX_ABS_INT",
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "MAX_OVERRIDE_CHARS",
    "MAX_STRING_CHARS",
    "parse_toml",
    "parse_toml_value",
    "read_json",
    "read_toml",
]

MAX_FILE_BYTES = 1 << 20  # 1 MiB: the largest shipped scenario is under 2 KiB
MAX_DEPTH = 12  # a sweep's random.axes."key".uniform = [[...], [...]] is 6 deep
MAX_ABS_INT = 2**53  # integers beyond this are not exact as floats
MAX_STRING_CHARS = 10_000
MAX_OVERRIDE_CHARS = 100_000


def check_value(value: Any, where: str, source: str | None = None) -> None:
    """Refuse nesting deeper than :data:`MAX_DEPTH`, huge integers and huge strings.

    Iterative (no recursion), so it is safe on any structure ``tomllib`` or ``json`` returned.
    """
    stack: list[tuple[Any, str, int]] = [(value, where, 0)]
    while stack:
        v, path, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ConfigError(path, f"nested more than {MAX_DEPTH} levels deep", source)
        if isinstance(v, bool):
            continue
        if isinstance(v, int):
            if abs(v) > MAX_ABS_INT:
                raise ConfigError(
                    path,
                    f"integer out of range: about {int(v.bit_length() * 0.30103) + 1} digits (|value| must be <= 2**53)",
                    source,
                )
        elif isinstance(v, str):
            if len(v) > MAX_STRING_CHARS:
                raise ConfigError(path, f"string longer than {MAX_STRING_CHARS} characters", source)
        elif isinstance(v, dict):
            for k, x in v.items():
                if len(str(k)) > MAX_STRING_CHARS:
                    raise ConfigError(path, f"key longer than {MAX_STRING_CHARS} characters", source)
                stack.append((x, f"{path}.{k}" if path else str(k), depth + 1))
        elif isinstance(v, list):
            for i, x in enumerate(v):
                stack.append((x, f"{path}[{i}]", depth + 1))


def _read_bytes(path: Path, what: str) -> bytes:
    if not path.exists():
        raise ConfigError(what, f"file not found: {path}")
    if not path.is_file():
        raise ConfigError(what, f"not a regular file: {path}")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(
                what, f"file larger than {MAX_FILE_BYTES // 1024} KiB ({size} bytes)", str(path)
            )
        with path.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(what, f"cannot read {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(what, f"file larger than {MAX_FILE_BYTES // 1024} KiB", str(path))
    return data


def _decode(data: bytes, what: str, source: str | None) -> str:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(what, "not a UTF-8 text file", source) from None
    if "\x00" in text:
        raise ConfigError(what, "contains a NUL character: not a text file", source)
    return text


def parse_toml(text: str, what: str = "scenario", source: str | None = None) -> dict[str, Any]:
    """Parse TOML text within the limits; any problem is a one-line :class:`ConfigError`."""
    if len(text) > MAX_FILE_BYTES:
        raise ConfigError(what, f"text larger than {MAX_FILE_BYTES // 1024} KiB", source)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(what, f"invalid TOML: {exc}", source) from None
    except RecursionError:
        raise ConfigError(what, f"nested more than {MAX_DEPTH} levels deep", source) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ConfigError(what, f"invalid TOML: {str(exc).split(';')[0]}", source) from None
    check_value(raw, "", source)
    return raw


def read_toml(path: str | Path, what: str = "scenario") -> dict[str, Any]:
    """Read and parse a TOML file within the limits."""
    path = Path(path)
    return parse_toml(_decode(_read_bytes(path, what), what, str(path)), what, str(path))


def parse_toml_value(text: str, what: str) -> Any:
    """One TOML value, as in ``--set key=VALUE``; text that is not TOML is returned as a string."""
    if len(text) > MAX_OVERRIDE_CHARS:
        raise ConfigError(what, f"value longer than {MAX_OVERRIDE_CHARS} characters")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    except RecursionError:
        raise ConfigError(what, f"nested more than {MAX_DEPTH} levels deep") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ConfigError(what, f"invalid value: {str(exc).split(';')[0]}") from None
    check_value(value, what)
    return value


def read_json(path: str | Path, what: str) -> Any:
    """Read a JSON file (a run record) within the same limits."""
    path = Path(path)
    text = _decode(_read_bytes(path, what), what, str(path))
    try:
        value = json.loads(text)
    except ValueError as exc:  # JSONDecodeError, or an integer of more than 4300 digits
        raise ConfigError(what, f"invalid JSON: {str(exc).split(';')[0]}", str(path)) from None
    except RecursionError:
        raise ConfigError(what, f"nested more than {MAX_DEPTH} levels deep", str(path)) from None
    check_value(value, "", str(path))
    return value
