"""Egeland's (1987) predictor of the decoupled double integrator and its parameter sensitivities.

Under computed torque on the estimate ``theta_hat`` the closed loop is, eq. (7b),

    qdd = u + M(theta)^-1 [n(theta) - n_hat + (M_hat - M(theta)) u],

which is the double integrator ``qdd = u`` when ``theta = theta_hat``. The predictor steps
that double integrator (Euler, eq. 14) from the corrected state, and the sensitivity
matrices ``Z1 = d xbar1 / d theta`` and ``Z2 = d xbar2 / d theta`` follow by differentiating
the bracket at ``theta = theta_hat`` with the input ``u`` held fixed. With
``Y_theta = d RNEA(q, qd, u; theta) / d theta``, ``d n / d theta - (d M / d theta) u =
-Y_theta``, so the bracket contributes ``-T M_hat^-1 Y_theta`` to ``Z2``.

Position measured only (eqs. 14-20)::

    eps(k)     = y(k) - xbar1(k)                                    (15)-(16)
    Psi(k)     = Z1(k)^T                                            (20)
    xhat       = xbar + [K1; K2] eps                                (17)
    Z1(k+1)    = (I - K1 - T K2) Z1(k) + T Z2(k)                    (19a)
    Z2(k+1)    = -K2 Z1(k) + Z2(k) - T M_hat^-1 Y_theta              (19b)
    xbar1(k+1) = xhat1 + T xhat2,  xbar2(k+1) = xhat2 + T u         (14)

Position and velocity measured (eqs. 21-24): ``xhat = y``, ``Z1 = 0`` and

    eps(k)     = y2(k) - xbar2(k),  Psi(k) = Z2(k)^T                (22), (24)
    Z2(k+1)    = -T M_hat^-1 Y_theta                                (23b, sign corrected)

The printed (23b) lacks the minus sign; with it missing the estimate runs away
(``tests/test_egeland.py``). ``prediction="exact"`` adds the ``T^2/2 u`` term of the exact
double-integrator discretisation to ``xbar1`` and ``Z1`` (an option beyond the paper).

The predictor feeds any :class:`~adaptarm.control.estimators.base.ParameterEstimator` through
``update(eps, Psi)``; it owns no estimate and no model, so the same predictor runs with RPEM
or RLS, and under any law that supplies ``u`` and ``M_hat^-1 Y_theta``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.control.twin_state import TwinState

if TYPE_CHECKING:  # the controllers package imports this module
    from adaptarm.control.controllers.base import Measurement

__all__ = ["MODES", "PREDICTIONS", "SensitivityPredictor"]

MODES = ("position", "position_velocity")
PREDICTIONS = ("euler", "exact")


class SensitivityPredictor(TwinState):
    """The state predictor (14), (17), (21) and the sensitivity equations (19), (23) of Egeland (1987).

    Parameters
    ----------
    n, p : int
        Joints and unknown parameters.
    mode : {"position", "position_velocity"}
        Eqs. (14)-(20) or (21)-(24).
    K1 : (n,)
        Position-estimator gain (eq. 17a).
    K2_times_T : (n,)
        ``K2 T`` (eq. 17b).
    prediction : {"euler", "exact"}
        The paper's Euler step or the exact zero-order-hold one.

    Attributes
    ----------
    xbar1, xbar2 : (n,)
        Predicted position and velocity for the coming sample.
    xhat1, xhat2 : (n,)
        Corrected state of the current sample (17) or the measurement (21).
    Z1, Z2 : (n, p)
        Sensitivities ``d xbar1 / d theta``, ``d xbar2 / d theta``.
    eps : (m,)
        The last prediction error.
    """

    # The state a native run loads back (TwinState): predictions, corrections, sensitivities.
    NATIVE_STATE = ("xbar1", "xbar2", "xhat1", "xhat2", "Z1", "Z2", "_z1_old", "eps")

    def __init__(
        self, n: int, p: int, *, mode: str, K1: np.ndarray, K2_times_T: np.ndarray, prediction: str = "euler"
    ) -> None:
        if mode not in MODES:
            raise ConfigError("controller.mode", f"must be one of {MODES}, got {mode!r}")
        if prediction not in PREDICTIONS:
            raise ConfigError("controller.prediction", f"must be 'euler' or 'exact', got {prediction!r}")
        self.n, self.p, self.mode, self.prediction = n, p, mode, prediction
        self.K1 = np.broadcast_to(np.asarray(K1, float), (n,)).copy()
        self.K2T = np.broadcast_to(np.asarray(K2_times_T, float), (n,)).copy()
        if np.any(np.abs(1.0 - self.K1 - self.K2T) >= 1.0):
            raise ConfigError("controller.K1", "the position estimator is unstable: need |1 - K1 - K2 T| < 1")

    def reset(self, q0: np.ndarray, qd0: np.ndarray, sample_period_s: float) -> None:
        """Predictions start at the first measurement; sensitivities at zero."""
        n, p = self.n, self.p
        self.T = T = float(sample_period_s)
        self.K2 = self.K2T / T
        self._a1 = 1.0 - self.K1 - self.K2T  # (I - K1 - T K2) in (19a)
        self.xbar1, self.xbar2 = np.array(q0, float), np.array(qd0, float)
        self.xhat1, self.xhat2 = self.xbar1.copy(), self.xbar2.copy()
        self.Z1, self.Z2 = np.zeros((n, p)), np.zeros((n, p))
        self._z1_old = np.zeros((n, p))
        self.eps = np.zeros(n)

    def error(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """The prediction error and its regressor: ``(eps, Psi)``, eqs. (16), (20) or (22), (24)."""
        if self.mode == "position":
            np.subtract(measurement.q, self.xbar1, out=self.eps)  # (16)
            return self.eps, self.Z1.T  # (20)
        np.subtract(measurement.qd, self.xbar2, out=self.eps)  # eps_2 only: eps_1 is insensitive (22)
        return self.eps, self.Z2.T  # (24)

    def correct(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """The state the control law uses: (17) from the last :meth:`error`, or the measurement (21)."""
        if self.mode == "position":
            np.multiply(self.K1, self.eps, out=self.xhat1)
            self.xhat1 += self.xbar1  # (17a)
            np.multiply(self.K2, self.eps, out=self.xhat2)
            self.xhat2 += self.xbar2  # (17b)
        else:
            self.xhat1[:] = measurement.q  # (21a)
            self.xhat2[:] = measurement.qd  # (21b)
        return self.xhat1, self.xhat2

    def propagate(self, u: np.ndarray, minv_y_theta: np.ndarray) -> None:
        """Predict the next sample under the input ``u``; ``minv_y_theta = M_hat^-1 Y_theta`` (n, p)."""
        T, A = self.T, minv_y_theta
        x1, x2 = self.xhat1, self.xhat2
        if self.mode == "position":
            np.copyto(self._z1_old, self.Z1)
            self.Z1 *= self._a1[:, None]  # (19a): Z1 <- (I - K1 - T K2) Z1 + T Z2
            self.Z1 += T * self.Z2
            self.Z2 -= self.K2[:, None] * self._z1_old  # (19b): Z2 <- Z2 - K2 Z1_old - T M^-1 Y_theta
            self.Z2 -= T * A
            if self.prediction == "exact":
                self.Z1 -= 0.5 * T * T * A
            np.multiply(x2, T, out=self.xbar1)  # (14a)
            self.xbar1 += x1
            if self.prediction == "exact":
                self.xbar1 += 0.5 * T * T * u
        else:
            np.multiply(A, -T, out=self.Z2)  # (23b) with the minus sign restored
        np.multiply(u, T, out=self.xbar2)  # (14b)
        self.xbar2 += x2
