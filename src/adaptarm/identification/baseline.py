"""Baseline differencing: a loaded run minus an unloaded run of the same trajectory.

The two runs follow the same trajectory, each on its own clock. :func:`align` finds the one
constant time offset ``delta`` that maximises the cross-correlation of the joint positions
(``scipy.signal.correlate`` over all joints, each normalised by its standard deviation, then
refined to a sub-sample offset), resamples the unloaded run at the loaded
run's samples ``t + delta`` and measures the rms difference of the positions. Runs whose
motions differ by more than a tolerance are refused: the difference would then hold the arm's
dynamics along two different motions.

The regression is then (:func:`difference_regression`)

    tau_loaded(t) - [tau_unloaded(t + delta) + tau_model(x_loaded(t)) - tau_model(x_unloaded(t + delta))]
        = Y10(q, qd, qdd) pi + o + e,

with the motion ``x = (q, qd, qdd)`` of the loaded run: the arm's own inverse dynamics,
friction and rotor inertia are the same in both runs and cancel, whatever the robot model says
about them. The bracket's model terms move the unloaded torque onto the loaded motion (a
controller that does not know the load tracks it slightly worse): the model enters only
through this small difference, so its errors enter to second order. The kinematics in ``Y10``
come from the model.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.interpolate import make_interp_spline
from scipy.optimize import minimize_scalar

from adaptarm.base.errors import ConfigError
from adaptarm.identification.preprocess import Prepared
from adaptarm.identification.regression import Regression, filtered_regression, nominal_and_regressor
from adaptarm.model.robots import Robot

__all__ = ["align", "Alignment", "Baseline", "DEFAULT_TOLERANCE_RAD", "difference_regression"]

DEFAULT_TOLERANCE_RAD = 0.05  # rms position difference of two runs of one trajectory


@dataclass(frozen=True)
class Baseline:
    """An unloaded run to subtract (``--baseline``) and the motion tolerance."""

    log: str
    tolerance_rad: float = DEFAULT_TOLERANCE_RAD

    def __post_init__(self):
        if not (np.isfinite(self.tolerance_rad) and self.tolerance_rad > 0):
            raise ConfigError("--baseline-tolerance-rad", f"must be > 0, got {self.tolerance_rad}")


@dataclass
class Alignment:
    """What :func:`align` found: ``time_offset_s`` is the unloaded run's clock minus the loaded run's
    at the same point of the trajectory."""

    time_offset_s: float
    rms_difference_rad: float
    keep: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray

    def record(self, log: str, tolerance_rad: float) -> dict:
        return {
            "log": log,
            "time_offset_s": self.time_offset_s,
            "rms_motion_difference_rad": self.rms_difference_rad,
            "tolerance_rad": tolerance_rad,
            "samples_overlapping": int(self.keep.sum()),
            "alignment": "one constant offset, cross-correlation of the joint positions (scipy.signal.correlate)",
        }


def _offset(t_l: np.ndarray, q_l: np.ndarray, t_b: np.ndarray, q_b: np.ndarray) -> float:
    """``delta`` such that ``q_b(t + delta) ~ q_l(t)``, both resampled on the loaded run's period.

    Coarse: the peak of the cross-correlation divided by the number of overlapping samples
    (the unbiased estimate: the raw one favours lags of larger overlap); fine: the offset
    within two samples of it that minimises the rms position difference
    (``scipy.optimize.minimize_scalar``).
    """
    T = float(t_l[1] - t_l[0])
    grid = np.arange(t_b[0], t_b[-1] + 1e-12, T)
    spline = make_interp_spline(t_b, q_b, k=3, axis=0)
    qb = spline(grid)
    scale = np.maximum(q_l.std(axis=0), 1e-9)
    a = (q_l - q_l.mean(axis=0)) / scale
    b = (qb - qb.mean(axis=0)) / scale
    c = sum(signal.correlate(b[:, j], a[:, j], mode="full", method="fft") for j in range(a.shape[1]))
    lags = signal.correlation_lags(len(b), len(a), mode="full")
    overlap = np.minimum(len(b), lags + len(a)) - np.maximum(0, lags)
    c = np.where(overlap >= 0.5 * min(len(a), len(b)), c / np.maximum(overlap, 1), -np.inf)
    d0 = float(grid[0] - t_l[0] + lags[int(np.argmax(c))] * T)

    def rms(d):
        tq = t_l + d
        k = (tq >= t_b[0]) & (tq <= t_b[-1])
        return float(np.mean(((spline(tq[k]) - q_l[k]) / scale) ** 2)) if k.sum() > 10 else np.inf

    return float(minimize_scalar(rms, bounds=(d0 - 2 * T, d0 + 2 * T), method="bounded").x)


def align(loaded: Prepared, base: Prepared, tolerance_rad: float, source: str) -> Alignment:
    """Align ``base`` to ``loaded`` by one time offset; refuse motions that differ (module notes)."""
    delta = _offset(loaded.t, loaded.q, base.t, base.q)
    t_query = loaded.t + delta
    keep = (t_query >= base.t[0]) & (t_query <= base.t[-1])
    if keep.sum() < 0.5 * len(loaded.t):
        raise ConfigError(
            "--baseline",
            f"after aligning by {delta:+.4g} s the runs overlap for {keep.sum()} of {len(loaded.t)} samples: "
            "the baseline must cover the loaded run's motion",
            source,
        )
    q, qd, qdd = (
        make_interp_spline(base.t, x, k=3, axis=0)(t_query[keep]) for x in (base.q, base.qd, base.qdd)
    )
    tau = make_interp_spline(base.t, base.tau, k=1, axis=0)(t_query[keep])
    rms = float(np.sqrt(np.mean((q - loaded.q[keep]) ** 2)))
    if not rms <= tolerance_rad:
        raise ConfigError(
            "--baseline",
            f"the motions differ by {rms:.3g} rad rms after aligning by {delta:+.4g} s (tolerance "
            f"{tolerance_rad:g} rad, --baseline-tolerance-rad): record the unloaded run on the same trajectory",
            source,
        )
    return Alignment(delta + base.start_stamp_s - loaded.start_stamp_s, rms, keep, q, qd, qdd, tau)


def difference_regression(loaded: Prepared, al: Alignment, robot: Robot) -> tuple[Prepared, Regression]:
    """Regression of ``tau_loaded - tau_unloaded`` on ``Y10`` of the loaded motion (module notes)."""
    k = al.keep
    prep = dataclasses.replace(
        loaded, t=loaded.t[k], q=loaded.q[k], qd=loaded.qd[k], qdd=loaded.qdd[k], tau=loaded.tau[k]
    )
    if len(prep.t) < 2 * prep.filter.edge + 10:
        raise ConfigError("--baseline", "the overlap of the two runs is too short for the filter")
    tau_l, Y = nominal_and_regressor(robot, prep.q, prep.qd, prep.qdd)
    tau_b, _ = nominal_and_regressor(robot, al.q, al.qd, al.qdd)
    expected = al.tau + (tau_l - tau_b)  # the unloaded arm along the loaded motion, to first order
    reg = filtered_regression(prep, expected, Y)
    return prep, reg
