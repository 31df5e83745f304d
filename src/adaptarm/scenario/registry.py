"""The controller registry: ``[controller] type = "..."`` picks a ``Config`` class and a factory.

A scenario's ``[controller]`` section is a tagged union on ``type``: the registered
``Config`` (a frozen dataclass of typed keys, see :mod:`adaptarm.control.controllers.config`) parses
the rest of the table, so a key the type does not have is refused, naming the type and its
keys. ``build``, ``compare``, sweeps and the scenario reference all go through here.

The ``[estimator]`` section is a tagged union too (:mod:`adaptarm.control.estimators.config`):
:func:`estimator_config` picks its ``Config`` class from ``estimator.type`` and the
controller, which lists the estimators it takes in ``Config.ESTIMATORS`` (its default first).

Adding a controller touches its own module (its ``Config`` and ``from_config``), one line of
:data:`BUILTIN`, and its tests. A user can register one at run time::

    register_controller("toy", ToyConfig, build_toy)

where ``build_toy(ctx, config)`` gets a :class:`adaptarm.scenario.build.BuildContext` and returns an
object with ``reset``/``step``/``signals`` (:class:`adaptarm.control.controllers.base.Controller`).
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from adaptarm.base.errors import ConfigError

__all__ = [
    "BUILTIN",
    "controller_type",
    "ControllerType",
    "DEFAULT_TYPE",
    "estimator_config",
    "ESTIMATORS",
    "register_controller",
    "unregister_controller",
]

# type -> (module under adaptarm.control.controllers, Config class, factory function)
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

    @property
    def estimators(self) -> tuple[str, ...]:
        """The estimator types this controller takes, its default first (``()``: none)."""
        return tuple(getattr(self.config, "ESTIMATORS", ()))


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
            mod = importlib.import_module(f"adaptarm.control.controllers.{module}")
            _registry[name] = ControllerType(name, getattr(mod, config), getattr(mod, factory))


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


# estimator type -> Config class in adaptarm.control.estimators.config
ESTIMATORS: dict[str, str] = {"rpem": "RPEMConfig", "rls": "RLSConfig", "gradient": "GradientConfig"}


def estimator_config(name: Any, controller: ControllerType, source: str | None = None) -> type:
    """The ``Config`` class of ``[estimator] type = name`` under ``controller``.

    ``auto`` is the controller's own estimator (the first of its ``ESTIMATORS``), or the
    shared keys only when it takes none. An estimator the controller cannot take is refused.
    """
    from adaptarm.control.estimators import config

    if not isinstance(name, str):
        raise ConfigError("estimator.type", f"expected a string, got {name!r}", source)
    takes = controller.estimators
    unknown = [t for t in takes if t not in ESTIMATORS]
    if unknown:
        raise ConfigError(
            "estimator.type",
            f"controller {controller.name!r} lists unknown estimator types {unknown} in its "
            f"Config.ESTIMATORS (known: {', '.join(ESTIMATORS)})",
            source,
        )
    if name == "auto":
        return getattr(config, ESTIMATORS[takes[0]]) if takes else config.EstimatorConfig
    if name not in ESTIMATORS:
        hint = difflib.get_close_matches(name, list(ESTIMATORS), n=1)
        extra = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise ConfigError(
            "estimator.type", f"{name!r} is not one of auto, {', '.join(ESTIMATORS)}{extra}", source
        )
    if name not in takes:
        what = f"it takes {', '.join(takes)}" if takes else "it takes no estimator"
        raise ConfigError(
            "estimator.type", f"{name!r} cannot feed controller {controller.name!r}; {what}", source
        )
    return getattr(config, ESTIMATORS[name])
