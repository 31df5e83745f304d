"""Recursive least squares with exponential forgetting, with its state kept explicit.

For a vector measurement ``y(k) = Phi(k) theta + e(k)`` (``Phi`` of shape m x p, ``e`` with
covariance ``W``) and forgetting factor ``0 < lambda <= 1``, one update is
(Ljung & Soederstroem 1983, eqs. 2.18 and 2.116; Astroem & Wittenmark, *Adaptive Control*,
eqs. 2.21):

    eps(k)   = y(k) - Phi(k) theta(k-1)                                  prediction error
    K(k)     = P(k-1) Phi^T [lambda W + Phi P(k-1) Phi^T]^-1              gain
    theta(k) = theta(k-1) + K(k) eps(k)
    P(k)     = [P(k-1) - K(k) Phi P(k-1)] / lambda

With ``lambda = 1`` and ``P(0) -> inf`` the estimate equals the batch weighted least-squares
solution; ``P`` is then its covariance *if the residuals are white* (they rarely are in a
real log: see :mod:`adaptarm.identification.uncertainty`).
"""

from __future__ import annotations

import numpy as np

from adaptarm.base.errors import ConfigError, check_array
from adaptarm.control.estimators.base import CovarianceEstimator
from adaptarm.control.estimators.rpem import spd

__all__ = ["RLSEstimator"]


class RLSEstimator(CovarianceEstimator):
    """Recursive least squares with forgetting.

    Parameters
    ----------
    theta0 : array_like (p,)
        Initial estimate.
    P0 : scalar, (p,) or (p, p)
        Initial covariance, positive definite.
    W : scalar, (m,) or (m, m)
        Measurement noise covariance (fixes the relative weight of the m outputs).
    forgetting : float
        ``lambda`` in (0, 1]; the memory is about ``1 / (1 - lambda)`` updates.

    Attributes
    ----------
    theta, P : ndarray
        Estimate and covariance after the last update.
    K : ndarray (p, m)
        Last gain.
    innovation : ndarray (m,)
        Last prediction error.
    updates : int
        Number of updates since :meth:`reset`.
    """

    def __init__(self, theta0, P0, W, *, forgetting: float = 1.0) -> None:
        self.theta0 = check_array("rls.theta0", theta0, (None,))
        self.p = len(self.theta0)
        self.P0 = spd("rls.P0", P0, self.p)
        w = np.array(W, dtype=float)
        if w.ndim == 0:
            if not (np.isfinite(w) and w > 0):
                raise ConfigError("rls.W", f"must be > 0, got {float(w)}")
            self._w_scalar: float | None = float(w)
            self.W = None
        else:
            self._w_scalar = None
            self.W = spd("rls.W", W, w.shape[0])
        if not (np.isfinite(forgetting) and 0.0 < forgetting <= 1.0):
            raise ConfigError("rls.forgetting", f"must be in (0, 1], got {forgetting}")
        self.forgetting = float(forgetting)
        self.reset()

    def reset(self, m: int | None = None) -> None:
        """Back to ``theta0, P0``; ``m`` fixes the measurement size if ``W`` was a scalar."""
        self.theta = self.theta0.copy()
        self.P = self.P0.copy()
        if self._w_scalar is not None:
            self.W = self._w_scalar * np.eye(m or 1)
        elif m is not None and self.W.shape[0] != m:
            raise ConfigError("rls.W", f"has size {self.W.shape[0]}, the measurement {m}")
        m = self.W.shape[0]
        self.K = np.zeros((self.p, m))
        self.innovation = np.zeros(m)

    def native_args(self, m: int) -> dict:
        """The C++ twin's configuration (``RLSConfig`` of ``cpp/include/adaptarm/core.hpp``): the
        state after ``reset(m)``."""
        self.reset(m)
        return {"theta0": self.theta0, "P0": self.P0, "W": self.W, "forgetting": float(self.forgetting)}

    def update(self, innovation: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """One update in prediction-error form (the :class:`~adaptarm.control.estimators.ParameterEstimator`
        protocol): ``innovation`` = ``y - yhat`` (m,), ``psi`` = ``d yhat / d theta`` transposed (p, m)."""
        lam = self.forgetting
        self.innovation[:] = innovation  # eps(k)
        pphi = self.P @ psi  # (p, m)
        s = psi.T @ pphi
        s += lam * self.W
        self.K[:] = np.linalg.solve(s, pphi.T).T  # K = P Phi^T S^-1
        self.theta += self.K @ self.innovation
        self.P -= self.K @ pphi.T
        if lam != 1.0:
            self.P /= lam
        self.P += self.P.T
        self.P *= 0.5
        return self.theta

    def update_regression(self, y: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """One update with measurement ``y`` (m,) and regressor ``phi`` (m, p): ``eps = y - phi theta``."""
        return self.update(y - phi @ self.theta, phi.T)
