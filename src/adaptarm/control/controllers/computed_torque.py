"""Computed torque with a fixed model (Egeland 1987, eq. 2).

``tau = M(q) u + C(q, qd) qd + g(q) = RNEA(q, qd, u)`` with ``u = qdd_r + Kp e + Kd e'`` and
``e = q_r - q``. The model is the controller's own :class:`~adaptarm.model.robots.Robot`: give it
the bare robot for the *nominal* baseline, or ``plant.with_payload(true_payload)`` for the
*oracle*. Egeland's ``G1 = -Kp``, ``G2 = -Kd``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from adaptarm.base.schema import key
from adaptarm.control.controllers.base import FixedGainLaw, Measurement, ReferenceSample, velocity_source
from adaptarm.control.controllers.config import KD_PER_S, KP_PER_S2, DesignLoadConfig, design_load_gains

__all__ = ["ComputedTorque", "ComputedTorqueConfig", "ComputedTorqueOracleConfig", "from_config"]


class ComputedTorque(FixedGainLaw):
    """Computed-torque control on a fixed model.

    Gains ``kp_per_s2``, ``kd_per_s`` (float or (n,), > 0) of the linearised loop; the other
    arguments are :class:`~adaptarm.control.controllers.base.FixedGainLaw`'s. ``model_robot`` is the
    controller's model of the arm (it may carry a wrong payload).
    """

    GAIN_KEYS = ("kp_per_s2", "kd_per_s")
    DEFAULT_NAME = "computed_torque"
    NATIVE_STATE = ("u",)

    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None:
        super().reset(t_s, measurement, sample_period_s)
        self.u = np.zeros(self.robot.n)
        self.signals = {"u": self.u}

    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        q = measurement.q
        qd = velocity_source(measurement, self.velocity_filter)
        u = self.u
        np.subtract(reference.q, q, out=u)
        u *= self.kp
        u += reference.qdd
        u += self.kd * (reference.qd - qd)
        return pin.rnea(self.model, self.data, q, qd, u)


@dataclass(frozen=True)
class ComputedTorqueConfig(DesignLoadConfig):
    """``type = "computed_torque"``: computed torque on a fixed model of the payload."""

    type: str = key("computed_torque", "str", "", "Controller type.")
    model_payload_mass_kg: float = key(
        0.0, "float", "kg", "Point load (at payload.com_m) the fixed model assumes.", min_value=0.0
    )
    kp_per_s2: float = key(**KP_PER_S2)
    kd_per_s: float = key(**KD_PER_S)


@dataclass(frozen=True)
class ComputedTorqueOracleConfig(DesignLoadConfig):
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
        **design_load_gains(ctx, cfg),
    )
