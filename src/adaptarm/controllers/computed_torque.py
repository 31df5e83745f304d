"""Computed torque with a fixed model (Egeland 1987, eq. 2).

``tau = M(q) u + C(q, qd) qd + g(q) = RNEA(q, qd, u)`` with ``u = qdd_r + Kp e + Kd e'`` and
``e = q_r - q``. The model is the controller's own :class:`~adaptarm.robots.Robot`: give it
the bare robot for the *nominal* baseline, or ``plant.with_payload(true_payload)`` for the
*oracle*. Egeland's ``G1 = -Kp``, ``G2 = -Kd``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..robots import Robot
from ..schema import key
from .base import (
    Measurement,
    ReferenceSample,
    VelocityFromPosition,
    loop_gains,
    velocity_source,
)
from .config import KD_PER_S, KP_PER_S2, LoopConfig, joint_space_gains


class ComputedTorque:
    """Computed-torque control on a fixed model.

    Parameters
    ----------
    model_robot : Robot
        The controller's model of the arm (may carry a wrong payload).
    kp_per_s2, kd_per_s : float or array_like (n,)
        Position and velocity gains of the linearised loop, both > 0.
    name : str
        Label in results and leaderboards.
    bandwidth_rad_s, damping_ratio : float or (n,), optional
        Loop-bandwidth form: every gain left as ``None`` follows from them
        (:func:`~adaptarm.controllers.base.bandwidth_gains`; defaults 20 rad/s and 1).
    q_design_rad : (n,), optional
        Pose whose inertia ``M_ii`` scales torque gains (default: the robot's home pose).
    """

    def __init__(
        self,
        model_robot: Robot,
        *,
        kp_per_s2=None,
        kd_per_s=None,
        name: str = "computed_torque",
        velocity_filter_cutoff_hz: float = 50.0,
        bandwidth_rad_s=None,
        damping_ratio=None,
        q_design_rad=None,
    ) -> None:
        self.robot = model_robot
        self.name = name
        g = loop_gains(
            model_robot,
            {"kp_per_s2": kp_per_s2, "kd_per_s": kd_per_s},
            bandwidth_rad_s,
            damping_ratio,
            q_design_rad,
        )
        self.kp, self.kd = g["kp_per_s2"], g["kd_per_s"]
        self._vel = VelocityFromPosition(velocity_filter_cutoff_hz)
        self.signals: dict[str, np.ndarray] = {}

    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None:
        self.model = self.robot.model
        self.data = self.model.createData()
        self.u = np.zeros(self.robot.n)
        self._vel.reset(measurement.q, sample_period_s)
        self.signals = {"u": self.u}

    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        q = measurement.q
        qd = velocity_source(measurement, self._vel)
        u = self.u
        np.subtract(reference.q, q, out=u)
        u *= self.kp
        u += reference.qdd
        u += self.kd * (reference.qd - qd)
        return pin.rnea(self.model, self.data, q, qd, u)


@dataclass(frozen=True)
class ComputedTorqueConfig(LoopConfig):
    """``type = "computed_torque"``: computed torque on a fixed model of the payload."""

    type: str = key("computed_torque", "str", "", "Controller type.")
    model_payload_mass_kg: float = key(
        0.0, "float", "kg", "Point load (at payload.com_m) the fixed model assumes.", min_value=0.0
    )
    kp_per_s2: float = key(**KP_PER_S2)
    kd_per_s: float = key(**KD_PER_S)


@dataclass(frozen=True)
class ComputedTorqueOracleConfig(LoopConfig):
    """``type = "computed_torque_oracle"``: computed torque on the true plant (a lower bound)."""

    type: str = key("computed_torque_oracle", "str", "", "Controller type.")
    kp_per_s2: float = key(**KP_PER_S2)
    kd_per_s: float = key(**KD_PER_S)


def from_config(ctx, cfg: ComputedTorqueConfig | ComputedTorqueOracleConfig) -> ComputedTorque:
    """Build from a scenario: the oracle's model is the true plant, the other's a fixed point load."""
    if isinstance(cfg, ComputedTorqueOracleConfig):
        model = ctx.plant
    else:
        model = ctx.model_with_point_load(cfg.model_payload_mass_kg)
    return ComputedTorque(
        model,
        kp_per_s2=cfg.kp_per_s2,
        kd_per_s=cfg.kd_per_s,
        name=cfg.type,
        velocity_filter_cutoff_hz=cfg.velocity_filter_cutoff_hz,
        **joint_space_gains(ctx, cfg),
    )
