"""Recursive prediction error method in extended-Kalman-filter form (Egeland 1987, sec. 3).

With prediction error ``eps(k) = y(k) - ybar(k)`` and sensitivity
``Psi(k) = -d eps(k) / d theta_hat`` (shape p x m), one update is

    K(k)     = P(k-1) Psi(k) [Psi(k)^T P(k-1) Psi(k) + W]^-1            (9)
    theta(k) = theta(k-1) + K(k) eps(k)                                 (8)
    P(k)     = [I - K(k) Psi(k)^T] P(k-1) + V                           (10)

``V`` is the covariance of the Wiener-process parameter model ``theta(k+1) = theta(k) + v(k)``
(11), which lets the estimate follow a load that changes.

Safeguards (``docs/reliability.md``): the covariance trace is capped at ``trace_limit``; the
estimate may be projected onto a box ``[theta_min, theta_max]``; innovations whose
normalised size is below ``dead_zone`` leave the estimate unchanged.
"""

from __future__ import annotations

import numpy as np

from adaptarm.base.errors import ConfigError, check_array
from adaptarm.control.estimators.base import CovarianceEstimator

__all__ = ["RPEMEstimator", "spd"]


def spd(field: str, value, size: int, *, semidefinite: bool = False) -> np.ndarray:
    """A ``size`` x ``size`` symmetric positive (semi)definite matrix from a scalar, vector or matrix."""
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(size)
    elif arr.ndim == 1:
        if arr.shape != (size,):
            raise ConfigError(field, f"expected {size} diagonal entries, got {arr.shape[0]}")
        arr = np.diag(arr)
    if arr.shape != (size, size):
        raise ConfigError(field, f"expected a {size}x{size} matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, "contains a non-finite value")
    if not np.allclose(arr, arr.T, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise ConfigError(field, "must be symmetric")
    eig = np.linalg.eigvalsh(arr)
    if semidefinite and eig[0] < -1e-12 * max(1.0, eig[-1]):
        raise ConfigError(field, f"must be positive semidefinite (eigenvalue {eig[0]:.3g})")
    if not semidefinite and eig[0] <= 0:
        raise ConfigError(field, f"must be positive definite (eigenvalue {eig[0]:.3g})")
    return arr


def _lapack_dposv():
    from scipy.linalg.lapack import dposv

    return dposv


class RPEMEstimator(CovarianceEstimator):
    """The EKF-form RPEM update, eqs. (8)-(10), with the state kept explicit.

    Parameters
    ----------
    theta0 : array_like (p,)
        Initial estimate.
    P0 : scalar, (p,) or (p, p)
        Initial covariance, positive definite.
    V : scalar, (p,) or (p, p)
        Parameter random-walk covariance per sample, positive semidefinite.
    W : scalar, (m,) or (m, m)
        Measurement noise covariance, positive definite.
    trace_limit : float, optional
        Cap on ``trace(P)`` (default ``1e3 * trace(P0)``); keeps ``P`` bounded when nothing
        excites the parameters and ``V > 0``.
    theta_min, theta_max : array_like (p,), optional
        Box the estimate is projected onto after each update.
    dead_zone : float
        Skip updates whose normalised innovation ``sqrt(eps^T W^-1 eps / m)`` is below this.
    track_information : bool
        Accumulate ``information = sum Psi W^-1 Psi^T`` (p x p).

    Attributes
    ----------
    theta, P : ndarray
        Posterior estimate and covariance after the last update.
    K : ndarray (p, m)
        Last gain.
    innovation : ndarray (m,)
        Last prediction error.
    """

    def __init__(
        self,
        theta0,
        P0,
        V,
        W,
        *,
        trace_limit: float | None = None,
        theta_min=None,
        theta_max=None,
        dead_zone: float = 0.0,
        track_information: bool = False,
    ) -> None:
        self.theta0 = check_array("estimator.theta0", theta0, (None,))
        p = len(self.theta0)
        self.P0 = spd("estimator.P0", P0, p)
        self.V = spd("estimator.V", V, p, semidefinite=True)
        w = np.array(W, dtype=float)
        m = w.shape[0] if w.ndim else None
        self.W = spd("estimator.W", W, m) if m else None
        self._w_scalar = None if m else float(w)
        if self._w_scalar is not None and not (np.isfinite(self._w_scalar) and self._w_scalar > 0):
            raise ConfigError("estimator.W", f"must be > 0, got {self._w_scalar}")
        self.trace_limit = float(1e3 * np.trace(self.P0) if trace_limit is None else trace_limit)
        if not self.trace_limit > 0:
            raise ConfigError("estimator.trace_limit", "must be > 0")
        self.theta_min = (
            None if theta_min is None else check_array("estimator.theta_min", theta_min, (p,), finite=False)
        )
        self.theta_max = (
            None if theta_max is None else check_array("estimator.theta_max", theta_max, (p,), finite=False)
        )
        if (
            self.theta_min is not None
            and self.theta_max is not None
            and np.any(self.theta_min > self.theta_max)
        ):
            raise ConfigError("estimator.theta_min", "must be <= estimator.theta_max in every entry")
        if not (np.isfinite(dead_zone) and dead_zone >= 0):
            raise ConfigError("estimator.dead_zone", f"must be >= 0, got {dead_zone}")
        self.dead_zone = float(dead_zone)
        self.track_information = bool(track_information)
        self.p = p
        # LAPACK's Cholesky solve for p > 1; imported only then (SciPy costs 0.3 s of start-up)
        self._dposv = _lapack_dposv() if p > 1 else None
        self.reset()

    def reset(self, m: int | None = None) -> None:
        """Back to ``theta0, P0``; ``m`` fixes the measurement size if ``W`` was a scalar."""
        self.theta = self.theta0.copy()
        self.P = self.P0.copy()
        if self.W is None or (m is not None and self.W.shape[0] != m):
            if self._w_scalar is None:
                raise ConfigError("estimator.W", f"has size {self.W.shape[0]}, the measurement {m}")
            self.W = self._w_scalar * np.eye(m or 1)
        m = self.W.shape[0]
        self.Winv = np.linalg.inv(self.W)
        self.K = np.zeros((self.p, m))
        self.innovation = np.zeros(m)
        self.information = np.zeros((self.p, self.p))

    def native_state_names(self) -> tuple[str, ...]:
        """``theta``, ``innovation``, ``P``, ``K``, and ``information`` when it is tracked."""
        return self.NATIVE_STATE + (("information",) if self.track_information else ())

    def native_args(self, m: int) -> dict:
        """The C++ twin's configuration (``RPEMConfig`` of ``cpp/include/adaptarm/core.hpp``): the
        state after ``reset(m)`` (``W`` and ``Winv`` sized to the measurement); no bound is an empty array."""
        self.reset(m)
        empty = np.zeros(0)
        return {
            "theta0": self.theta0,
            "P0": self.P0,
            "V": self.V,
            "W": self.W,
            "Winv": self.Winv,
            "trace_limit": float(self.trace_limit),
            "theta_min": empty if self.theta_min is None else self.theta_min,
            "theta_max": empty if self.theta_max is None else self.theta_max,
            "dead_zone": float(self.dead_zone),
            "track_information": bool(self.track_information),
        }

    def update(self, eps: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """One RPEM step; returns the new ``theta`` (a view of the state).

        Parameters
        ----------
        eps : ndarray (m,)
            Prediction error ``y - ybar``.
        psi : ndarray (p, m)
            ``-d eps / d theta``.

        Notes
        -----
        For ``p = 1`` the gain is computed in information form,
        ``P+ = (P^-1 + Psi W^-1 Psi^T)^-1``, ``K = P+ Psi W^-1``, which equals (9)-(10) by the
        matrix inversion lemma and needs no m x m solve. Otherwise (9) is solved with one
        Cholesky (LAPACK ``dposv``) of ``S = Psi^T P Psi + W``.
        """
        self.innovation[:] = eps
        P = self.P
        if self.track_information:  # sum of Psi W^-1 Psi^T, for identifiability reports
            self.information += psi @ self.Winv @ psi.T
        if self.dead_zone > 0 and np.sqrt(eps @ self.Winv @ eps / len(eps)) < self.dead_zone:
            self.K[:] = 0.0
            P += self.V
            self._bound()
            return self.theta
        if self.p == 1:
            a = psi[0] @ self.Winv  # (m,)
            p_post = 1.0 / (1.0 / P[0, 0] + float(a @ psi[0]))
            k = self.K[0]
            np.multiply(a, p_post, out=k)  # (9) in information form
            self.theta[0] += float(k @ eps)  # (8)
            P[0, 0] = p_post + self.V[0, 0]  # (10)
        else:
            ppsi = P @ psi  # (p, m)
            s = psi.T @ ppsi
            s += self.W  # Psi^T P Psi + W
            _, kt, info = self._dposv(s, ppsi.T)  # S K^T = (P Psi)^T, eq. (9)
            if info != 0:  # S not numerically SPD: fall back to a general solve
                kt = np.linalg.solve(s, ppsi.T)
            self.K[:] = kt.T
            self.theta += self.K @ eps  # (8)
            P -= self.K @ ppsi.T  # (10): (I - K Psi^T) P
            P += self.V
        self._bound()
        return self.theta

    def _bound(self) -> None:
        P = self.P
        if self.p > 1:
            P += P.T
            P *= 0.5
        tr = P.trace()
        if tr > self.trace_limit:
            P *= self.trace_limit / tr
        if self.theta_min is not None:
            np.maximum(self.theta, self.theta_min, out=self.theta)
        if self.theta_max is not None:
            np.minimum(self.theta, self.theta_max, out=self.theta)
