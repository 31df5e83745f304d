"""The checks at the entry of :func:`adaptarm.sim.loop.simulate`: every argument, before any work.

A wrong *type* (a string for the plant, a list for the generator) is a :class:`TypeError`
naming the argument; a wrong *value* (NaN, infinity, a wrong length, a controller built for
another number of joints) is a :class:`~adaptarm.base.errors.ConfigError`, which is a
:class:`ValueError`, naming the argument. Neither ever reaches the loop, where it would
become a broadcast error, an ``AttributeError`` or a silently disabled check.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots import Robot
from adaptarm.sim.measurement import MeasurementModel, PayloadEvent

__all__ = ["check_simulate_arguments", "check_vector", "positive_number"]


def positive_number(name: str, v: Any, *, allow_zero: bool = False) -> float:
    """``v`` as a finite float > 0 (or >= 0); TypeError for a non-number, ValueError otherwise."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}: expected a number, got {type(v).__name__}")
    f = float(v)
    if not math.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        raise ConfigError(name, f"must be a finite number {'>=' if allow_zero else '>'} 0, got {f:.6g}")
    return f


def check_vector(name: str, v: Any, n: int) -> np.ndarray | None:
    """``None``, or ``v`` as a finite float vector of length ``n``."""
    if v is None:
        return None
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected {n} numbers, got {type(v).__name__}") from None
    if arr.shape != (n,):
        raise ConfigError(name, f"expected {n} values (one per joint of the plant), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(name, f"must be finite, got {arr.tolist()}")
    return arr


def _check_controller(plant: Robot, controller: Any) -> None:
    for method in ("reset", "step"):
        if not callable(getattr(controller, method, None)):
            raise TypeError(
                f"controller: expected a Controller (reset and step), got {type(controller).__name__}"
            )
    model = getattr(controller, "robot", None)
    if isinstance(model, Robot) and model.n != plant.n:
        raise ConfigError(
            "controller",
            f"built for {model.name} ({model.n} joints), but the plant {plant.name} has {plant.n}",
        )


def check_simulate_arguments(
    plant: Any,
    controller: Any,
    reference: Any,
    *,
    duration_s: Any,
    sample_period_s: Any,
    plant_step_s: Any,
    measurement: Any,
    q0_rad: Any,
    qd0_rad_s: Any,
    events: Any,
    rng: Any,
    pre_roll_s: Any,
    max_speed_rad_s: Any,
    keep_controller_state: Any = True,
) -> None:
    """Refuse any argument of ``simulate`` that is of the wrong type or value (see the module notes)."""
    if not isinstance(keep_controller_state, bool):
        raise TypeError(f"keep_controller_state: expected a bool, got {type(keep_controller_state).__name__}")
    if not isinstance(plant, Robot):
        raise TypeError(f"plant: expected an adaptarm Robot, got {type(plant).__name__}")
    _check_controller(plant, controller)
    if not callable(getattr(reference, "sample_many", None)):
        raise TypeError(f"reference: expected a Reference (sample_many), got {type(reference).__name__}")
    positive_number("duration_s", duration_s)
    positive_number("sample_period_s", sample_period_s)
    if plant_step_s is not None:
        positive_number("plant_step_s", plant_step_s)
    positive_number("pre_roll_s", pre_roll_s, allow_zero=True)
    positive_number("max_speed_rad_s", max_speed_rad_s)
    if measurement is not None and not isinstance(measurement, MeasurementModel):
        raise TypeError(f"measurement: expected a MeasurementModel, got {type(measurement).__name__}")
    check_vector("q0_rad", q0_rad, plant.n)
    check_vector("qd0_rad_s", qd0_rad_s, plant.n)
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if not isinstance(events, Sequence) or not all(isinstance(e, PayloadEvent) for e in events):
        raise TypeError("events: expected a sequence of PayloadEvent")
