"""Build a Pinocchio model from an SDF (Gazebo, Drake) file with Pinocchio's SDF parser.

Pinocchio reads SDF only when it was compiled with ``libsdformat`` (``pin.WITH_SDFORMAT``).
The PyPI wheels of ``pin`` 4.1 are not: there an SDF file is refused, in one line, naming
the alternatives (a URDF or MJCF export of the same arm; ``gz sdf -p`` prints an SDF's
resolved XML, and ROS's ``sdformat_urdf`` converts it to URDF).
"""

from __future__ import annotations

from pathlib import Path

import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots.urdf import UrdfInfo, info_from_model

__all__ = ["load_sdf_model", "sdf_supported"]


def sdf_supported() -> bool:
    """Whether the installed Pinocchio reads SDF."""
    return bool(getattr(pin, "WITH_SDFORMAT", False))


def _root_link(path: Path) -> str:
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError("robot.urdf", f"cannot parse {path.name}: {exc}") from None
    model = root.find("model")
    link = model.find("link") if model is not None else None
    if link is None:
        raise ConfigError("robot.urdf", f"{path.name}: no <model> with a <link>")
    return link.get("name", "")


def load_sdf_model(path: Path) -> tuple[pin.Model, UrdfInfo, list[str], dict]:
    """The Pinocchio model of an SDF file (refused when Pinocchio has no SDF support)."""
    if not sdf_supported():
        raise ConfigError(
            "robot.urdf",
            f"{path.name}: the installed Pinocchio {pin.__version__} was built without SDFormat "
            "(pin.WITH_SDFORMAT is False), so SDF cannot be read; convert it to URDF (sdformat_urdf) "
            "or use the arm's URDF or MJCF",
        )
    try:
        built = pin.buildModelsFromSdf(str(path), root_link_name=_root_link(path), geometry_types=[])
        model = built[0] if isinstance(built, tuple) else built
    except (RuntimeError, ValueError) as exc:  # pragma: no cover - needs an SDFormat build
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError("robot.urdf", f"cannot parse {path.name}: {first}") from None
    return model, info_from_model(model, path.name), [], {}  # pragma: no cover
