"""The controller protocol and the small buffers it exchanges with the simulator.

Argument order is the same everywhere: ``(t, measurement, reference)``; joint vectors are 1-D
arrays of length n. A controller is a small object with explicit state:

* ``reset(t_s, measurement, sample_period_s)`` allocates its buffers and sets its state;
* ``step(t_s, measurement, reference) -> tau`` runs one sample and returns the torque (n,)
  that the simulator holds until the next sample (zero-order hold);
* ``signals`` maps names to arrays holding its current internal signals (adaptive gains,
  estimates, innovations). The simulator copies them every sample; the controller may
  overwrite them in place.

Estimating controllers also expose ``parameter_map`` (a :class:`~adaptarm.payload.ParameterMap`)
so that the simulator can log the true parameters beside ``signals["theta_hat"]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError


@dataclass
class Measurement:
    """What the controller sees at one sample.

    Attributes
    ----------
    q : ndarray, shape (n,)
        Measured joint positions [rad].
    qd : ndarray, shape (n,) or None
        Measured joint velocities [rad/s], or ``None`` when only positions are measured.
    """

    q: np.ndarray
    qd: np.ndarray | None = None


@dataclass
class ReferenceSample:
    """The reference at one sample: position, velocity, acceleration and command ``r``."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    r: np.ndarray


@runtime_checkable
class Controller(Protocol):
    """What the simulator needs from a controller."""

    name: str
    signals: dict[str, np.ndarray]

    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None: ...

    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray: ...


class VelocityFromPosition:
    """Velocity from sampled positions: backward difference through a first-order low-pass.

    Used by controllers that need ``qd`` when only positions are measured. The filter is
    ``v_k = a v_{k-1} + (1 - a) (q_k - q_{k-1}) / T`` with ``a = exp(-2 pi f_c T)``.

    Parameters
    ----------
    cutoff_hz : float
        Low-pass cut-off frequency.
    """

    def __init__(self, cutoff_hz: float = 50.0) -> None:
        if not cutoff_hz > 0:
            raise ConfigError("controller.velocity_filter_cutoff_hz", f"must be > 0, got {cutoff_hz}")
        self.cutoff_hz = float(cutoff_hz)

    def reset(self, q: np.ndarray, sample_period_s: float) -> None:
        self.T = sample_period_s
        self.alpha = float(np.exp(-2 * np.pi * self.cutoff_hz * sample_period_s))
        self.q_prev = np.array(q, dtype=float)
        self.v = np.zeros_like(self.q_prev)

    def update(self, q: np.ndarray) -> np.ndarray:
        a = self.alpha
        self.v *= a
        self.v += (1.0 - a) / self.T * (q - self.q_prev)
        self.q_prev[:] = q
        return self.v


def velocity_source(measurement: Measurement, estimator: VelocityFromPosition) -> np.ndarray:
    """Measured velocity if present, else the filtered difference of positions."""
    if measurement.qd is not None:
        return measurement.qd
    return estimator.update(measurement.q)


def gain_vector(
    field: str, value, n: int, *, strict: bool = True, max_value: float = float("inf")
) -> np.ndarray:
    """Gains as a length-n array: > 0 (``strict``) or >= 0, finite, at most ``max_value``; else a clear error."""
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(field, f"expected a number or {n} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, "contains a non-finite value")
    if strict and np.any(arr <= 0):
        raise ConfigError(
            field, f"must be > 0 (a non-positive gain makes the loop unstable), got {arr.tolist()}"
        )
    if not strict and np.any(arr < 0):
        raise ConfigError(field, f"must be >= 0, got {arr.tolist()}")
    if np.any(arr > max_value):
        raise ConfigError(field, f"must be <= {max_value:g}, got {arr.tolist()}")
    return arr


def positive_gains(field: str, value, n: int) -> np.ndarray:
    """Gains as a length-n array of positive numbers, or a clear error."""
    return gain_vector(field, value, n)
