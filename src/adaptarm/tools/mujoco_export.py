"""Export a :class:`~adaptarm.model.robots.Robot` to MJCF, for cross-checks against MuJoCo.

Each Pinocchio joint becomes a MuJoCo body with a hinge about its local z axis, placed by
the joint placement; the body's inertial element is Pinocchio's inertia (mass, centre of
mass and rotational inertia about it). Contacts are disabled, the integrator is RK4 and
rotor inertia becomes the joint's ``armature``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots import Robot

__all__ = ["to_mjcf"]


def _fmt(v) -> str:
    return " ".join(f"{x:.17g}" for x in np.ravel(v))


def to_mjcf(robot: Robot, *, timestep_s: float = 1e-3) -> str:
    """MJCF text for the robot (payload included); only revolute-z serial chains."""
    model = robot.model
    for j in range(1, model.njoints):
        if model.joints[j].shortname() != "JointModelRZ":
            raise ConfigError(
                "robot",
                f"MJCF export supports revolute-z joints only, joint {j} is {model.joints[j].shortname()}",
            )
        if model.parents[j] != j - 1:
            raise ConfigError("robot", "MJCF export supports serial chains only")
    g = np.asarray(model.gravity.linear)
    parts = [
        f'<mujoco model="{robot.name}">',
        f'  <option timestep="{timestep_s:.17g}" integrator="RK4" gravity="{_fmt(g)}">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <worldbody>",
    ]
    indent = "    "
    for j in range(1, model.njoints):
        X = model.jointPlacements[j]
        quat = pin.Quaternion(X.rotation)
        inertia = model.inertias[j]
        I = np.asarray(inertia.inertia)
        full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        parts.append(
            f'{indent}<body name="{model.names[j]}_body" pos="{_fmt(X.translation)}" '
            f'quat="{_fmt([quat.w, quat.x, quat.y, quat.z])}">'
        )
        parts.append(
            f'{indent}  <joint name="{model.names[j]}" type="hinge" axis="0 0 1" '
            f'armature="{model.armature[j - 1]:.17g}" damping="0" limited="false"/>'
        )
        parts.append(
            f'{indent}  <inertial pos="{_fmt(inertia.lever)}" mass="{inertia.mass:.17g}" fullinertia="{_fmt(full)}"/>'
        )
        indent += "  "
    for _ in range(1, model.njoints):
        indent = indent[:-2]
        parts.append(f"{indent}</body>")
    parts += ["  </worldbody>", "</mujoco>"]
    return "\n".join(parts)
