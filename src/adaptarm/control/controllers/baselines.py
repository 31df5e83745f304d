"""Modern adaptive baselines on the same payload parameters: Slotine & Li (1987), Craig, Hsu & Sastry (1986).

Slotine & Li
------------
With ``e = q - q_d``, ``qd_r = qd_d - Lambda e``, ``qdd_r = qdd_d - Lambda e'`` and
``s = qd - qd_r``::

    tau         = M_hat qdd_r + C_hat(q, qd) qd_r + g_hat - K_D s = Y(q, qd, qd_r, qdd_r) pi_hat - K_D s
    theta_hat'  = -Gamma Y_theta^T s            (discretised: theta += -T Gamma Y_theta^T s)

``V = 1/2 s^T M s + 1/2 theta_err^T Gamma^-1 theta_err`` then has ``V' = -s^T K_D s`` because
``M' - 2C`` is skew. The regressor uses the Christoffel ``C`` (for which ``M' - 2C`` is
skew) and is built from three Pinocchio regressor calls: ``C(q, a) b`` is the symmetric
bilinear form of the velocity terms ``h(v) = RNEA(q, v, 0) - g(q)``, so by polarisation
``C(q, qd) qd_r = [h(qd + qd_r) - h(qd - qd_r)] / 4`` and

    Y = Y_rnea(q, 0, qdd_r) + [Y_rnea(q, qd + qd_r, 0) - Y_rnea(q, qd - qd_r, 0)] / 4.

Craig, Hsu & Sastry
-------------------
Computed torque on the estimate, ``tau = RNEA(q, qd, qdd_d + Kv e' + Kp e; theta_hat)`` with
``e = q_d - q``, gives the error equation ``e'' + Kv e' + Kp e = M_hat^-1 Y_theta(q, qd, qdd)
theta_err``. The update is ``theta_hat' = Gamma Y_theta^T M_hat^-1 (e' + psi e)`` with the
filtered error ``e' + psi e`` (``psi = lambda_per_s``). It needs the joint acceleration: here
the backward difference of the (measured or filtered) velocity over the last sample, passed
through a first-order low-pass (``acceleration_filter_cutoff_hz``; ``None`` for none). The
update at sample k uses the state, input and M_hat of sample k-1 so that the acceleration
estimate and the regressor refer to the same interval.

Both adapt through :class:`~adaptarm.control.estimators.GradientEstimator` (the discretised gradient
law) and optionally project theta with :class:`~adaptarm.control.estimators.PhysicalProjection`:
mass >= 0, and for the "full" map a physically consistent inertia about the centre of mass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.base.schema import key
from adaptarm.control.controllers.base import (
    Measurement,
    ReferenceSample,
    VelocityFromPosition,
    bandwidth_gains,
    positive_gains,
    velocity_source,
)
from adaptarm.control.controllers.config import (
    KD_PER_S,
    KP_PER_S2,
    DesignLoadConfig,
    LoopConfig,
    design_load_gains,
    joint_space_gains,
)
from adaptarm.control.estimators import GradientEstimator, PhysicalProjection
from adaptarm.control.estimators.projection import DEFAULT_GAIN_LENGTH_M, unit_scaled_gain
from adaptarm.control.estimators.rpem import spd
from adaptarm.control.twin_state import TwinState
from adaptarm.model.payload import ParameterMap
from adaptarm.model.regressor import PayloadRegressor, regressor_native_args
from adaptarm.model.robots import Robot

__all__ = [
    "CraigHsuSastry",
    "CraigHsuSastryConfig",
    "from_config",
    "LAMBDA_PER_S",
    "SlotineLi",
    "SlotineLiConfig",
]


class _PayloadAdaptive(TwinState):
    """Common state of the two baselines: the map, the estimate, its gain and projection."""

    def _setup(
        self,
        model_robot: Robot,
        parameter_map: ParameterMap,
        theta0,
        gamma,
        project: bool,
        velocity_filter_cutoff_hz: float,
        name: str,
        gamma_length_m: float | None = DEFAULT_GAIN_LENGTH_M,
        freeze_while_clipped: bool = True,
    ) -> None:
        p = parameter_map.p
        self.freeze_while_clipped = bool(freeze_while_clipped)  # skip adaptation after a clipped torque
        self.robot, self.parameter_map, self.name = model_robot, parameter_map, name
        self.theta0 = np.zeros(p) if theta0 is None else np.asarray(theta0, float)
        if self.theta0.shape != (p,):
            raise ConfigError("estimator.theta0", f"expected {p} values")
        self.gamma = spd("estimator.gamma", unit_scaled_gain(gamma, parameter_map, gamma_length_m), p)
        self.project = bool(project)
        self.velocity_filter = VelocityFromPosition(velocity_filter_cutoff_hz)
        self.signals: dict[str, np.ndarray] = {}

    def native_state_names(self) -> tuple[str, ...]:
        """The velocity filter's state, the estimator's and the law's own (``NATIVE_STATE``)."""
        return (
            self.nested_state_names("velocity_filter")
            + self.nested_state_names("estimator")
            + self.NATIVE_STATE
        )

    def _native_state_loaded(self) -> None:
        # The model of the last sample's torque (Craig) or of the next one (Slotine).
        self.reg.set_theta(self.theta)

    def _adaptive_native_args(self) -> dict:
        """The C++ twin's shared arguments (``PayloadAdaptive``): regressor, estimate, gain, filter,
        whether the adaptation pauses after a clipped torque."""
        return {
            **regressor_native_args(self.robot, self.parameter_map),
            "theta0": np.asarray(self.theta0, dtype=float),
            "gamma": np.asarray(self.gamma, dtype=float),
            "project": bool(self.project),
            "project_inertia": self.parameter_map.kind == "full",  # mass >= 0, and the full map's inertia
            "velocity_filter_cutoff_hz": float(self.velocity_filter.cutoff_hz),
            "name": self.name,
            "freeze_while_clipped": bool(self.freeze_while_clipped),
        }

    def _start(self, measurement: Measurement, sample_period_s: float) -> None:
        self.T = float(sample_period_s)
        self.reg = PayloadRegressor(self.robot, self.parameter_map)
        projection = PhysicalProjection(self.parameter_map) if self.project else None
        self.estimator = GradientEstimator(
            self.theta0, self.gamma, self.T, projection=projection, m=self.robot.n
        )
        self.theta = self.estimator.theta  # the estimator's state, updated in place
        self.reg.set_theta(self.theta)
        self.velocity_filter.reset(measurement.q, self.T)


