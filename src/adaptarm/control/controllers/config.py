"""The keys every controller's ``Config`` shares; each controller module extends them.

A controller's ``Config`` is a frozen dataclass of typed keys (:func:`adaptarm.base.schema.key`):
the single source of its defaults, parsed from a scenario's ``[controller]`` table once its
``type`` has picked the class (:mod:`adaptarm.scenario.registry`). A key the chosen type lacks is an
error that names the type and its keys.
"""

from __future__ import annotations

from dataclasses import dataclass

from adaptarm.base.schema import key

__all__ = [
    "ControllerConfig",
    "design_load_gains",
    "DesignLoadConfig",
    "joint_space_gains",
    "KD_PER_S",
    "KP_PER_S2",
    "LoopConfig",
]


@dataclass(frozen=True)
class ControllerConfig:
    """Keys of every controller."""

    type: str = key("computed_torque", "str", "", "Controller type (see `adaptarm.scenario.registry`).")
    velocity_filter_cutoff_hz: float = key(
        50.0, "float", "Hz", "Velocity from positions (when not measured): low-pass cut-off.", min_value=0.0
    )
    q_design_deg: list = key(
        [],
        "vector",
        "deg",
        "Configuration whose inertia M(q_design) scales the gains (Kim-Shin: K_y, K_r; default: midway start-target).",
    )


@dataclass(frozen=True)
class LoopConfig(ControllerConfig):
    """Keys of controllers whose gains follow from a loop bandwidth (docs/robots.md)."""

    bandwidth_rad_s: float = key(
        20.0,
        "floats",
        "rad/s",
        "Loop bandwidth w: every gain key left unset follows from it, damping_ratio and the inertia "
        "M_ii(q_design) (docs/robots.md, 'Gains that fit the arm').",
    )
    damping_ratio: float = key(1.0, "floats", "", "Damping ratio zeta of the loop-bandwidth form.")


@dataclass(frozen=True)
class DesignLoadConfig(LoopConfig):
    """Keys of the loops on a fixed model of the payload (computed torque, PD + gravity, Slotine-Li)."""

    design_load_kg: float = key(
        None,
        "float",
        "kg",
        "Point load at the tool frame the default gains are designed to carry at bandwidth_rad_s "
        "(higher bandwidth when lighter; derivative gains capped by the sample period); unset: the "
        "robot's rated payload (0 for a robot without one); 0: the bare robot, as in the papers.",
        optional=True,
        min_value=0.0,
        max_value=1e4,
    )


def design_load_gains(ctx, cfg: DesignLoadConfig) -> dict:
    """:func:`joint_space_gains` plus the design load and the sample period that caps the gains."""
    load = cfg.design_load_kg
    if load is None:
        load = float(ctx.robot.rated_payload_kg or 0.0)
    return joint_space_gains(ctx, cfg) | {
        "design_load_kg": load,
        "sample_period_s": ctx.scenario.simulation.sample_period_s,
    }


def joint_space_gains(ctx, cfg: LoopConfig) -> dict:
    """The loop-bandwidth arguments every :class:`LoopConfig` controller takes."""
    return {
        "bandwidth_rad_s": cfg.bandwidth_rad_s,
        "damping_ratio": cfg.damping_ratio,
        "q_design_rad": ctx.design_pose(),
    }


KP_PER_S2 = dict(
    default=None,
    kind="floats",
    unit="1/s^2",
    doc="Position gain of the linearised loop (computed torque, Egeland: G1 = -kp, Craig); unset: w^2.",
    optional=True,
)
KD_PER_S = dict(
    default=None,
    kind="floats",
    unit="1/s",
    doc="Velocity gain of the linearised loop (Egeland: G2 = -kd); unset: 2 zeta w.",
    optional=True,
)
