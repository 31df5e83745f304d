"""Robot models: the immutable :class:`Robot`, DH and URDF builders, built-in arms."""

from __future__ import annotations

from collections.abc import Callable

from ..errors import ConfigError
from .builtin import egeland3, puma560, puma560_3, puma600
from .dh import DHLink, build_dh_model, dh_forward_kinematics
from .robot import Robot
from .urdf import from_urdf

_BUILTIN: dict[str, Callable[..., Robot]] = {
    "puma600": puma600,
    "puma560": puma560,
    "puma560-3": puma560_3,
    "egeland3": egeland3,
}


def names() -> tuple[str, ...]:
    """Names of the built-in robots."""
    return tuple(_BUILTIN)


def get(name: str, **options) -> Robot:
    """Return the built-in robot ``name`` (``options`` such as ``friction=True`` pass through)."""
    try:
        factory = _BUILTIN[name]
    except KeyError:
        raise ConfigError(
            "robot.name", f"unknown robot {name!r}; choose one of {', '.join(_BUILTIN)}"
        ) from None
    try:
        return factory(**options)
    except TypeError as exc:
        raise ConfigError("robot", f"{name} does not accept options {sorted(options)}: {exc}") from None


__all__ = [
    "DHLink",
    "Robot",
    "build_dh_model",
    "dh_forward_kinematics",
    "egeland3",
    "from_urdf",
    "get",
    "names",
    "puma560",
    "puma560_3",
    "puma600",
]
