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

The predictor and the sensitivity equations (14)-(24) are an object of their own,
:class:`~adaptarm.control.estimators.prediction.SensitivityPredictor`; this module is the control law
(18) around it, eq. (2) on the estimate, and the estimator it feeds (any
:class:`~adaptarm.control.estimators.base.ParameterEstimator`: RPEM, eqs. 8-11, or RLS).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.base.schema import key
from adaptarm.control.controllers.base import (
    Measurement,
    ReferenceSample,
    bandwidth_gains,
    positive_gains,
)
from adaptarm.control.controllers.config import KD_PER_S, KP_PER_S2, LoopConfig, joint_space_gains
from adaptarm.control.estimators.base import ParameterEstimator
from adaptarm.control.estimators.prediction import SensitivityPredictor
from adaptarm.control.estimators.projection import PhysicalProjection
from adaptarm.control.twin_state import TwinState
from adaptarm.model.payload import ParameterMap
from adaptarm.model.regressor import PayloadRegressor, regressor_native_args
from adaptarm.model.robots import Robot

__all__ = ["DEFAULT_CLIPPED_TORQUE", "EgelandAdaptiveCT", "EgelandConfig", "from_config"]


DEFAULT_CLIPPED_TORQUE = (
    "applied"  # estimator.clipped_torque for egeland (docs/egeland1987.md: the overload matrix)
)


