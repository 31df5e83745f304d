"""The state a built-in controller shares with its C++ twin: named, inspectable, loadable.

A controller (or a part of one: an estimator, the predictor, the velocity filter) with a native
twin names every attribute it carries from one sample to the next in ``NATIVE_STATE``, by its
attribute path on the object (``"estimator.theta"``, ``"predictor.Z1"``, ``"_A"``). The twin's
``state()`` (``Controller::state`` of ``cpp/include/adaptarm/core.hpp``) returns the same names,
so that after a native run :mod:`adaptarm.sim.native` resets the Python object as the Python
loop does and loads the twin's final state into it (:meth:`TwinState.load_native_state`): the
object then holds what a Python run of the same scenario leaves, whichever backend ran.

Only the twinned built-in controllers carry this mixin; a user-written controller never runs on
the native loop and is never touched.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

import numpy as np

from adaptarm.base.errors import ConfigError

__all__ = ["TwinState"]


def _owner(obj: object, path: str) -> tuple[object, str]:
    """The object holding ``path`` (``"a.b.c"``: ``obj.a.b``) and the last attribute's name."""
    *parents, attr = path.split(".")
    for name in parents:
        obj = getattr(obj, name)
    return obj, attr


class TwinState:
    """Mixin: the native twin's state names (``NATIVE_STATE``), read and written by attribute path.

    A part whose names depend on its configuration overrides :meth:`native_state_names`; a
    controller composes its parts' names with :meth:`nested_state_names`.
    """

    NATIVE_STATE: ClassVar[tuple[str, ...]] = ()

    def native_state_names(self) -> tuple[str, ...]:
        """The attribute paths of the state, the names of the twin's ``state()`` entries."""
        return self.NATIVE_STATE

    def nested_state_names(self, attr: str) -> tuple[str, ...]:
        """The state names of the part ``self.<attr>`` (a :class:`TwinState`), prefixed ``attr.``."""
        part = getattr(self, attr)
        return tuple(f"{attr}.{name}" for name in part.native_state_names())

    def native_state(self) -> dict[str, np.ndarray | float]:
        """The state under the twin's names (copies; scalars as ``float``): what a run leaves."""
        out: dict[str, np.ndarray | float] = {}
        for path in self.native_state_names():
            owner, attr = _owner(self, path)
            value = getattr(owner, attr)
            out[path] = np.array(value, dtype=float) if np.ndim(value) else float(value)
        return out

    def load_native_state(self, state: Mapping[str, np.ndarray | float]) -> None:
        """Bring this object, reset as the loop resets it, to ``state`` (the twin's ``state()``
        after a native run): every entry written in place into the array that holds it (views of it,
        such as ``signals``, stay valid), scalars converted to the attribute's type; then
        :meth:`_native_state_loaded` re-derives what follows from the state (the regressor's model).

        Raises
        ------
        ConfigError
            When the names differ from :meth:`native_state_names` (a twin out of step with Python).
        """
        names = self.native_state_names()
        if set(state) != set(names):
            raise ConfigError(
                "simulation.backend",
                f"the native twin's state of {type(self).__name__} has entries {sorted(state)}, "
                f"the Python object {sorted(names)}: rebuild the native extension (make install)",
            )
        for path in names:
            owner, attr = _owner(self, path)
            value = state[path]
            current = getattr(owner, attr, None)
            if isinstance(current, np.ndarray) and current.shape == np.shape(value):
                current[...] = value
            elif np.ndim(value):
                setattr(owner, attr, np.array(value, dtype=float))
            else:  # a scalar: the attribute's own type (a flag stays a bool)
                kind = type(current) if isinstance(current, (bool, int)) else float
                setattr(owner, attr, kind(value))
        self._native_state_loaded()

    def _native_state_loaded(self) -> None:
        """Re-derive what follows from the loaded state (default: nothing)."""
