"""Parameter estimators behind one protocol (:class:`ParameterEstimator`), and the projection they share."""

from .base import ParameterEstimator
from .gradient import GradientEstimator
from .projection import PhysicalProjection
from .rls import RLSEstimator
from .rpem import RPEMEstimator

__all__ = ["GradientEstimator", "ParameterEstimator", "PhysicalProjection", "RLSEstimator", "RPEMEstimator"]
