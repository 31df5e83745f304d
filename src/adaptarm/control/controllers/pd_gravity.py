"""PD control plus gravity compensation from the nominal model.

``tau = Kp e + Kd e' + g(q)``, with ``g`` from the controller's own robot model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from adaptarm.base.schema import key
from adaptarm.control.controllers.base import FixedGainLaw, Measurement, ReferenceSample, velocity_source
from adaptarm.control.controllers.config import DesignLoadConfig, design_load_gains

__all__ = ["from_config", "PDGravity", "PDGravityConfig"]


class PDGravity(FixedGainLaw):
    """PD plus gravity.

    Gains ``kp_Nm_per_rad``, ``kd_Nms_per_rad`` (float or (n,), > 0): joint stiffness and
    damping; the other arguments are :class:`~adaptarm.control.controllers.base.FixedGainLaw`'s.
    ``model_robot`` supplies the gravity model (normally the bare robot).
    """

    GAIN_KEYS = ("kp_Nm_per_rad", "kd_Nms_per_rad")
    DEFAULT_NAME = "pd_gravity"
    NATIVE_STATE = ("tau",)

    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        q = measurement.q
        qd = velocity_source(measurement, self.velocity_filter)
        tau = self.tau
        np.subtract(reference.q, q, out=tau)
        tau *= self.kp
        tau += self.kd * (reference.qd - qd)
        tau += pin.computeGeneralizedGravity(self.model, self.data, q)
        return tau


@dataclass(frozen=True)
class PDGravityConfig(DesignLoadConfig):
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
        **design_load_gains(ctx, cfg),
    )
