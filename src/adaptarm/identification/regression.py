"""The residual torque of a log and its payload regressor.

Nominal torque = the model's inverse dynamics with its friction, no payload:
``tau_nom = RNEA(q, qd, qdd) + armature * qdd - f(qd)`` (``f`` is
:meth:`~adaptarm.model.robots.Robot.friction_torque`, the torque friction exerts on the joints).
The payload enters linearly (``docs/egeland1987.md``; :class:`~adaptarm.model.regressor.PayloadRegressor`):

    tau_meas - tau_nom = Y10(q, qd, qdd) pi + o + e

with ``pi`` the payload's ten dynamic parameters in the tool frame, ``o`` a constant sensor
offset per joint and ``e`` what is left. Residual and regressor then go through the same
zero-phase filter (:class:`~adaptarm.identification.preprocess.ZeroPhaseFilter`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptarm.identification.preprocess import Prepared
from adaptarm.model.payload import ParameterMap
from adaptarm.model.regressor import PayloadRegressor
from adaptarm.model.robots import Robot
from adaptarm.model.robots.friction import DEFAULT_COULOMB_SMOOTHING_RAD_S as COULOMB_SMOOTHING_RAD_S

__all__ = ["build_regression", "filtered_regression", "nominal_and_regressor", "Regression"]


@dataclass
class Regression:
    """Filtered, trimmed and decimated residual torque and full payload regressor.

    Attributes
    ----------
    t : ndarray (M,)
        Times of the kept samples [s].
    residual : ndarray (M, n)
        ``tau_meas - tau_nom`` after filtering [N m].
    Y10 : ndarray (M, n, 10)
        ``d tau / d pi`` for the tool-frame payload parameters, filtered identically.
    nominal_torque : ndarray (M, n)
        ``tau_nom`` (unfiltered, at the kept samples), for plausibility checks and plots.
    measured_torque : ndarray (M, n)
        ``tau_meas`` (unfiltered, at the kept samples).
    sample_period_s : float
        Period of the kept samples.
    friction_columns : ndarray (M, n, 2)
        ``qd_j`` and ``tanh(qd_j / 1e-3)`` filtered identically: the regressor of per-joint
        corrections to the model's viscous and Coulomb friction.
    """

    t: np.ndarray
    residual: np.ndarray
    Y10: np.ndarray
    nominal_torque: np.ndarray
    measured_torque: np.ndarray
    sample_period_s: float
    friction_columns: np.ndarray


def nominal_and_regressor(robot: Robot, q, qd, qdd) -> tuple[np.ndarray, np.ndarray]:
    """``tau_nom`` (N, n) and ``Y10`` (N, n, 10) along a trajectory (one Pinocchio call per sample)."""
    reg = PayloadRegressor(robot, ParameterMap.for_kind("full"))
    N, n = q.shape
    tau = np.empty((N, n))
    Y = np.empty((N, n, 10))
    for k in range(N):
        tau[k], Y[k] = reg.torque_and_regressor(q[k], qd[k], qdd[k])
    tau -= robot.friction_torque(qd) if robot.friction else 0.0
    return tau, Y


def build_regression(prep: Prepared, robot: Robot) -> Regression:
    """Residual torque and payload regressor of a prepared log, filtered identically."""
    tau_nom, Y = nominal_and_regressor(robot, prep.q, prep.qd, prep.qdd)
    return filtered_regression(prep, tau_nom, Y)


def filtered_regression(prep: Prepared, tau_nom: np.ndarray, Y: np.ndarray) -> Regression:
    """``prep.tau - tau_nom`` and ``Y`` through the prepared filter (the expected torque ``tau_nom``
    may be the model's or, with a baseline, the unloaded run's)."""
    f = prep.filter
    return Regression(
        t=f.trim(prep.t),
        residual=f.apply(prep.tau - tau_nom),
        Y10=f.apply(Y),
        nominal_torque=f.trim(tau_nom),
        measured_torque=f.trim(prep.tau),
        sample_period_s=prep.sample_period_s * f.decimate,
        friction_columns=f.apply(np.stack([prep.qd, np.tanh(prep.qd / COULOMB_SMOOTHING_RAD_S)], axis=2)),
    )
