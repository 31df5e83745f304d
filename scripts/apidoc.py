"""Dev script: generate ``docs/api.md`` from the docstrings of the public modules.

Usage: ``python scripts/apidoc.py docs/api.md`` (a test keeps the file in sync).
"""

from __future__ import annotations

import importlib
import inspect

MODULES = (
    "adaptarm",
    "adaptarm.model.robots",
    "adaptarm.model.robots.robot",
    "adaptarm.model.robots.dh",
    "adaptarm.model.robots.urdf",
    "adaptarm.model.robots.builtin",
    "adaptarm.model.payload",
    "adaptarm.model.regressor",
    "adaptarm.model.trajectories",
    "adaptarm.control.controllers.base",
    "adaptarm.control.controllers.computed_torque",
    "adaptarm.control.controllers.pd_gravity",
    "adaptarm.control.controllers.egeland",
    "adaptarm.control.controllers.kim_shin",
    "adaptarm.control.controllers.baselines",
    "adaptarm.control.estimators.rpem",
    "adaptarm.control.estimators.rls",
    "adaptarm.control.twin_state",
    "adaptarm.identification.logs",
    "adaptarm.identification.preprocess",
    "adaptarm.identification.regression",
    "adaptarm.identification.methods",
    "adaptarm.identification.uncertainty",
    "adaptarm.identification.excitation",
    "adaptarm.identification.estimate",
    "adaptarm.sim.measurement",
    "adaptarm.sim.plant",
    "adaptarm.sim.loop",
    "adaptarm.sim.native",
    "adaptarm.sim.results",
    "adaptarm.scenario.scenarios",
    "adaptarm.scenario.build",
    "adaptarm.studies.compare",
    "adaptarm.studies.sweep",
    "adaptarm.studies.bench",
    "adaptarm.studies.opcount",
    "adaptarm.tools.animate",
    "adaptarm.tools.mujoco_export",
    "adaptarm.output.io",
    "adaptarm.base.errors",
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
        "Generated from the docstrings by `python scripts/apidoc.py docs/api.md`; a test keeps it in sync.",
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


if __name__ == "__main__":
    import sys
    from pathlib import Path

    text = api_markdown()
    if len(sys.argv) > 1:
        Path(sys.argv[1]).write_text(text)
    else:
        sys.stdout.write(text)