class SlotineLi(_PayloadAdaptive):
    """Slotine & Li (1987) adaptive control of the payload parameters.

    Parameters
    ----------
    model_robot : Robot
        Known part of the model (the bare robot).
    parameter_map : ParameterMap
    theta0 : (p,)
    gamma : scalar, (p,) or (p, p)
        Adaptation gain Gamma, positive definite; a scalar is made unit-consistent,
        ``gamma diag(1, l^2, l^4)`` for mass, first moments, inertias
        (:func:`~adaptarm.control.estimators.projection.unit_scaled_gain`).
    gamma_length_m : float or None
        The length ``l`` of that scaling (default 0.1 m; ``None``: the scalar for every parameter).
    lambda_per_s : float or (n,)
        Sliding-surface bandwidth Lambda.
    kd_Nms_per_rad : float or (n,)
        K_D.
    project : bool
        Keep mass >= 0.
    freeze_while_clipped : bool
        Skip the adaptation on a sample after the torque was clipped
        (:attr:`~adaptarm.control.controllers.base.Measurement.torque_clipped`).
    bandwidth_rad_s, damping_ratio : float or (n,), optional
        (``damping_ratio`` >= 1: the two error poles are real)
        Loop-bandwidth form: every gain left as ``None`` follows from them
        (:func:`~adaptarm.control.controllers.base.bandwidth_gains`; defaults 20 rad/s and 1).
    q_design_rad : (n,), optional
        Pose whose inertia ``M_ii`` scales torque gains (default: the robot's home pose).
    design_load_kg : float
        Point load at the tool frame the error dynamics are designed for (default 0).
    sample_period_s : float, optional
        Caps ``K_D`` for the unloaded sampled loop
        (:func:`~adaptarm.control.controllers.base.bandwidth_gains`).
    """

    NATIVE_STATE = ("s", "_qd_r", "_qdd_r", "_va", "_vb")  # beside the filter's and the estimator's

    def __init__(
        self,
        model_robot: Robot,
        parameter_map: ParameterMap,
        *,
        theta0=None,
        gamma=1.0,
        lambda_per_s=None,
        kd_Nms_per_rad=None,
        project: bool = True,
        freeze_while_clipped: bool = True,
        gamma_length_m: float | None = DEFAULT_GAIN_LENGTH_M,
        velocity_filter_cutoff_hz: float = 50.0,
        name: str = "slotine_li",
        bandwidth_rad_s=None,
        damping_ratio=None,
        q_design_rad=None,
        design_load_kg: float = 0.0,
        sample_period_s: float | None = None,
    ) -> None:
        n = model_robot.n
        if lambda_per_s is None or kd_Nms_per_rad is None:
            g = bandwidth_gains(
                model_robot,
                bandwidth_rad_s,
                damping_ratio,
                q_design_rad,
                design_load_kg=design_load_kg,
                sample_period_s=sample_period_s,
            )
            if np.any(g["damping_ratio"] < 1.0):
                raise ConfigError(
                    "controller.damping_ratio",
                    "Slotine-Li's error dynamics have two real poles: the bandwidth form needs damping_ratio >= 1",
                )
            lambda_per_s = g["slotine_lambda_per_s"] if lambda_per_s is None else lambda_per_s
            kd_Nms_per_rad = g["slotine_kd_Nms_per_rad"] if kd_Nms_per_rad is None else kd_Nms_per_rad
        self._setup(
            model_robot,
            parameter_map,
            theta0,
            gamma,
            project,
            velocity_filter_cutoff_hz,
            name,
            gamma_length_m,
            freeze_while_clipped,
        )
        self.lam = positive_gains("controller.lambda_per_s", lambda_per_s, n)
        self.kd = positive_gains("controller.kd_Nms_per_rad", kd_Nms_per_rad, n)

    def native_args(self) -> dict:
        """The keyword arguments of the C++ twin ``adaptarm_native.SlotineLi``."""
        args = self._adaptive_native_args()
        del args["minv_upper_only"]  # Slotine-Li solves no M_hat^-1 product
        return args | {"lambda_per_s": self.lam, "kd_Nms_per_rad": self.kd}

    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None:
        n = self.robot.n
        self._start(measurement, sample_period_s)
        self.s = np.zeros(n)
        self._qd_r = np.zeros(n)
        self._qdd_r = np.zeros(n)
        self._zero = np.zeros(n)
        self._va = np.zeros(n)
        self._vb = np.zeros(n)
        self.signals = {"theta_hat": self.theta, "s": self.s}

    def regressor(self, q, qd, qd_r, qdd_r) -> np.ndarray:
        """Full regressor ``Y`` (n x 10n) with ``Y pi = M qdd_r + C(q, qd) qd_r + g``."""
        model, data = self.reg.model, self.reg.data
        y = pin.computeJointTorqueRegressor(model, data, q, self._zero, qdd_r).copy()
        np.add(qd, qd_r, out=self._va)
        np.subtract(qd, qd_r, out=self._vb)
        y += 0.25 * pin.computeJointTorqueRegressor(model, data, q, self._va, self._zero)
        y -= 0.25 * pin.computeJointTorqueRegressor(model, data, q, self._vb, self._zero)
        return y

    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        q = measurement.q
        qd = velocity_source(measurement, self.velocity_filter)
        lam = self.lam
        qd_r, qdd_r = self._qd_r, self._qdd_r
        np.subtract(reference.q, q, out=qd_r)  # -e
        qd_r *= lam
        qd_r += reference.qd  # qd_d - Lambda e
        np.subtract(reference.qd, qd, out=qdd_r)
        qdd_r *= lam
        qdd_r += reference.qdd  # qdd_d - Lambda e'
        np.subtract(qd, qd_r, out=self.s)
        y = self.regressor(q, qd, qd_r, qdd_r)
        reg = self.reg
        tau = y @ reg.pi_all
        tau += reg.armature * qdd_r
        tau -= self.kd * self.s
        # Adaptation, after the torque: theta' = -Gamma Y_theta^T s
        y_theta = y[:, reg.columns] @ reg.TS
        if not (measurement.torque_clipped and self.freeze_while_clipped):
            self.estimator.update(self.s, -y_theta.T)  # eps = s, psi = -Y_theta^T
        reg.set_theta(self.theta)
        return tau


