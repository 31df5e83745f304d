"""The gradient adaptation law with gain Gamma, as used by Slotine & Li (1987) and Craig, Hsu & Sastry (1986).

Continuous law ``theta' = Gamma psi eps``, discretised with the sample period ``T``:

    theta(k) = theta(k-1) + T Gamma psi(k) eps(k)

where ``eps`` (m,) is the error signal the controller feeds back (Slotine-Li: ``-s``;
Craig-Hsu-Sastry: ``M_hat^-1 (e' + psi e)``) and ``psi`` (p, m) its regressor
(``Y_theta^T``). Followed by an optional :class:`~adaptarm.control.estimators.PhysicalProjection`.
There is no covariance: :attr:`covariance` is ``None``.
"""

from __future__ import annotations

import numpy as np

from adaptarm.base.errors import ConfigError, check_array
from adaptarm.control.estimators.rpem import spd
from adaptarm.control.twin_state import TwinState

__all__ = ["GradientEstimator"]


class GradientEstimator(TwinState):
    """Gradient law ``theta += T Gamma psi eps`` with an optional projection.

    Parameters
    ----------
    theta0 : array_like (p,)
    gamma : scalar, (p,) or (p, p)
        Adaptation gain Gamma, positive definite.
    sample_period_s : float
        ``T`` of the discretisation.
    projection : callable, optional
        Applied to ``theta`` (in place) after every update, e.g. a ``PhysicalProjection``.
    m : int, optional
        The size of the error signal (the innovation's; default 1, resized by the first update).
    """

    NATIVE_STATE = ("theta", "innovation")  # the state a native run loads back (TwinState)

    def __init__(
        self,
        theta0,
        gamma,
        sample_period_s: float,
        *,
        projection=None,
        field: str = "estimator",
        m: int | None = None,
    ) -> None:
        self.theta0 = check_array(f"{field}.theta0", theta0, (None,))
        self.p = len(self.theta0)
        self.gamma = spd(f"{field}.gamma", gamma, self.p)
        if not (np.isfinite(sample_period_s) and sample_period_s > 0):
            raise ConfigError("simulation.sample_period_s", f"must be > 0, got {sample_period_s}")
        self.T = float(sample_period_s)
        self.projection = projection
        self.reset(m)

    def reset(self, m: int | None = None) -> None:
        """Back to ``theta0``."""
        self.theta = self.theta0.copy()
        self.innovation = np.zeros(m or 1)
        if self.projection is not None:
            self.projection(self.theta)

    def update(self, innovation: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """``theta += T Gamma psi eps``, then the projection; returns ``theta``."""
        if self.innovation.shape != np.shape(innovation):
            self.innovation = np.zeros(np.shape(innovation))
        self.innovation[:] = innovation
        self.theta += self.T * (self.gamma @ (psi @ innovation))
        if self.projection is not None:
            self.projection(self.theta)
        return self.theta

    @property
    def covariance(self) -> None:
        return None

    @property
    def signals(self) -> dict[str, np.ndarray]:
        return {"theta": self.theta.copy(), "innovation": self.innovation.copy()}
