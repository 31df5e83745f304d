"""Parameter estimators."""

from .rpem import RPEMEstimator

__all__ = ["RPEMEstimator"]
