"""Parameter estimators."""

from .rls import RLSEstimator
from .rpem import RPEMEstimator

__all__ = ["RLSEstimator", "RPEMEstimator"]
