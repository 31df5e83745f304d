"""Generate ``docs/api.md`` from the docstrings of the public modules (``adaptarm api-doc``)."""

from __future__ import annotations

import importlib
import inspect

MODULES = (
    "adaptarm.robots",
    "adaptarm.robots.robot",
    "adaptarm.robots.dh",
    "adaptarm.robots.urdf",
    "adaptarm.robots.builtin",
    "adaptarm.payload",
    "adaptarm.regressor",
    "adaptarm.trajectories",
    "adaptarm.controllers.base",
    "adaptarm.controllers.computed_torque",
    "adaptarm.controllers.pd_gravity",
    "adaptarm.controllers.egeland",
    "adaptarm.controllers.kim_shin",
    "adaptarm.controllers.baselines",
    "adaptarm.estimators.rpem",
    "adaptarm.estimators.rls",
    "adaptarm.identification.logs",
    "adaptarm.identification.preprocess",
    "adaptarm.identification.regression",
    "adaptarm.identification.methods",
    "adaptarm.identification.uncertainty",
    "adaptarm.identification.excitation",
    "adaptarm.identification.estimate",
    "adaptarm.simulation",
    "adaptarm.native",
    "adaptarm.results",
    "adaptarm.scenarios",
    "adaptarm.build",
    "adaptarm.compare",
    "adaptarm.sweep",
    "adaptarm.bench",
    "adaptarm.opcount",
    "adaptarm.reliability",
    "adaptarm.animate",
    "adaptarm.mujoco_export",
    "adaptarm.io",
    "adaptarm.errors",
)


def _summary(obj) -> str:
    doc = inspect.getdoc(obj) or ""
    return doc.split("\n\n")[0].replace("\n", " ").strip()


def _sig(obj) -> str:
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return "(...)"


def api_markdown() -> str:
    """The API reference: every public class, method and function with its signature and summary."""
    lines = [
        "# API reference",
        "",
        "Generated from the docstrings by `adaptarm api-doc`; a test keeps it in sync.",
        "",
    ]
    for modname in MODULES:
        mod = importlib.import_module(modname)
        lines += [f"## `{modname}`", "", _summary(mod), ""]
        for name, obj in sorted(vars(mod).items()):
            if name.startswith("_") or getattr(obj, "__module__", None) != modname:
                continue
            if inspect.isclass(obj):
                lines.append(f"### class `{name}{_sig(obj)}`")
                lines += ["", _summary(obj), ""]
                for mname, meth in sorted(vars(obj).items()):
                    if mname.startswith("_") or not (
                        inspect.isfunction(meth) or isinstance(meth, (classmethod, property))
                    ):
                        continue
                    target = meth.__func__ if isinstance(meth, classmethod) else meth
                    if isinstance(meth, property):
                        lines.append(f"- `{mname}` (property): {_summary(meth)}")
                    else:
                        lines.append(f"- `{mname}{_sig(target)}`: {_summary(target)}")
                lines.append("")
            elif inspect.isfunction(obj):
                lines += [f"### `{name}{_sig(obj)}`", "", _summary(obj), ""]
    return "\n".join(lines).rstrip() + "\n"
