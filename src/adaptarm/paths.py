"""Where the shipped scenario files live."""

from __future__ import annotations

from pathlib import Path

from .errors import ConfigError


def scenario_dir() -> Path:
    """The repository's ``scenarios/`` folder (the package is installed from the source tree)."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "scenarios"
        if (cand / "egeland-position.toml").is_file():
            return cand
    raise ConfigError("scenarios", "cannot find the shipped scenarios/ folder; run from a source checkout")


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario by stem, e.g. ``"egeland-position"``."""
    p = scenario_dir() / f"{name}.toml"
    if not p.is_file():
        raise ConfigError("scenario", f"no shipped scenario {name!r}")
    return p
