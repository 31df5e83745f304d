"""Build a :class:`Robot` from a URDF file with ``pinocchio.buildModelFromUrdf``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import ConfigError
from .robot import Robot, check_link_inertias


def from_urdf(
    path: str | Path,
    *,
    tool_frame: str | None = None,
    name: str | None = None,
    torque_limits_Nm=None,
    rated_payload_kg: float = 0.0,
) -> Robot:
    """Load a serial arm from URDF.

    Parameters
    ----------
    path : path-like
        The URDF file.
    tool_frame : str, optional
        Name of the link or frame where payloads attach (default: the last joint's child).
    torque_limits_Nm : array_like, optional
        Overrides the URDF ``effort`` limits (needed when the URDF gives none).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError("robot.urdf", f"file not found: {path}")
    try:
        model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError("robot.urdf", f"cannot parse {path.name}: {first}") from None
    if model.nv == 0:
        raise ConfigError("robot.urdf", f"{path.name} has no movable joints")
    if model.nq != model.nv:
        raise ConfigError("robot.urdf", "only revolute and prismatic joints are supported")
    if tool_frame is None:
        joint_id = model.njoints - 1
        placement = pin.SE3.Identity()
    else:
        if not model.existFrame(tool_frame):
            raise ConfigError("robot.tool_frame", f"no frame named {tool_frame!r} in {path.name}")
        frame = model.frames[model.getFrameId(tool_frame)]
        joint_id, placement = frame.parentJoint, frame.placement
        if joint_id == 0:
            raise ConfigError("robot.tool_frame", f"{tool_frame!r} is fixed to the base")
    lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    lo = np.where(np.isfinite(lo) & (lo < hi), lo, -np.pi)
    hi = np.where(np.isfinite(hi) & (lo < hi), hi, np.pi)
    tau = np.array(model.effortLimit) if torque_limits_Nm is None else np.asarray(torque_limits_Nm, float)
    if tau.shape != (model.nv,) or np.any(~np.isfinite(tau)) or np.any(tau <= 0):
        raise ConfigError("robot.torque_limits_Nm", "URDF effort limits missing or not positive; give them")
    check_link_inertias(model, path.name)
    return Robot(
        name=name or model.name or path.stem,
        model=model,
        tool_joint_id=int(joint_id),
        tool_placement=placement,
        position_limits_rad=np.column_stack([lo, hi]),
        torque_limits_Nm=tau,
        poses={"zero": np.zeros(model.nv)},
        rated_payload_kg=rated_payload_kg,
        description=f"URDF {path.name}",
    )
