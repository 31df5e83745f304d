"""Re-export shims for the module paths of adaptarm 0.1 (before the layered layout).

``import adaptarm.simulation`` still works for one release: a meta-path finder maps each old
dotted name onto its new home, emits one :class:`DeprecationWarning` naming the new path, and
hands back the new module object itself (so ``adaptarm.simulation is adaptarm.sim.loop``).
The table holds strings only, so this module imports no layer above it.
"""

from __future__ import annotations

import importlib
import sys
import warnings

__all__ = ["MOVED", "install"]

MOVED: dict[str, str] = {
    "adaptarm.errors": "adaptarm.base.errors",
    "adaptarm.units": "adaptarm.base.units",
    "adaptarm.schema": "adaptarm.base.schema",
    "adaptarm.io": "adaptarm.output.io",
    "adaptarm.outputs": "adaptarm.output.outputs",
    "adaptarm.tables": "adaptarm.output.tables",
    "adaptarm.plotting": "adaptarm.output.plotting",
    "adaptarm.paths": "adaptarm.output.paths",
    "adaptarm.payload": "adaptarm.model.payload",
    "adaptarm.regressor": "adaptarm.model.regressor",
    "adaptarm.trajectories": "adaptarm.model.trajectories",
    "adaptarm.robots": "adaptarm.model.robots",
    "adaptarm.controllers": "adaptarm.control.controllers",
    "adaptarm.estimators": "adaptarm.control.estimators",
    "adaptarm.simulation": "adaptarm.sim.loop",
    "adaptarm.timing": "adaptarm.sim.timing",
    "adaptarm.results": "adaptarm.sim.results",
    "adaptarm.metrics": "adaptarm.sim.metrics",
    "adaptarm.native": "adaptarm.sim.native",
    "adaptarm.loaders": "adaptarm.scenario.loaders",
    "adaptarm.scenarios": "adaptarm.scenario.scenarios",
    "adaptarm.registry": "adaptarm.scenario.registry",
    "adaptarm.build": "adaptarm.scenario.build",
    "adaptarm.record": "adaptarm.scenario.record",
    "adaptarm.experiments": "adaptarm.studies.experiments",
    "adaptarm.sweep": "adaptarm.studies.sweep",
    "adaptarm.compare": "adaptarm.studies.compare",
    "adaptarm.report": "adaptarm.studies.report",
    "adaptarm.bench": "adaptarm.studies.bench",
    "adaptarm.opcount": "adaptarm.studies.opcount",
    "adaptarm.inspection": "adaptarm.tools.inspection",
    "adaptarm.animate": "adaptarm.tools.animate",
    "adaptarm.mujoco_export": "adaptarm.tools.mujoco_export",
}


def new_name(old: str) -> str | None:
    """The new dotted name of an old module path (or of a module below an old package)."""
    for prefix, target in MOVED.items():
        if old == prefix or old.startswith(prefix + "."):
            return target + old[len(prefix) :]
    return None


# The finder and the loader follow the protocols of importlib.abc without subclassing it:
# importing importlib.abc costs 8 ms, a third of what a command forwarded to `adaptarm serve`
# pays before it is handed over.


class _Alias:
    """Loads an old path as a thin module that forwards every attribute to the new module."""

    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec):
        return None  # the default module object

    def exec_module(self, module) -> None:
        real = importlib.import_module(self.target)
        module.__getattr__ = lambda name: getattr(real, name)
        module.__doc__ = real.__doc__
        module.__all__ = getattr(real, "__all__", [n for n in vars(real) if not n.startswith("_")])
        if hasattr(real, "__path__"):
            module.__path__ = []  # a package: its old submodule paths come back through the finder


class _OldPaths:
    def find_spec(self, fullname, path=None, target=None):
        new = new_name(fullname)
        if new is None:
            return None
        warnings.warn(
            f"{fullname} moved to {new} in adaptarm 0.2; the old path goes in the next release",
            DeprecationWarning,
            stacklevel=3,
        )
        import importlib.util

        return importlib.util.spec_from_loader(fullname, _Alias(new))


def install() -> None:
    """Put the finder for the old paths on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _OldPaths) for f in sys.meta_path):
        sys.meta_path.append(_OldPaths())