class EgelandAdaptiveCT(TwinState):
    """Adaptive computed torque with RPEM load estimation (Egeland 1987).

    Parameters
    ----------
    model_robot : Robot
        The known part of the model (normally the bare robot). Its payload, if any, is
        replaced by the estimated one.
    parameter_map : ParameterMap
        How the unknown ``theta`` enters the tool body.
    estimator : ParameterEstimator
        Any estimator of the protocol (:mod:`adaptarm.control.estimators.base`): the predictor and the
        sensitivity equations (14)-(24) feed it ``eps`` and ``Psi``. The paper's is RPEM in EKF
        form (:class:`~adaptarm.control.estimators.RPEMEstimator`, (8)-(10)); RLS with forgetting also fits.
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
        (:func:`~adaptarm.control.controllers.base.bandwidth_gains`; defaults 20 rad/s and 1).
    q_design_rad : (n,), optional
        Pose whose inertia ``M_ii`` scales torque gains (default: the robot's home pose).
    freeze_while_clipped : bool
        Older spelling of ``clipped_torque`` (true: ``"freeze"``, false: ``"ignore"``).
    clipped_torque : {"freeze", "applied", "ignore"}, optional
        What the estimator learns when the loop clips the torque (:attr:`Measurement.torque_clipped`):
        ``"freeze"`` skips the update on the sample after a clipped torque (the predictor (14)
        assumed the commanded ``u``); ``"applied"`` predicts with the torque actually applied,
        ``tau_a = clip(tau, +-torque_limits_Nm)``: ``tau_a = M_hat u_a + n_hat`` with
        ``u_a = u + M_hat^-1 (tau_a - tau)``, and the sensitivity ``M_hat^-1 Y_theta(x, u_a)``
        at that acceleration, so the prediction error again measures ``theta`` only (the
        derivation of :mod:`adaptarm.control.estimators.prediction` with ``u_a`` for ``u``);
        ``"ignore"`` learns as if the command had been applied. The estimate is projected onto the
        physical set after each update (:class:`~adaptarm.control.estimators.PhysicalProjection`)
        so that ``M_hat`` stays positive definite: always for the mass map (``m >= 0`` gives
        ``M_hat >= M_bare``), under ``"applied"`` for the others.
    torque_limits_Nm : (n,), optional
        The limits the loop clips at (``"applied"`` only; the loop must clip at the same ones).
    project : bool
        Keep the mass map's estimate at ``m >= 0`` after each update (``estimator.project``;
        ``False``: the paper's unprojected update, eqs. (8)-(10)).

    Attributes
    ----------
    signals : dict
        ``theta_hat`` (p,), ``P_diag`` (p,), ``innovation`` (m,), ``x_hat`` (2n,).
    estimator, predictor : ParameterEstimator, SensitivityPredictor
        The estimate and the predictor's state, after a run what the last sample left on either
        backend (:meth:`native_state_names`).
    """

    NATIVE_STATE = ("u", "_A", "_x_hat", "_P_diag")  # the law's own state, beside its parts'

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
        freeze_while_clipped: bool = True,
        clipped_torque: str | None = None,
        torque_limits_Nm=None,
        project: bool = True,
    ) -> None:
        if kp_per_s2 is None or kd_per_s is None:
            g = bandwidth_gains(model_robot, bandwidth_rad_s, damping_ratio, q_design_rad)
            kp_per_s2 = g["kp_per_s2"] if kp_per_s2 is None else kp_per_s2
            kd_per_s = g["kd_per_s"] if kd_per_s is None else kd_per_s
        if estimator.p != parameter_map.p:
            raise ConfigError(
                "estimator.theta0", f"has {estimator.p} entries, the parameterization {parameter_map.p}"
            )
        n = model_robot.n
        self.robot = model_robot
        self.parameter_map = parameter_map
        self.estimator = estimator
        self.kp = positive_gains("controller.kp_per_s2", kp_per_s2, n)
        self.kd = positive_gains("controller.kd_per_s", kd_per_s, n)
        self.predictor = SensitivityPredictor(
            n,
            parameter_map.p,
            mode=mode,
            K1=positive_gains("controller.K1", K1, n),
            K2_times_T=positive_gains("controller.K2_times_T", K2_times_T, n),
            prediction=prediction,
        )
        self.mode, self.prediction = mode, prediction
        self.clipped_torque = clipped_torque or ("freeze" if freeze_while_clipped else "ignore")
        if self.clipped_torque not in ("freeze", "applied", "ignore"):
            raise ConfigError(
                "estimator.clipped_torque", f"must be freeze, applied or ignore, got {clipped_torque!r}"
            )
        self.freeze_while_clipped = self.clipped_torque == "freeze"
        self.torque_limits_Nm = None
        if self.clipped_torque == "applied" and torque_limits_Nm is not None:
            self.torque_limits_Nm = np.asarray(torque_limits_Nm, dtype=float).reshape(model_robot.n)
        # The estimate is kept physical: a negative mass makes M_hat indefinite and the computed
        # torque non-finite. That is how the first "applied" try diverged, and how 0.4 % of the
        # runs of `adaptarm bench --montecarlo` did without any torque limit (the mass estimate
        # fell from 1.4 to -0.44 kg in 30 ms, then M_hat's Cholesky failed). For the mass map the
        # set {m >= 0} keeps M_hat >= M_bare > 0 exactly, so it is projected always; for the
        # other maps PD needs the whole pseudo-inertia, and the clip of PhysicalProjection,
        # applied from a zero start, throws the estimate off (mass 415 kg in 7 samples on
        # puma560, full map), so they are projected only under "applied".
        self._physical = None
        if (project and parameter_map.kind == "mass") or self.torque_limits_Nm is not None:
            self._physical = PhysicalProjection(parameter_map)
        self.K1, self.K2T = self.predictor.K1, self.predictor.K2T
        self.name = name or f"egeland_{'pv' if mode == 'position_velocity' else 'p'}"
        self.signals: dict[str, np.ndarray] = {}

    def native_state_names(self) -> tuple[str, ...]:
        """The estimator's state, the predictor's and the law's (``u``, ``M_hat^-1 Y_theta``, logs)."""
        return self.nested_state_names("estimator") + self.nested_state_names("predictor") + self.NATIVE_STATE

    def _native_state_loaded(self) -> None:
        self.reg.set_theta(self.estimator.theta)  # the model the last sample's torque came from

    def native_args(self) -> dict:
        """The keyword arguments of the C++ twin ``adaptarm_native.EgelandAdaptiveCT``: the
        regressor, the estimator's configuration (RPEM or RLS, after ``reset(n)``), the
        predictor's mode and gains (:class:`SensitivityPredictor`), the law's gains and what the
        estimator learns from a clipped torque (``freeze_while_clipped``; ``torque_limits_Nm``,
        empty unless ``"applied"``) and whether it projects the estimate (``project``)."""
        applied = self.torque_limits_Nm is not None
        return {
            **regressor_native_args(self.robot, self.parameter_map),
            **self.estimator.native_args(self.robot.n),
            "position_velocity": self.mode == "position_velocity",
            "exact_prediction": self.prediction == "exact",
            "kp": self.kp,
            "kd": self.kd,
            "K1": self.K1,
            "K2_times_T": self.K2T,
            "name": self.name,
            "freeze_while_clipped": bool(self.freeze_while_clipped),
            "torque_limits_Nm": self.torque_limits_Nm.copy() if applied else np.zeros(0),
            "project_inertia": applied and self.parameter_map.kind == "full",
            "project": self._physical is not None,
        }

    # ------------------------------------------------------------------ lifecycle
    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None:
        r = self.robot
        n, p = r.n, self.parameter_map.p
        if self.mode == "position_velocity" and measurement.qd is None:
            raise ConfigError(
                "measurement.mode", "controller mode position_velocity needs velocity measurements"
            )
        self.T = float(sample_period_s)
        self.reg = PayloadRegressor(r, self.parameter_map)  # private model tracks theta_hat
        self.estimator.reset(n)
        q0 = np.array(measurement.q, dtype=float)
        qd0 = np.zeros(n) if measurement.qd is None else np.array(measurement.qd, dtype=float)
        self.predictor.reset(q0, qd0, self.T)
        self.u = np.zeros(n)
        self._A = np.zeros((n, p))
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
        est, pred = self.estimator, self.predictor
        eps, psi = pred.error(measurement)  # (16) and (20), or (22) and (24)
        if not (measurement.torque_clipped and self.freeze_while_clipped):
            est.update(eps, psi)
            if self._physical is not None:  # M_hat must stay positive definite
                self._physical(est.theta)
        x1, x2 = pred.correct(measurement)  # (17) or (21)
        theta, u = est.theta, self.u
        # (18): u = qdd_r - G1 (q_r - xhat1) ... with G1 = -Kp, G2 = -Kd
        np.subtract(reference.q, x1, out=u)
        u *= self.kp
        u += self.kd * (reference.qd - x2)
        u += reference.qdd

        # One regressor call gives both tau_hat = Y pi_hat and Y_theta; one Cholesky of M_hat.
        reg = self.reg
        tau, y_theta = reg.torque_and_regressor(x1, x2, u, theta)
        lim = self.torque_limits_Nm
        if lim is not None and np.any(np.abs(tau) > lim):  # "applied": predict with the clipped torque
            u_a = (
                u + reg.solve_mass(x1, (np.clip(tau, -lim, lim) - tau)[:, None], np.zeros((len(u), 1)))[:, 0]
            )
            pred.propagate(u_a, reg.solve_mass(x1, reg.Y_theta(x1, x2, u_a), self._A))
        else:
            pred.propagate(u, reg.solve_mass(x1, y_theta, self._A))  # (14), (19) or (23)

        self._x_hat[: len(x1)] = x1
        self._x_hat[len(x1) :] = x2
        if self._cov is not None:
            np.copyto(self._P_diag, np.diagonal(self._cov))
        return tau


@dataclass(frozen=True)
class EgelandConfig(LoopConfig):
    """``type = "egeland"``: adaptive computed torque with a recursive load estimate (Egeland 1987)."""

    ESTIMATORS: ClassVar[tuple[str, ...]] = ("rpem", "rls")  # [estimator] types it takes, default first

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
    from adaptarm.base.errors import ConfigError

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
        clipped_torque=ctx.scenario.estimator.clipped_torque_mode(DEFAULT_CLIPPED_TORQUE),
        torque_limits_Nm=ctx.robot.torque_limits_Nm
        if ctx.scenario.simulation.torque_limits == "clip"
        else None,
        project=ctx.scenario.estimator.project,
        **joint_space_gains(ctx, cfg),
    )