class CraigHsuSastry(_PayloadAdaptive):
    """Craig, Hsu & Sastry (1986) adaptive computed torque.

    Parameters
    ----------
    model_robot, parameter_map, theta0, gamma, project, freeze_while_clipped
        As for :class:`SlotineLi`.
    kp_per_s2, kd_per_s : float or (n,)
        Computed-torque gains Kp, Kv.
    lambda_per_s : float or (n,)
        psi of the filtered error ``e' + psi e``.
    acceleration_filter_cutoff_hz : float or None
        Low-pass on the differentiated velocity; ``None`` uses the raw backward difference.
    bandwidth_rad_s, damping_ratio : float or (n,), optional
        Loop-bandwidth form: every gain left as ``None`` follows from them
        (:func:`~adaptarm.control.controllers.base.bandwidth_gains`; defaults 20 rad/s and 1).
    q_design_rad : (n,), optional
        Pose whose inertia ``M_ii`` scales torque gains (default: the robot's home pose).
    """

    # Beside the filter's and the estimator's: the acceleration estimate and the last sample's
    # state and filtered error, which the next update uses.
    NATIVE_STATE = ("qdd_est", "_has_prev", "_q_prev", "_qd_prev", "_e1_prev", "_u", "_e1", "_tmp")

    def __init__(
        self,
        model_robot: Robot,
        parameter_map: ParameterMap,
        *,
        theta0=None,
        gamma=1.0,
        lambda_per_s=None,
        kp_per_s2=None,
        kd_per_s=None,
        project: bool = True,
        freeze_while_clipped: bool = True,
        gamma_length_m: float | None = DEFAULT_GAIN_LENGTH_M,
        acceleration_filter_cutoff_hz: float | None = 30.0,
        velocity_filter_cutoff_hz: float = 50.0,
        name: str = "craig_hsu_sastry",
        bandwidth_rad_s=None,
        damping_ratio=None,
        q_design_rad=None,
    ) -> None:
        n = model_robot.n
        if lambda_per_s is None or kp_per_s2 is None or kd_per_s is None:
            g = bandwidth_gains(model_robot, bandwidth_rad_s, damping_ratio, q_design_rad)
            lambda_per_s = g["lambda_per_s"] if lambda_per_s is None else lambda_per_s
            kp_per_s2 = g["kp_per_s2"] if kp_per_s2 is None else kp_per_s2
            kd_per_s = g["kd_per_s"] if kd_per_s is None else kd_per_s
        self._setup(
            model_robot,
            parameter_map,
            theta0,
            gamma,
            project,
            velocity_filter_cutoff_hz,
            name,
            gamma_length_m,
            freeze_while_clipped,
        )
        self.psi = positive_gains("controller.lambda_per_s", lambda_per_s, n)
        self.kp = positive_gains("controller.kp_per_s2", kp_per_s2, n)
        self.kv = positive_gains("controller.kd_per_s", kd_per_s, n)
        if acceleration_filter_cutoff_hz is not None and not acceleration_filter_cutoff_hz > 0:
            raise ConfigError("controller.acceleration_filter_cutoff_hz", "must be > 0")
        self.acc_cutoff = acceleration_filter_cutoff_hz

    def native_args(self) -> dict:
        """The keyword arguments of the C++ twin ``adaptarm_native.CraigHsuSastry`` (an acceleration
        cut-off of 0: the raw backward difference, Python's ``None``)."""
        return self._adaptive_native_args() | {
            "lambda_per_s": self.psi,
            "kp_per_s2": self.kp,
            "kd_per_s": self.kv,
            "acceleration_filter_cutoff_hz": 0.0 if self.acc_cutoff is None else float(self.acc_cutoff),
        }

    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None:
        n = self.robot.n
        self._start(measurement, sample_period_s)
        T = self.T
        self._alpha = 0.0 if self.acc_cutoff is None else float(np.exp(-2 * np.pi * self.acc_cutoff * T))
        self.qdd_est = np.zeros(n)
        self._has_prev = False  # whether _q_prev, _qd_prev, _e1_prev hold the last sample's q, qd, E1
        self._q_prev, self._qd_prev, self._e1_prev = np.zeros(n), np.zeros(n), np.zeros(n)
        self._u = np.zeros(n)
        self._e1 = np.zeros(n)
        self._tmp = np.zeros((n, 1))
        self.signals = {"theta_hat": self.theta, "qdd_est": self.qdd_est}

    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        q = measurement.q
        qd = velocity_source(measurement, self.velocity_filter)
        reg = self.reg
        if self._has_prev:
            q0, qd0, e1 = self._q_prev, self._qd_prev, self._e1_prev
            raw = (qd - qd0) / self.T
            a = self._alpha
            self.qdd_est *= a
            self.qdd_est += (1.0 - a) * raw
            # theta' = Gamma Y_theta^T M_hat^-1 E1, all at the previous sample.
            y_theta = reg.Y_theta(q0, qd0, self.qdd_est)
            self._tmp[:, 0] = e1
            w = reg.solve_mass(q0, self._tmp, self._tmp.copy())[:, 0]
            if not (measurement.torque_clipped and self.freeze_while_clipped):
                self.estimator.update(w, y_theta.T)  # eps = M_hat^-1 E1, psi = Y_theta^T
        e = reference.q - q
        ed = reference.qd - qd
        u = self._u
        np.multiply(self.kp, e, out=u)
        u += self.kv * ed
        u += reference.qdd
        tau, _ = reg.torque_and_regressor(q, qd, u, self.theta)
        np.multiply(self.psi, e, out=self._e1)
        self._e1 += ed
        self._q_prev[:], self._qd_prev[:], self._e1_prev[:] = q, qd, self._e1
        self._has_prev = True
        return tau


