"""PD control plus gravity compensation from the nominal model.

``tau = Kp e + Kd e' + g(q)``, with ``g`` from the controller's own robot model.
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
from .config import LoopConfig, joint_space_gains


class PDGravity:
    """PD plus gravity.

    Parameters
    ----------
    model_robot : Robot
        Supplies the gravity model (normally the bare robot).
    kp_Nm_per_rad, kd_Nms_per_rad : float or array_like (n,)
        Joint-space stiffness and damping, > 0.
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
        kp_Nm_per_rad=None,
        kd_Nms_per_rad=None,
        name: str = "pd_gravity",
        velocity_filter_cutoff_hz: float = 50.0,
        bandwidth_rad_s=None,
        damping_ratio=None,
        q_design_rad=None,
    ) -> None:
        self.robot = model_robot
        self.name = name
        given = {"kp_Nm_per_rad": kp_Nm_per_rad, "kd_Nms_per_rad": kd_Nms_per_rad}
        g = loop_gains(model_robot, given, bandwidth_rad_s, damping_ratio, q_design_rad)
        self.kp, self.kd = g["kp_Nm_per_rad"], g["kd_Nms_per_rad"]
        self._vel = VelocityFromPosition(velocity_filter_cutoff_hz)
        self.signals: dict[str, np.ndarray] = {}

    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None:
        self.model = self.robot.model
        self.data = self.model.createData()
        self.tau = np.zeros(self.robot.n)
        self._vel.reset(measurement.q, sample_period_s)

    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        q = measurement.q
        qd = velocity_source(measurement, self._vel)
        tau = self.tau
        np.subtract(reference.q, q, out=tau)
        tau *= self.kp
        tau += self.kd * (reference.qd - qd)
        tau += pin.computeGeneralizedGravity(self.model, self.data, q)
        return tau


@dataclass(frozen=True)
class PDGravityConfig(LoopConfig):
    """``type = "pd_gravity"``: PD plus gravity compensation on a fixed model."""

    type: str = key("pd_gravity", "str", "", "Controller type.")
    model_payload_mass_kg: float = key(
        0.0, "float", "kg", "Point load (at payload.com_m) the gravity model assumes.", min_value=0.0
    )
    kp_Nm_per_rad: float = key(
        None, "floats", "N m/rad", "Stiffness; unset: w^2 M_ii(q_design).", optional=True
    )
    kd_Nms_per_rad: float = key(
        None, "floats", "N m s/rad", "Damping; unset: 2 zeta w M_ii(q_design).", optional=True
    )


def from_config(ctx, cfg: PDGravityConfig) -> PDGravity:
    """Build from a scenario."""
    return PDGravity(
        ctx.model_with_point_load(cfg.model_payload_mass_kg),
        kp_Nm_per_rad=cfg.kp_Nm_per_rad,
        kd_Nms_per_rad=cfg.kd_Nms_per_rad,
        velocity_filter_cutoff_hz=cfg.velocity_filter_cutoff_hz,
        **joint_space_gains(ctx, cfg),
    )
