"""The scenario's ``[estimator]`` section: a tagged union on ``type``.

Every estimator shares the keys of :class:`EstimatorConfig`: which payload parameters are
unknown (``parameters``, ``point_m``, ``nominal_inertia_kgm2``) and the initial estimate
``theta0``. Each estimator type adds its own keys in its ``Config`` (the single source of
its defaults): :class:`RPEMConfig`, :class:`RLSConfig`, :class:`GradientConfig`. A key the
chosen type does not have is refused, naming the type and its keys.

``type = "auto"`` (the default) means the controller's own estimator: the first entry of its
``Config.ESTIMATORS`` (Egeland: ``rpem``; Slotine-Li and Craig-Hsu-Sastry: ``gradient``). A
controller without an estimator (computed torque, PD + gravity, Kim-Shin) takes only the
shared keys. :mod:`adaptarm.scenario.registry` resolves the type; :meth:`build` makes the estimator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from adaptarm.base.schema import key
from adaptarm.control.estimators.gradient import GradientEstimator
from adaptarm.control.estimators.projection import PhysicalProjection, unit_scaled_gain
from adaptarm.control.estimators.rls import RLSEstimator
from adaptarm.control.estimators.rpem import RPEMEstimator

__all__ = ["CLIPPED_TORQUE_MODES", "EstimatorConfig", "GradientConfig", "RLSConfig", "RPEMConfig"]


CLIPPED_TORQUE_MODES = ("freeze", "applied", "ignore")


@dataclass(frozen=True)
class EstimatorConfig:
    """Keys of every estimator: the unknown payload parameters and the initial estimate."""

    KIND: ClassVar[str] = "none"  # the estimator type this class parses (resolved from auto)

    type: str = key(
        "auto",
        "str",
        "",
        "Estimator: auto = the controller's own (egeland: rpem; slotine_li, craig_hsu_sastry: "
        "gradient); egeland also takes rls.",
    )
    parameters: str = key(
        "mass", "str", "", "Unknown parameters theta.", choices=("mass", "mass_first_moment", "full")
    )
    point_m: list = key(
        [0.0, 0.0, 0.0], "vector", "m", "For parameters = 'mass': where the point load sits (tool frame)."
    )
    nominal_inertia_kgm2: list = key(
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "vector",
        "kg m^2",
        "For 'mass_first_moment': the known inertia about the tool origin (Ixx, Iyy, Izz, Ixy, Ixz, Iyz).",
    )
    theta0: list = key([], "vector", "SI", "Initial estimate (default: zeros).")
    freeze_while_clipped: bool = key(
        None,
        "bool",
        "",
        "Older spelling of clipped_torque (true: freeze, false: ignore); clipped_torque wins when given.",
        optional=True,
    )
    clipped_torque: str = key(
        None,
        "str",
        "",
        "What the estimator learns from a sample after the torque was clipped (simulation.torque_limits = "
        "'clip'): applied (egeland's default: predict with the torque actually applied), freeze (skip the "
        "update; the default of slotine_li and craig_hsu_sastry), ignore (learn as if the commanded torque "
        "had been applied, which runs the estimate away). docs/egeland1987.md compares them.",
        choices=CLIPPED_TORQUE_MODES,
        optional=True,
    )

    def clipped_torque_mode(self, default: str) -> str:
        """``clipped_torque``, else the older ``freeze_while_clipped`` (true: freeze, false: ignore), else ``default``."""
        if self.clipped_torque is not None:
            return self.clipped_torque
        if self.freeze_while_clipped is not None:
            return "freeze" if self.freeze_while_clipped else "ignore"
        return default

    def build(self, theta0: np.ndarray, pmap, sample_period_s: float, bounds):
        """No estimator (a controller that does not estimate)."""
        return None


PREDICTION_ERROR_PROJECT = dict(
    default=True,
    kind="bool",
    unit="",
    doc="Egeland: keep the estimate physical after each update (mass map: mass >= 0, so that M_hat stays "
    "positive definite; the other maps under clipped_torque = 'applied' only); false: the paper's "
    "unprojected update.",
)


@dataclass(frozen=True)
class RPEMConfig(EstimatorConfig):
    """``type = "rpem"``: Egeland's recursive prediction error method in EKF form, eqs. (8)-(11)."""

    KIND: ClassVar[str] = "rpem"

    P0: float = key(1.0, "matrix", "", "Initial covariance P(0): number, diagonal or matrix.")
    V: float = key(0.01, "matrix", "", "Parameter random-walk covariance per sample (eq. 11).")
    W: float = key(1e-6, "matrix", "", "Measurement noise covariance (eq. 9).")
    trace_limit: float = key(
        None, "float", "", "Cap on trace(P) (default 1000 trace(P0)).", optional=True, min_value=0.0
    )
    project: bool = key(**PREDICTION_ERROR_PROJECT)
    theta_min: list = key([], "vector", "SI", "Lower bound the estimate is projected onto (empty: none).")
    theta_max: list = key([], "vector", "SI", "Upper bound the estimate is projected onto (empty: none).")
    dead_zone: float = key(
        0.0, "float", "", "Skip updates with normalised innovation below this.", min_value=0.0
    )

    def build(self, theta0, pmap, sample_period_s, bounds) -> RPEMEstimator:
        return RPEMEstimator(
            theta0,
            self.P0,
            self.V,
            self.W,
            trace_limit=self.trace_limit,
            theta_min=bounds("theta_min"),
            theta_max=bounds("theta_max"),
            dead_zone=self.dead_zone,
        )


@dataclass(frozen=True)
class RLSConfig(EstimatorConfig):
    """``type = "rls"``: recursive least squares with exponential forgetting."""

    KIND: ClassVar[str] = "rls"

    P0: float = key(1.0, "matrix", "", "Initial covariance P(0): number, diagonal or matrix.")
    W: float = key(1e-6, "matrix", "", "Measurement noise covariance (the outputs' relative weight).")
    forgetting: float = key(
        1.0, "float", "", "Forgetting factor lambda in (0, 1].", min_value=1e-6, max_value=1.0
    )
    project: bool = key(**PREDICTION_ERROR_PROJECT)

    def build(self, theta0, pmap, sample_period_s, bounds) -> RLSEstimator:
        return RLSEstimator(theta0, self.P0, self.W, forgetting=self.forgetting)


@dataclass(frozen=True)
class GradientConfig(EstimatorConfig):
    """``type = "gradient"``: the gradient law with gain Gamma (Slotine-Li, Craig-Hsu-Sastry)."""

    KIND: ClassVar[str] = "gradient"

    gamma: float = key(
        5.0,
        "matrix",
        "",
        "Adaptation gain Gamma (default 5: within 2 % of a 2 kg load in 3 s on ur5 and panda).",
    )
    project: bool = key(True, "bool", "", "Project theta onto the physical set (mass >= 0).")
    gamma_length_m: float = key(
        0.1,
        "float",
        "m",
        "A scalar gamma is made unit-consistent, gamma * diag(1, l^2, l^4) on mass, first moments and "
        "inertias, with this payload size l (0: the scalar for every parameter).",
        min_value=0.0,
    )

    def build(self, theta0, pmap, sample_period_s, bounds) -> GradientEstimator:
        projection = PhysicalProjection(pmap) if self.project else None
        gamma = unit_scaled_gain(self.gamma, pmap, self.gamma_length_m or None)
        return GradientEstimator(theta0, gamma, sample_period_s, projection=projection)