LAMBDA_PER_S = dict(
    default=None,
    kind="floats",
    unit="1/s",
    doc="Sliding-surface bandwidth Lambda; unset: Craig w, Slotine-Li w (zeta - sqrt(zeta^2 - 1)).",
    optional=True,
)


@dataclass(frozen=True)
class SlotineLiConfig(DesignLoadConfig):
    """``type = "slotine_li"``: Slotine & Li (1987) adaptive control; Gamma from ``[estimator]``."""

    ESTIMATORS: ClassVar[tuple[str, ...]] = ("gradient",)  # [estimator] types it takes

    type: str = key("slotine_li", "str", "", "Controller type.")
    lambda_per_s: float = key(**LAMBDA_PER_S)
    kd_Nms_per_rad: float = key(
        None,
        "floats",
        "N m s/rad",
        "K_D; unset: w (zeta + sqrt(zeta^2 - 1)) M_ii(q_design).",
        optional=True,
    )


@dataclass(frozen=True)
class CraigHsuSastryConfig(LoopConfig):
    """``type = "craig_hsu_sastry"``: Craig, Hsu & Sastry (1986) adaptive computed torque."""

    ESTIMATORS: ClassVar[tuple[str, ...]] = ("gradient",)  # [estimator] types it takes

    type: str = key("craig_hsu_sastry", "str", "", "Controller type.")
    lambda_per_s: float = key(**LAMBDA_PER_S)
    kp_per_s2: float = key(**KP_PER_S2)
    kd_per_s: float = key(**KD_PER_S)
    acceleration_filter_cutoff_hz: float = key(
        30.0, "float", "Hz", "Cut-off of the filtered velocity derivative.", min_value=0.0
    )


