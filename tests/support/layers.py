"""The package's layers as the import-linter contract in pyproject.toml names them."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def layer_folders() -> set[str]:
    """The top-level folders of ``adaptarm``: one per layer of the ``layers`` contract."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    (contract,) = [c for c in config["tool"]["importlinter"]["contracts"] if c["name"] == "layers"]
    return {
        module.strip().removeprefix("adaptarm.")
        for layer in contract["layers"]
        for module in layer.split("|")
    }
