"""The controller registry: ``[controller] type = "..."`` picks a ``Config`` class and a factory.

A scenario's ``[controller]`` section is a tagged union on ``type``: the registered
``Config`` (a frozen dataclass of typed keys, see :mod:`adaptarm.controllers.config`) parses
the rest of the table, so a key the type does not have is refused, naming the type and its
keys. ``build``, ``compare``, sweeps and the scenario reference all go through here.

Adding a controller touches its own module (its ``Config`` and ``from_config``), one line of
:data:`BUILTIN`, and its tests. A user can register one at run time::

    register_controller("toy", ToyConfig, build_toy)

where ``build_toy(ctx, config)`` gets a :class:`adaptarm.build.BuildContext` and returns an
object with ``reset``/``step``/``signals`` (:class:`adaptarm.controllers.base.Controller`).
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError

# type -> (module under adaptarm.controllers, Config class, factory function)
BUILTIN: dict[str, tuple[str, str, str]] = {
    "computed_torque": ("computed_torque", "ComputedTorqueConfig", "from_config"),
    "computed_torque_oracle": ("computed_torque", "ComputedTorqueOracleConfig", "from_config"),
    "pd_gravity": ("pd_gravity", "PDGravityConfig", "from_config"),
    "egeland": ("egeland", "EgelandConfig", "from_config"),
    "kim_shin": ("kim_shin", "KimShinConfig", "from_config"),
    "slotine_li": ("baselines", "SlotineLiConfig", "from_config"),
    "craig_hsu_sastry": ("baselines", "CraigHsuSastryConfig", "from_config"),
}
DEFAULT_TYPE = "computed_torque"


@dataclass(frozen=True)
class ControllerType:
    """A registered controller: its ``Config`` class and ``build(ctx, config) -> controller``."""

    name: str
    config: type
    build: Callable[[Any, Any], Any]


_registry: dict[str, ControllerType] = {}


def register_controller(name: str, config: type, build: Callable[[Any, Any], Any], *, replace: bool = False):
    """Register a controller type; ``config`` must be a frozen dataclass with a ``type`` key."""
    _load_builtins()
    if not dataclasses.is_dataclass(config) or "type" not in {f.name for f in dataclasses.fields(config)}:
        raise ConfigError("controller.type", f"{name}: the Config must be a dataclass with a 'type' key")
    if name in _registry and not replace:
        raise ConfigError("controller.type", f"{name!r} is already registered")
    _registry[name] = ControllerType(name, config, build)
    return _registry[name]


def unregister_controller(name: str) -> None:
    """Remove a type registered at run time (built-in types stay)."""
    if name in BUILTIN:
        raise ConfigError("controller.type", f"{name!r} is built in")
    _registry.pop(name, None)


def _load_builtins() -> None:
    for name, (module, config, factory) in BUILTIN.items():
        if name not in _registry:
            mod = importlib.import_module(f"adaptarm.controllers.{module}")
            _registry[name] = ControllerType(name, getattr(mod, config), getattr(mod, factory))


def controller_names() -> tuple[str, ...]:
    """Every registered type, built-ins first."""
    _load_builtins()
    return tuple(_registry)


def controller_type(name: Any, source: str | None = None) -> ControllerType:
    """The registered type ``name``, or a one-line error listing the types."""
    _load_builtins()
    if not isinstance(name, str):
        raise ConfigError("controller.type", f"expected a string, got {name!r}", source)
    if name not in _registry:
        hint = difflib.get_close_matches(name, list(_registry), n=1)
        extra = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise ConfigError("controller.type", f"{name!r} is not one of {', '.join(_registry)}{extra}", source)
    return _registry[name]
