"""adaptarm: payload-adaptive control of robot manipulators.

The public API is this module: everything a script or notebook needs is one attribute away
from ``import adaptarm``. The names load lazily (``import adaptarm`` imports neither
Pinocchio nor SciPy until a name that needs them is used), so the CLI starts fast.

Examples
--------
>>> import adaptarm
>>> result = adaptarm.run(adaptarm.load_scenario("scenarios/egeland3.toml"))  # doctest: +SKIP
>>> result.metrics()["status"]  # doctest: +SKIP
'ok'

The layers below this facade, each importing only those before it (``make test`` checks it):
``base`` <- ``output`` <- ``model`` <- ``control`` <- ``sim`` <- ``scenario`` <-
{``identification``, ``studies``, ``tools``} <- ``cli``. See docs/architecture.md.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from adaptarm.base import compat as _compat
from adaptarm.base.version import __version__ as __version__

TYPE_CHECKING = False  # typing itself is not imported: the CLI starts with this module
if TYPE_CHECKING:  # pragma: no cover - for type checkers only
    from typing import Any

    from adaptarm.identification.estimate import Estimate, EstimateOptions
    from adaptarm.model.robots.robot import Robot
    from adaptarm.scenario.build import Setup
    from adaptarm.scenario.scenarios import Scenario
    from adaptarm.sim.results import SimResult

_compat.install()

# name -> module that defines it (loaded on first use)
_LAZY: dict[str, str] = {
    "Robot": "adaptarm.model.robots.robot",
    "Payload": "adaptarm.model.payload",
    "ParameterMap": "adaptarm.model.payload",
    "Step": "adaptarm.model.trajectories",
    "Quintic": "adaptarm.model.trajectories",
    "MeasurementModel": "adaptarm.sim.measurement",
    "PayloadEvent": "adaptarm.sim.measurement",
    "simulate": "adaptarm.sim.loop",
    "SimResult": "adaptarm.sim.results",
    "ComputedTorque": "adaptarm.control.controllers.computed_torque",
    "EgelandAdaptiveCT": "adaptarm.control.controllers.egeland",
    "KimShinAMFC": "adaptarm.control.controllers.kim_shin",
    "RPEMEstimator": "adaptarm.control.estimators.rpem",
    "RLSEstimator": "adaptarm.control.estimators.rls",
    "GradientEstimator": "adaptarm.control.estimators.gradient",
    "Scenario": "adaptarm.scenario.scenarios",
    "register_controller": "adaptarm.scenario.registry",
    "EstimateOptions": "adaptarm.identification.estimate",
    "AdaptarmError": "adaptarm.base.errors",
    "ConfigError": "adaptarm.base.errors",
}

_MODULES: dict[str, str] = {"robots": "adaptarm.model.robots"}

__all__ = sorted([*_LAZY, *_MODULES, "__version__", "build", "estimate", "load_scenario", "run"])


def __getattr__(name: str) -> Any:
    if name in _MODULES:
        value = importlib.import_module(_MODULES[name])
    elif name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    else:
        raise AttributeError(f"module 'adaptarm' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        A TOML scenario (see docs/scenarios.md for every key).
    overrides : dict, optional
        Dotted keys to replace, as ``adaptarm run --set`` takes them, e.g.
        ``{"payload.mass_kg": 2.0}``.

    Returns
    -------
    Scenario
        The typed, frozen scenario.

    Raises
    ------
    ConfigError
        One line naming the file, the key and the problem.
    """
    from adaptarm.scenario import scenarios

    return scenarios.load(path, overrides)


def build(scenario: Scenario) -> Setup:
    """Build the plant, controller, reference and measurement model a scenario describes.

    Parameters
    ----------
    scenario : Scenario
        From :func:`load_scenario`.

    Returns
    -------
    Setup
        The built objects; ``setup.run()`` simulates them.
    """
    from adaptarm.scenario import build as _build

    return _build.build(scenario)


def run(scenario: Scenario | str | Path) -> SimResult:
    """Build and simulate a scenario (``simulation.backend`` picks the loop, ``auto`` by default).

    Parameters
    ----------
    scenario : Scenario, str or Path
        A scenario, or the path of a scenario file.

    Returns
    -------
    SimResult
        Time series, signals, ``metrics()`` and ``plot()``.
    """
    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(scenario)
    return build(scenario).run()


def estimate(log_path: str | Path, robot: Robot | str, options: EstimateOptions | None = None) -> Estimate:
    """Estimate the payload carried in a joint log (least squares with calibrated error bars).

    Parameters
    ----------
    log_path : str or Path
        A CSV log (see docs/logs.md).
    robot : Robot or str
        The arm: a :class:`Robot`, a built-in name, a URDF or a robot TOML file.
    options : EstimateOptions, optional
        Method, parameter set, filtering; the defaults of ``adaptarm estimate``.

    Returns
    -------
    Estimate
        The estimate, its covariance and the verdicts.
    """
    from adaptarm.identification import estimate as _estimate

    if isinstance(robot, str):
        robot = _estimate.load_robot(robot)
    return _estimate.estimate(log_path, robot, options)
