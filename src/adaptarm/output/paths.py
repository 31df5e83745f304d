"""Where the shipped scenario and sweep files live.

Installed from a wheel, they are package data (``adaptarm/output/data/scenarios``, ``.../sweeps``),
found through :mod:`importlib.resources`. In a source checkout (an editable install) they are
the repository's top-level ``scenarios/`` and ``sweeps/`` folders. Either way a missing folder
is a one-line error, never a silently different result.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from adaptarm.base.errors import ConfigError

__all__ = ["scenario_dir", "scenario_path", "sweep_dir"]


def _shipped(folder: str, marker: str) -> Path:
    packaged = Path(str(resources.files("adaptarm.output"))) / "data" / folder
    if (packaged / marker).is_file():
        return packaged
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / folder
        if (cand / marker).is_file():
            return cand
    raise ConfigError(
        folder, f"cannot find the shipped {folder}/ folder (not in the package data, no checkout)"
    )


def scenario_dir() -> Path:
    """The shipped ``scenarios/`` folder (package data, or the checkout's)."""
    return _shipped("scenarios", "egeland-position.toml")


def sweep_dir() -> Path:
    """The shipped ``sweeps/`` folder (package data, or the checkout's)."""
    return _shipped("sweeps", "small.toml")


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario by stem, e.g. ``"egeland-position"``."""
    p = scenario_dir() / f"{name}.toml"
    if not p.is_file():
        raise ConfigError("scenario", f"no shipped scenario {name!r}")
    return p
