"""What the controller sees of the plant: the measurement model, and payload events it is not told of."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.model.payload import Payload

__all__ = ["MEASUREMENT_MODES", "MeasurementModel", "PayloadEvent"]

MEASUREMENT_MODES = ("position", "position_velocity")


@dataclass(frozen=True)
class MeasurementModel:
    """How the controller sees the plant.

    Parameters
    ----------
    mode : {"position", "position_velocity"}
    position_noise_std_rad, velocity_noise_std_rad_s : float
        Standard deviations of additive Gaussian noise.
    position_resolution_rad : float
        Encoder quantisation step (0 for none).
    """

    mode: str = "position_velocity"
    position_noise_std_rad: float = 0.0
    velocity_noise_std_rad_s: float = 0.0
    position_resolution_rad: float = 0.0

    def __post_init__(self):
        if self.mode not in MEASUREMENT_MODES:
            raise ConfigError("measurement.mode", f"must be one of {MEASUREMENT_MODES}, got {self.mode!r}")
        for key in (
            "position_noise_std_rad",
            "velocity_noise_std_rad_s",
            "position_resolution_rad",
        ):
            v = getattr(self, key)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"measurement.{key}", f"must be a finite number >= 0, got {v}")

    @property
    def has_velocity(self) -> bool:
        return self.mode == "position_velocity"


@dataclass(frozen=True)
class PayloadEvent:
    """At ``t_s`` the plant's payload becomes ``payload`` (``None`` drops it)."""

    t_s: float
    payload: Payload | None
