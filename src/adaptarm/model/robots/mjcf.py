"""Build a Pinocchio model from an MJCF (MuJoCo XML) file, with its actuator limits.

Pinocchio's ``buildModelFromMJCF`` reads the bodies, joints (MJCF's ``<compiler angle>``
respected), inertias (from ``<inertial>`` or the geoms), and each joint's ``armature``,
``damping`` and ``frictionloss`` into ``model.armature``, ``model.damping`` and
``model.friction`` (the rotor inertia is then part of ``M(q)``; damping and frictionloss fill
the ``viscous_coulomb`` friction model). It does not read the actuators: the joint torque
limits come from MuJoCo's own compiler (``mujoco.MjModel``), per joint

``tau_max = max(|gear| * max|forcerange|)`` over the actuators driving the joint (those with
``forcelimited``), else the joint's ``actuatorfrcrange``, else, for a ``motor`` (fixed gain,
no bias) with ``ctrlrange``, ``|gear * gain| * max|ctrlrange|``.

Named ``<keyframe>`` poses become the robot's named poses (a ``home`` key is the home pose).
A joint without any of these has no effort limit (``robot.torque_limits_Nm`` must give it).
Without the ``mujoco`` package (extra ``mujoco``) no limit is read, and ``inspect`` says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots.urdf import UrdfInfo, info_from_model

__all__ = ["is_mjcf", "load_mjcf_model", "mjcf_keyframes", "mjcf_torque_limits"]


def is_mjcf(path: Path, head: str) -> bool:
    """An ``.mjcf`` file, or an ``.xml`` file whose root element is ``<mujoco>``."""
    return path.suffix.lower() == ".mjcf" or (path.suffix.lower() == ".xml" and "<mujoco" in head)


def _motor_limit(m, a: int) -> float:
    fixed_gain = int(m.actuator_gaintype[a]) == 0 and int(m.actuator_biastype[a]) == 0
    if fixed_gain and m.actuator_ctrllimited[a]:
        return abs(m.actuator_gear[a, 0] * m.actuator_gainprm[a, 0]) * np.abs(m.actuator_ctrlrange[a]).max()
    return 0.0


def _compiled(path: Path):
    """MuJoCo's compiled model of ``path``, or ``None`` without the ``mujoco`` package."""
    try:
        import mujoco
    except ImportError:
        return None
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:  # mujoco raises ValueError with the compiler's message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError("robot.urdf", f"MuJoCo cannot compile {path.name}: {first}") from None


def mjcf_keyframes(m, joint_names: list[str]) -> dict[str, np.ndarray]:
    """Named ``<keyframe><key qpos>`` poses, in the order of ``joint_names`` [rad or m]."""
    import mujoco

    adr = [int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]) for n in joint_names]
    out = {}
    for k in range(m.nkey):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_KEY, k)
        if name:
            out[name] = np.array([m.key_qpos[k, a] for a in adr])
    return out


def mjcf_torque_limits(path: Path, joint_names: list[str], m=None) -> tuple[np.ndarray, str]:
    """Per-joint torque limits [N m] from MuJoCo's compiled model (0 where none), and a note."""
    m = _compiled(path) if m is None else m
    if m is None:
        return np.zeros(len(joint_names)), "mujoco is not installed: no actuator limits read"
    import mujoco

    out = np.zeros(len(joint_names))
    for i, name in enumerate(joint_names):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            continue
        if m.jnt_actfrclimited[jid]:
            out[i] = np.abs(m.jnt_actfrcrange[jid]).max()
        for a in range(m.nu):
            if int(m.actuator_trntype[a]) != 0 or int(m.actuator_trnid[a, 0]) != jid:
                continue
            if m.actuator_forcelimited[a]:
                limit = abs(m.actuator_gear[a, 0]) * np.abs(m.actuator_forcerange[a]).max()
            else:
                limit = _motor_limit(m, a)
            if limit > 0:
                out[i] = min(out[i], limit) if out[i] > 0 else limit
    return out, "torque limits from the MJCF actuators (forcerange x gear)"


def load_mjcf_model(path: Path) -> tuple[pin.Model, UrdfInfo, list[str], dict[str, np.ndarray]]:
    """Pinocchio model (effort limits from the actuators), the link/joint facts, notes and keyframes."""
    try:
        model = pin.buildModelFromMJCF(str(path))
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError("robot.urdf", f"cannot parse {path.name}: {first}") from None
    for j in range(1, model.njoints):
        if model.joints[j].nq != 1 or model.joints[j].nv != 1:
            raise ConfigError(
                "robot.urdf",
                f"{path.name}: joint {model.names[j]!r} ({model.joints[j].shortname()}) is not a hinge or "
                "slide joint; adaptarm simulates fixed-base serial arms (remove free/ball joints)",
            )
    names = [model.names[j] for j in range(1, model.njoints)]
    compiled = _compiled(path)
    tau, note = mjcf_torque_limits(path, names, compiled)
    keys = mjcf_keyframes(compiled, names) if compiled is not None else {}
    for j in range(1, model.njoints):
        model.effortLimit[model.joints[j].idx_v] = tau[j - 1]
    notes = [note]
    if np.any(model.armature):
        notes.append(f"armature (rotor inertia) from the MJCF: {np.round(model.armature, 6).tolist()} kg m^2")
    if keys:
        notes.append(f"named poses from the MJCF keyframes: {', '.join(keys)}")
    return model, info_from_model(model, path.name), notes, keys
