"""Egeland (1987): computed torque on the latest RPEM estimate of the unknown load.

Plant, eq. (1): ``M(q; theta) qdd = n(q, qd; theta) + tau``. Control, eq. (2) with the
estimate: ``tau = M_hat u - n_hat = RNEA(q, qd, u; theta_hat)``. (The printed eq. (6) has
``+ n_hat``; inserting it into (1) does not give (7b). Eq. (2)'s minus sign does.)

Closed loop, eq. (7b): ``qdd = u + M^-1 [n - n_hat + (M_hat - M) u]``. The estimator
predicts the decoupled double integrator (Euler, eq. 14) and differentiates the
prediction with respect to the parameter. With ``Y_theta(q, qd, u) = d RNEA / d theta``
(exact, from Pinocchio's joint-torque regressor), ``d n / d theta - (d M / d theta) u =
-Y_theta``, so the last term of the velocity prediction has sensitivity

    d xbar2(k+1) / d theta = ... - T M_hat^-1 Y_theta(q, qd, u(k)).

Position measured only (eqs. 14-20)::

    eps(k)    = y(k) - xbar1(k)                                       (15)-(16)
    theta(k)  = RPEM(eps, Psi = Z1(k)^T)                              (8)-(10), (20)
    xhat      = xbar + [K1; K2] eps                                   (17)
    u(k)      = qdd_r + Kp (q_r - xhat1) + Kd (qd_r - xhat2)          (18), G1 = -Kp, G2 = -Kd
    Z1(k+1)   = (I - K1 - T K2) Z1(k) + T Z2(k)                       (19a)
    Z2(k+1)   = -K2 Z1(k) + Z2(k) - T M_hat^-1 Y_theta                 (19b)
    xbar1(k+1)= xhat1 + T xhat2,  xbar2(k+1) = xhat2 + T u            (14)

Position and velocity measured (eqs. 21-24): ``xhat = y``, ``Z1 = 0`` and

    Z2(k+1) = -T M_hat^-1 Y_theta                                     (23b, sign corrected)
    Psi(k)  = Z2(k)^T,  eps = y2(k) - xbar2(k)                        (24)

The printed (23b) lacks the minus sign; with it missing the estimate runs away.
``prediction="exact"`` adds the ``T^2/2 u`` term of the exact double-integrator
discretisation to ``xbar1`` and ``Z1`` (an option beyond the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..estimators.base import ParameterEstimator
from ..payload import ParameterMap
from ..regressor import PayloadRegressor
from ..robots import Robot
from ..schema import key
from .base import Measurement, ReferenceSample, bandwidth_gains, positive_gains
from .config import KD_PER_S, KP_PER_S2, LoopConfig, joint_space_gains

MODES = ("position", "position_velocity")


class EgelandAdaptiveCT:
    """Adaptive computed torque with RPEM load estimation (Egeland 1987).

    Parameters
    ----------
    model_robot : Robot
        The known part of the model (normally the bare robot). Its payload, if any, is
        replaced by the estimated one.
    parameter_map : ParameterMap
        How the unknown ``theta`` enters the tool body.
    estimator : ParameterEstimator
        Any estimator of the protocol (:mod:`adaptarm.estimators.base`): the predictor and the
        sensitivity equations (14)-(24) feed it ``eps`` and ``Psi``. The paper's is RPEM in EKF
        form (:class:`~adaptarm.estimators.RPEMEstimator`, (8)-(10)); RLS with forgetting also fits.
    mode : {"position", "position_velocity"}
        What the estimator uses: eqs. (14)-(20) or (21)-(24).
    kp_per_s2, kd_per_s : float or (n,)
        Feedback gains; Egeland's ``G1 = -Kp``, ``G2 = -Kd`` (paper: 1000 and 45).
    K1 : float or (n,)
        Position-estimator gain (position mode; paper: 1).
    K2_times_T : float or (n,)
        ``K2 T`` (position mode; paper: 0.2, i.e. ``K2 = 0.2 / T``).
    prediction : {"euler", "exact"}
        Discretisation of the predictor (paper: Euler).
    bandwidth_rad_s, damping_ratio : float or (n,), optional
        Loop-bandwidth form: every gain left as ``None`` follows from them
        (:func:`~adaptarm.controllers.base.bandwidth_gains`; defaults 20 rad/s and 1).
    q_design_rad : (n,), optional
        Pose whose inertia ``M_ii`` scales torque gains (default: the robot's home pose).

    Attributes
    ----------
    signals : dict
        ``theta_hat`` (p,), ``P_diag`` (p,), ``innovation`` (m,), ``x_hat`` (2n,).
    """

    def __init__(
        self,
        model_robot: Robot,
        parameter_map: ParameterMap,
        estimator: ParameterEstimator,
        *,
        mode: str = "position",
        kp_per_s2=None,
        kd_per_s=None,
        K1=1.0,
        K2_times_T=0.2,
        prediction: str = "euler",
        name: str | None = None,
        bandwidth_rad_s=None,
        damping_ratio=None,
        q_design_rad=None,
    ) -> None:
        if kp_per_s2 is None or kd_per_s is None:
            g = bandwidth_gains(model_robot, bandwidth_rad_s, damping_ratio, q_design_rad)
            kp_per_s2 = g["kp_per_s2"] if kp_per_s2 is None else kp_per_s2
            kd_per_s = g["kd_per_s"] if kd_per_s is None else kd_per_s
        if mode not in MODES:
            raise ConfigError("controller.mode", f"must be one of {MODES}, got {mode!r}")
        if prediction not in ("euler", "exact"):
            raise ConfigError("controller.prediction", f"must be 'euler' or 'exact', got {prediction!r}")
        if estimator.p != parameter_map.p:
            raise ConfigError(
                "estimator.theta0", f"has {estimator.p} entries, the parameterization {parameter_map.p}"
            )
        n = model_robot.n
        self.robot = model_robot
        self.parameter_map = parameter_map
        self.estimator = estimator
        self.mode = mode
        self.prediction = prediction
        self.kp = positive_gains("controller.kp_per_s2", kp_per_s2, n)
        self.kd = positive_gains("controller.kd_per_s", kd_per_s, n)
        self.K1 = positive_gains("controller.K1", K1, n)
        self.K2T = positive_gains("controller.K2_times_T", K2_times_T, n)
        if np.any(np.abs(1.0 - self.K1 - self.K2T) >= 1.0):
            raise ConfigError("controller.K1", "the position estimator is unstable: need |1 - K1 - K2 T| < 1")
        self.name = name or f"egeland_{'pv' if mode == 'position_velocity' else 'p'}"
        self.signals: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------------ lifecycle
    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None:
        r = self.robot
        n, p = r.n, self.parameter_map.p
        if self.mode == "position_velocity" and measurement.qd is None:
            raise ConfigError(
                "measurement.mode", "controller mode position_velocity needs velocity measurements"
            )
        self.T = T = float(sample_period_s)
        self.reg = PayloadRegressor(r, self.parameter_map)  # private model tracks theta_hat
        self.K2 = self.K2T / T
        self._a1 = 1.0 - self.K1 - self.K2T  # (I - K1 - T K2) in (19a)
        self.estimator.reset(n)
        q0 = np.array(measurement.q, dtype=float)
        qd0 = np.zeros(n) if measurement.qd is None else np.array(measurement.qd, dtype=float)
        self.xbar1, self.xbar2 = q0.copy(), qd0.copy()
        self.xhat1, self.xhat2 = q0.copy(), qd0.copy()
        self.Z1 = np.zeros((n, p))
        self.Z2 = np.zeros((n, p))
        self.u = np.zeros(n)
        self._A = np.zeros((n, p))
        self._eps = np.zeros(n)
        self._x_hat = np.zeros(2 * n)
        self._P_diag = np.zeros(p)
        self.reg.set_theta(self.estimator.theta)
        self.signals = {
            "theta_hat": self.estimator.theta,
            "P_diag": self._P_diag,
            "innovation": self.estimator.innovation,
            "x_hat": self._x_hat,
        }
        if getattr(self.estimator, "track_information", False):
            self.signals["information"] = self.estimator.information
        cov = self.estimator.covariance
        self._cov = cov if cov is not None and cov.ndim == 2 else None

    # ------------------------------------------------------------------ one sample
    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        est = self.estimator
        T = self.T
        eps = self._eps
        if self.mode == "position":
            np.subtract(measurement.q, self.xbar1, out=eps)  # (16)
            est.update(eps, self.Z1.T)  # Psi = Z1^T, (20)
            np.multiply(self.K1, eps, out=self.xhat1)
            self.xhat1 += self.xbar1  # (17a)
            np.multiply(self.K2, eps, out=self.xhat2)
            self.xhat2 += self.xbar2  # (17b)
        else:
            np.subtract(measurement.qd, self.xbar2, out=eps)  # eps_2 only: eps_1 is insensitive (22)
            est.update(eps, self.Z2.T)  # (24)
            self.xhat1[:] = measurement.q  # (21a)
            self.xhat2[:] = measurement.qd  # (21b)
        theta = est.theta
        x1, x2, u = self.xhat1, self.xhat2, self.u
        # (18): u = qdd_r - G1 (q_r - xhat1) ... with G1 = -Kp, G2 = -Kd
        np.subtract(reference.q, x1, out=u)
        u *= self.kp
        u += self.kd * (reference.qd - x2)
        u += reference.qdd

        # One regressor call gives both tau_hat = Y pi_hat and Y_theta; one Cholesky of M_hat.
        reg = self.reg
        tau, y_theta = reg.torque_and_regressor(x1, x2, u, theta)
        A = reg.solve_mass(x1, y_theta, self._A)  # M_hat^-1 Y_theta

        if self.mode == "position":
            z1_old = self.Z1.copy()
            # (19a): Z1 <- (I - K1 - T K2) Z1 + T Z2
            self.Z1 *= self._a1[:, None]
            self.Z1 += T * self.Z2
            # (19b): Z2 <- Z2 - K2 Z1_old - T M^-1 Y_theta
            self.Z2 -= self.K2[:, None] * z1_old
            self.Z2 -= T * A
            if self.prediction == "exact":
                self.Z1 -= 0.5 * T * T * A
            # (14): predictions for the next sample
            np.multiply(x2, T, out=self.xbar1)
            self.xbar1 += x1
            if self.prediction == "exact":
                self.xbar1 += 0.5 * T * T * u
        else:
            np.multiply(A, -T, out=self.Z2)  # (23b) with the minus sign restored
        np.multiply(u, T, out=self.xbar2)
        self.xbar2 += x2

        self._x_hat[: len(x1)] = x1
        self._x_hat[len(x1) :] = x2
        if self._cov is not None:
            np.copyto(self._P_diag, np.diagonal(self._cov))
        return tau


@dataclass(frozen=True)
class EgelandConfig(LoopConfig):
    """``type = "egeland"``: adaptive computed torque with a recursive load estimate (Egeland 1987)."""

    type: str = key("egeland", "str", "", "Controller type.")
    mode: str = key(
        "position", "str", "", "What the estimator uses.", choices=("position", "position_velocity")
    )
    kp_per_s2: float = key(**KP_PER_S2)
    kd_per_s: float = key(**KD_PER_S)
    K1: float = key(1.0, "floats", "", "Position-estimator gain K1 (eq. 17a).")
    K2_times_T: float = key(0.2, "floats", "", "K2 * T (eq. 17b); the paper's K2 = 0.2/T.")
    prediction: str = key(
        "euler",
        "str",
        "",
        "Predictor: the paper's Euler step or the exact ZOH one.",
        choices=("euler", "exact"),
    )


def from_config(ctx, cfg: EgelandConfig) -> EgelandAdaptiveCT:
    """Build from a scenario; the estimator comes from its ``[estimator]`` section."""
    from ..errors import ConfigError

    if cfg.mode == "position_velocity" and not ctx.measurement.has_velocity:
        raise ConfigError("controller.mode", "position_velocity needs measurement.mode = 'position_velocity'")
    pmap = ctx.parameter_map()
    return EgelandAdaptiveCT(
        ctx.robot,
        pmap,
        ctx.estimator(pmap),
        mode=cfg.mode,
        kp_per_s2=cfg.kp_per_s2,
        kd_per_s=cfg.kd_per_s,
        K1=cfg.K1,
        K2_times_T=cfg.K2_times_T,
        prediction=cfg.prediction,
        **joint_space_gains(ctx, cfg),
    )
