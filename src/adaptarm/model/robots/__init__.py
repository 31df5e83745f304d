"""Robot models: the immutable :class:`Robot`, DH and URDF builders, built-in arms."""

from __future__ import annotations

from collections.abc import Callable

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots.arms import iiwa14, panda, robot_file, ur5
from adaptarm.model.robots.builtin import egeland3, puma560, puma560_3, puma600
from adaptarm.model.robots.dh import (
    DHLink,
    MDHLink,
    build_dh_model,
    build_mdh_model,
    dh_forward_kinematics,
    mdh_forward_kinematics,
)
from adaptarm.model.robots.friction import FrictionModel
from adaptarm.model.robots.loader import from_file
from adaptarm.model.robots.robot import Robot

from_urdf = from_file  # the 0.1 name: every file type goes through the same loader

_BUILTIN: dict[str, Callable[..., Robot]] = {
    "puma600": puma600,
    "puma560": puma560,
    "puma560-3": puma560_3,
    "egeland3": egeland3,
    "ur5": ur5,
    "panda": panda,
    "iiwa14": iiwa14,
}


def file_of(name: str):
    """Path of the robot file behind ``name`` (:func:`adaptarm.model.robots.arms.robot_file`)."""
    return robot_file(name)


def names() -> tuple[str, ...]:
    """Names of the built-in robots."""
    return tuple(_BUILTIN)


def get(name: str, *, gravity_m_s2: float | None = None, **options) -> Robot:
    """Return the built-in robot ``name`` (``options`` such as ``friction=True`` pass through).

    ``friction=True`` means the robot's published friction; a robot without one refuses it.
    """
    try:
        factory = _BUILTIN[name]
    except KeyError:
        raise ConfigError(
            "robot.name", f"unknown robot {name!r}; choose one of {', '.join(_BUILTIN)}"
        ) from None
    try:
        robot = factory(**options)
    except TypeError:
        if options.get("friction"):
            raise ConfigError(
                "robot.friction", f"{name} has no published friction model; give a [robot.friction] table"
            ) from None
        raise ConfigError("robot", f"{name} does not accept options {sorted(options)}") from None
    if gravity_m_s2 is not None and gravity_m_s2 != robot.gravity_m_s2:
        robot = robot.with_gravity(gravity_m_s2)
    return robot


__all__ = [
    "DHLink",
    "FrictionModel",
    "MDHLink",
    "Robot",
    "build_dh_model",
    "build_mdh_model",
    "dh_forward_kinematics",
    "egeland3",
    "file_of",
    "from_file",
    "from_urdf",
    "get",
    "iiwa14",
    "mdh_forward_kinematics",
    "names",
    "panda",
    "puma560",
    "puma560_3",
    "puma600",
    "ur5",
]
