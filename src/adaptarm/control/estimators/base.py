"""The protocol every parameter estimator follows, so that any estimator can feed any predictor.

An estimator holds ``theta`` (p,) and, if it has one, a covariance. It is told, once per
sample, the prediction error ``innovation = y - yhat`` (m,) of some predictor and the
sensitivity ``psi = d yhat / d theta`` transposed, shape (p, m) (Ljung's Psi, ``-d eps /
d theta``). Egeland's predictor (:mod:`adaptarm.control.controllers.egeland`, eqs. (14)-(24)) is one
such source; a log of torques (:mod:`adaptarm.identification`) is another.

Implementations: :class:`~adaptarm.control.estimators.RPEMEstimator` (EKF form, eqs. (8)-(10) of
Egeland 1987), :class:`~adaptarm.control.estimators.RLSEstimator` (forgetting factor) and
:class:`~adaptarm.control.estimators.GradientEstimator` (the gradient law with gain Gamma of
Slotine-Li and Craig-Hsu-Sastry). Each can use :class:`~adaptarm.control.estimators.PhysicalProjection`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from adaptarm.control.twin_state import TwinState

__all__ = ["CovarianceEstimator", "ParameterEstimator"]


@runtime_checkable
class ParameterEstimator(Protocol):
    """What a predictor needs from an estimator."""

    p: int
    theta: np.ndarray
    innovation: np.ndarray

    def reset(self, m: int | None = None) -> None:
        """Back to the initial estimate; ``m`` is the size of the innovation."""
        ...

    def update(self, innovation: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """One correction with ``innovation`` (m,) and ``psi`` (p, m); returns ``theta``."""
        ...

    @property
    def covariance(self) -> np.ndarray | None:
        """The estimate's covariance as the estimator models it, or ``None`` (gradient law)."""
        ...

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """Inspectable state, copied by the caller's logger."""
        ...


class CovarianceEstimator(TwinState):
    """Shared read-outs of estimators that keep a covariance ``P`` (RPEM, RLS)."""

    NATIVE_STATE = ("theta", "innovation", "P", "K")  # the state a native run loads back (TwinState)
    theta: np.ndarray
    P: np.ndarray
    innovation: np.ndarray

    @property
    def covariance(self) -> np.ndarray:
        """``P``: the estimate's covariance as the estimator models it (white residuals)."""
        return self.P

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """Inspectable state: ``theta``, ``P_diag``, ``innovation`` (copies)."""
        return {
            "theta": self.theta.copy(),
            "P_diag": np.diag(self.P).copy(),
            "innovation": self.innovation.copy(),
        }
