"""The one validator of timing keys: sample counts and memory are bounded before anything is allocated.

A run is ``n_pre`` unlogged pre-roll samples and ``n_log`` logged samples at ``t = 0, T, ...,
duration_s``, each integrated by ``steps_per_sample`` RK4 steps of ``plant_step_s``. Every size
is computed in floating point first, so ``sample_period_s = 1e-12`` or ``pre_roll_s = 1e300``
is refused with a one-line error naming the key instead of an attempt to allocate
hundreds of GiB (or an ``OverflowError`` in ``int()``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from adaptarm.base.errors import ConfigError

__all__ = [
    "check_time_key",
    "MAX_LOG_BYTES",
    "MAX_PLANT_STEPS",
    "MAX_SAMPLES",
    "MAX_TIME_S",
    "MIN_STEP_S",
    "plan",
    "TimingPlan",
]

MAX_SAMPLES = 5_000_000  # logged plus pre-roll samples of one run
MAX_PLANT_STEPS = 100_000_000  # RK4 steps of one run
MAX_LOG_BYTES = 2 * 1024**3  # the logged arrays of one run
MAX_TIME_S = 1e7  # any time key (about 116 days)
MIN_STEP_S = 1e-9  # sample period and RK4 step: 1 GHz, far beyond any controller
_FLOATS_PER_JOINT_AND_SAMPLE = 16  # q, qd, tau, 4 reference arrays, and room for controller signals


@dataclass(frozen=True)
class TimingPlan:
    """The validated sizes of one run.

    Attributes
    ----------
    sample_period_s, plant_step_s : float
        Controller period ``T`` and RK4 step ``h = T / steps_per_sample``.
    steps_per_sample : int
    n_pre, n_log : int
        Pre-roll and logged sample counts; the last logged sample is at or before ``duration_s``.
    """

    sample_period_s: float
    plant_step_s: float
    steps_per_sample: int
    n_pre: int
    n_log: int


def _positive(field: str, v: float) -> float:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ConfigError(field, f"must be a finite number > 0, got {v}")
    if v > MAX_TIME_S:
        raise ConfigError(field, f"must be at most {MAX_TIME_S:g} s, got {v:g}")
    return float(v)


def plan(
    *,
    duration_s: float,
    sample_period_s: float,
    plant_step_s: float | None = None,
    pre_roll_s: float = 0.0,
    n_joints: int = 6,
    event_times_s: Iterable[tuple[str, float]] = (),
) -> TimingPlan:
    """Validate the timing of one run and return its sizes.

    Parameters
    ----------
    duration_s, sample_period_s, plant_step_s, pre_roll_s : float
        As in :func:`adaptarm.sim.loop.simulate`. ``plant_step_s`` must divide ``T``.
    n_joints : int
        Scales the memory estimate.
    event_times_s : iterable of (field, time)
        Times of payload events, each named by its scenario key; they must fall in
        ``[0, duration_s]``.

    Raises
    ------
    ConfigError
        Naming the first offending key.
    """
    T = _positive("simulation.sample_period_s", sample_period_s)
    h = T if plant_step_s is None else _positive("simulation.plant_step_s", plant_step_s)
    duration = _positive("simulation.duration_s", duration_s)
    for field, step in (("simulation.sample_period_s", T), ("simulation.plant_step_s", h)):
        if step < MIN_STEP_S:  # 5e-324 s: every count below overflows before it is compared
            raise ConfigError(field, f"must be at least {MIN_STEP_S:g} s, got {step:.6g} s")
    if not (isinstance(pre_roll_s, (int, float)) and math.isfinite(pre_roll_s) and pre_roll_s >= 0):
        raise ConfigError("simulation.pre_roll_s", f"must be a finite number >= 0, got {pre_roll_s}")
    if pre_roll_s > MAX_TIME_S:
        raise ConfigError("simulation.pre_roll_s", f"must be at most {MAX_TIME_S:g} s, got {pre_roll_s:g}")
    if duration < T * (1 - 1e-9):
        raise ConfigError(
            "simulation.duration_s", f"{duration:g} s is shorter than one sample period ({T:g} s)"
        )
    ratio = T / h
    sub = round(ratio)
    if sub < 1 or abs(ratio - sub) > 1e-9 * max(1.0, ratio):
        raise ConfigError(
            "simulation.plant_step_s", f"{h:g} s does not divide the sample period {T:g} s exactly"
        )
    n_log_f = math.floor(duration / T + 1e-9) + 1.0
    n_pre_f = float(round(pre_roll_s / T))
    total = n_log_f + n_pre_f
    if total > MAX_SAMPLES:
        key = "simulation.pre_roll_s" if n_pre_f > n_log_f else "simulation.duration_s"
        raise ConfigError(
            key,
            f"{total:.3g} samples at T = {T:g} s; at most {MAX_SAMPLES:.0e} are allowed per run "
            "(lengthen simulation.sample_period_s or shorten the run)",
        )
    if total * sub > MAX_PLANT_STEPS:
        raise ConfigError(
            "simulation.plant_step_s",
            f"{total * sub:.3g} RK4 steps; at most {MAX_PLANT_STEPS:.0e} are allowed per run (lengthen the step)",
        )
    bytes_needed = 8.0 * total * _FLOATS_PER_JOINT_AND_SAMPLE * max(1, n_joints)
    if bytes_needed > MAX_LOG_BYTES:
        raise ConfigError(
            "simulation.duration_s",
            f"the logs would need about {bytes_needed / 1024**3:.1f} GiB; at most "
            f"{MAX_LOG_BYTES / 1024**3:.0f} GiB are allowed per run",
        )
    for field, t in event_times_s:
        if not (isinstance(t, (int, float)) and math.isfinite(t) and 0 <= t <= duration * (1 + 1e-12)):
            raise ConfigError(
                field, f"{t:g} s is outside the run [0, {duration:g}] s (simulation.duration_s)"
            )
    return TimingPlan(T, T / sub, sub, int(n_pre_f), int(n_log_f))


def check_time_key(field: str, t: float, *, positive: bool = False) -> float:
    """A time key of a reference or payload: finite, >= 0 (or > 0) and at most :data:`MAX_TIME_S`."""
    if not (isinstance(t, (int, float)) and math.isfinite(t)) or t < 0 or (positive and t <= 0):
        raise ConfigError(field, f"must be a finite number {'>' if positive else '>='} 0, got {t}")
    if t > MAX_TIME_S:
        raise ConfigError(field, f"must be at most {MAX_TIME_S:g} s, got {t:g}")
    return float(t)
