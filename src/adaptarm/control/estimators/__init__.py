"""Parameter estimators behind one protocol (:class:`ParameterEstimator`), and the projection they share."""

from adaptarm.control.estimators.base import ParameterEstimator
from adaptarm.control.estimators.gradient import GradientEstimator
from adaptarm.control.estimators.projection import PhysicalProjection
from adaptarm.control.estimators.rls import RLSEstimator
from adaptarm.control.estimators.rpem import RPEMEstimator

__all__ = ["GradientEstimator", "ParameterEstimator", "PhysicalProjection", "RLSEstimator", "RPEMEstimator"]