def _freeze(e) -> bool:
    """``estimator.clipped_torque`` for a gradient law: freeze or ignore (``applied`` needs a predictor)."""
    mode = e.clipped_torque_mode("freeze")
    if mode == "applied":
        raise ConfigError(
            "estimator.clipped_torque",
            "'applied' needs a prediction-error estimator (controller egeland); the gradient laws of "
            "slotine_li and craig_hsu_sastry adapt on the tracking error: use freeze or ignore",
        )
    return mode == "freeze"


def from_config(ctx, cfg: SlotineLiConfig | CraigHsuSastryConfig) -> SlotineLi | CraigHsuSastry:
    """Build from a scenario; Gamma, theta(0) and the projection come from ``[estimator]``."""
    pmap = ctx.parameter_map()
    e = ctx.scenario.estimator  # a GradientConfig: the registry allows no other type here
    if isinstance(cfg, CraigHsuSastryConfig):
        cls, extra = (
            CraigHsuSastry,
            {
                "acceleration_filter_cutoff_hz": cfg.acceleration_filter_cutoff_hz,
                "kp_per_s2": cfg.kp_per_s2,
                "kd_per_s": cfg.kd_per_s,
                **joint_space_gains(ctx, cfg),  # adapts M_hat: no design load
            },
        )
    else:
        cls, extra = SlotineLi, {"kd_Nms_per_rad": cfg.kd_Nms_per_rad, **design_load_gains(ctx, cfg)}
    return cls(
        ctx.robot,
        pmap,
        theta0=ctx.theta0(pmap),
        gamma=e.gamma,
        gamma_length_m=e.gamma_length_m or None,
        lambda_per_s=cfg.lambda_per_s,
        project=e.project,
        freeze_while_clipped=_freeze(e),
        velocity_filter_cutoff_hz=cfg.velocity_filter_cutoff_hz,
        **extra,
    )
