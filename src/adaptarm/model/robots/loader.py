"""One loader for robot files, chosen by file type: URDF, xacro, MJCF and SDF.

=========================  ==================================================================
file                       read by
=========================  ==================================================================
``*.urdf``                 Pinocchio's URDF parser (:mod:`adaptarm.model.robots.urdf`)
``*.xacro``                ``xacrodoc`` to URDF, then as a URDF (:mod:`.xacro_files`)
``*.mjcf``, ``<mujoco>``   Pinocchio's ``buildModelFromMJCF`` plus MuJoCo's actuator limits
                           (:mod:`.mjcf`)
``*.sdf``                  Pinocchio's SDF parser when built with SDFormat, else adaptarm's
                           SDF-to-URDF translation (a serial arm's subset), then as a URDF
                           (:mod:`.sdf`)
=========================  ==================================================================

Every format goes through the same checks before a :class:`Robot` exists: joint types and
limits, inertials, effort limits, the tool frame, and two that make a model impossible to
simulate, refused with the links or joints named:

* a link moved by a joint whose rigid body (the link and its fixed children) has no
  ``<inertial>`` at all (ABB's IRB 140 of rtb-data);
* a singular joint-space inertia matrix ``M(q_home)`` (Featherstone 2008, ch. 6, CRBA; the
  forward dynamics ``qdd = M^-1 (tau - h)`` needs ``M`` positive definite): a zero joint axis,
  or a massless tip with no rotor inertia. The joints named are those of the eigenvectors of
  the eigenvalues below ``1e-10 * lambda_max``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots.friction import FrictionModel
from adaptarm.model.robots.mjcf import is_mjcf, load_mjcf_model
from adaptarm.model.robots.robot import MAX_COORDINATES, Robot, check_link_inertias
from adaptarm.model.robots.sdf import load_sdf_model, load_translated_sdf, sdf_supported
from adaptarm.model.robots.urdf import (
    UrdfInfo,
    default_tool_frame,
    finish_model,
    home_pose,
    joint_limits,
    load_urdf_model,
    lock_joints,
    tool_frame_candidates,
)
from adaptarm.model.robots.xacro_files import expand_xacro, is_xacro

__all__ = [
    "file_format",
    "from_file",
    "LoadedModel",
    "load_robot_model",
    "simulability_problem",
    "SINGULAR_RTOL",
]

SINGULAR_RTOL = 1e-10


@dataclass
class LoadedModel:
    """A robot file's Pinocchio model and the facts the model does not keep."""

    model: pin.Model
    info: UrdfInfo
    continuous: set[str]
    format: str  # urdf, xacro, mjcf, sdf
    notes: list[str] = field(default_factory=list)
    poses: dict[str, np.ndarray] = field(default_factory=dict)  # named poses of the file (MJCF keyframes)

    @property
    def urdf_based(self) -> bool:
        """Whether the model was built from URDF XML (URDF, xacro, translated SDF): ``info`` is the file's."""
        return self.format in ("urdf", "xacro") or (self.format == "sdf" and not sdf_supported())

    def named_poses(self, limits: np.ndarray) -> dict[str, np.ndarray]:
        """``home`` (the file's, else :func:`home_pose`), ``zero`` when inside the limits, the file's poses.

        A pose of the file outside the limits (or of another length, after locking) is dropped.
        """
        lo, hi = limits[:, 0], limits[:, 1]
        inside = lambda q: q.shape == lo.shape and bool(np.all((q >= lo - 1e-9) & (q <= hi + 1e-9)))  # noqa: E731
        own = {k: np.asarray(q, float) for k, q in self.poses.items() if inside(np.asarray(q, float))}
        home = own.pop("home", home_pose(limits))
        zero = np.zeros(len(lo))
        return {"home": home, **({"zero": zero} if inside(zero) and "zero" not in own else {}), **own}


def file_format(path: Path) -> str:
    """``urdf``, ``xacro``, ``mjcf`` or ``sdf`` from the name (``.xml``: from the root element)."""
    if is_xacro(path):
        return "xacro"
    suffix = path.suffix.lower()
    if suffix == ".urdf":
        return "urdf"
    if suffix == ".sdf":
        return "sdf"
    if suffix in (".mjcf", ".xml"):
        head = path.read_text(encoding="utf-8", errors="replace")[:4096] if path.is_file() else ""
        if is_mjcf(path, head):
            return "mjcf"
        if "<robot" in head:
            return "urdf"
        if "<sdf" in head:
            return "sdf"
    raise ConfigError(
        "robot.urdf",
        f"{path.name}: unknown robot file type {suffix or '(none)'!r}; adaptarm reads .urdf, .xacro, "
        ".mjcf or MuJoCo .xml, and .sdf",
    )


def load_robot_model(
    path: str | Path,
    *,
    locked_joints: Mapping[str, float] | None = None,
    gravity_m_s2: float | None = None,
    package_dirs: Mapping[str, str | Path] | None = None,
    xacro_args: Mapping[str, object] | None = None,
) -> LoadedModel:
    """Read any supported robot file (see the module doc), lock joints, set gravity."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("robot.urdf", f"file not found: {path}")
    kind = file_format(path)
    if kind in ("urdf", "xacro"):
        text = expand_xacro(path, package_dirs=package_dirs, args=xacro_args) if kind == "xacro" else None
        model, info, continuous = load_urdf_model(
            path, locked_joints=locked_joints, gravity_m_s2=gravity_m_s2, text=text
        )
        return LoadedModel(model, info, continuous, kind, list(info.notes))
    if kind == "sdf" and not sdf_supported():
        model, info, continuous = load_translated_sdf(
            path, locked_joints=locked_joints, gravity_m_s2=gravity_m_s2
        )
        return LoadedModel(model, info, continuous, kind, list(info.notes))
    model, info, notes, poses = load_mjcf_model(path) if kind == "mjcf" else load_sdf_model(path)
    if locked_joints:
        keep = [model.names[j] not in locked_joints for j in range(1, model.njoints)]
        poses = {k: q[np.array(keep)] for k, q in poses.items()}
        model = lock_joints(model, locked_joints, path.name)
    finish_model(model, path.name, gravity_m_s2)
    return LoadedModel(model, info, set(), kind, notes, poses)


def simulability_problem(loaded: LoadedModel, q: np.ndarray) -> str | None:
    """Why the model cannot be simulated (one line naming links or joints), or ``None``."""
    model, info = loaded.model, loaded.info
    body: dict[int, list[str]] = {}  # joint -> the links of its rigid body (fixed children merged)
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.name in info.links:
            body.setdefault(int(f.parentJoint), []).append(f.name)
    missing = []
    for j in range(1, model.njoints):
        joint = info.joints.get(model.names[j])
        links = body.get(j, [])
        if model.joints[j].nv > 0 and joint is not None and links:
            if all(info.links[link].mass_kg is None for link in links):
                missing.append(joint.child)
    if missing:
        return (
            f"{info.file}: link{'s' if len(missing) > 1 else ''} {', '.join(missing)} moved by a joint "
            "ha{} no <inertial>; the file cannot be simulated (add the inertials, or lock those joints)".format(
                "ve" if len(missing) > 1 else "s"
            )
        )
    if model.nv > MAX_COORDINATES:  # a pinocchio.Data alone would cost nv^3 memory; run refuses it anyway
        return None
    m = pin.crba(model, model.createData(), np.asarray(q, float))
    m = np.triu(m) + np.triu(m, 1).T
    eig, vec = np.linalg.eigh(m)
    scale = max(float(eig[-1]), 0.0)
    low = np.flatnonzero(eig <= SINGULAR_RTOL * scale) if scale > 0 else np.arange(len(eig))
    if low.size == 0:
        return None
    names = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv > 0]
    weight = np.abs(vec[:, low]).max(axis=1)
    joints = [nm for nm, w in zip(names, weight, strict=True) if w > 0.1]
    return (
        f"{info.file}: the mass matrix is singular at the home pose (smallest eigenvalue {eig[0]:.3g}, "
        f"largest {scale:.3g} kg m^2): joints {', '.join(joints)} move no mass (massless tip links, "
        "or a zero joint axis); fix the inertials or axes, or lock those joints"
    )


def _torque_limits(model: pin.Model, file: str, torque_limits_Nm) -> np.ndarray:
    n = model.nv
    if torque_limits_Nm is not None:
        tau = np.asarray(torque_limits_Nm, float)
        if tau.shape != (n,) or np.any(~np.isfinite(tau)) or np.any(tau <= 0):
            raise ConfigError("robot.torque_limits_Nm", f"expected {n} positive values")
        return tau
    movable = [j for j in range(1, model.njoints) if model.joints[j].nv > 0]
    tau = np.array([model.effortLimit[model.joints[j].idx_v] for j in movable])
    missing = [model.names[j] for j, t in zip(movable, tau, strict=True) if not (math.isfinite(t) and t > 0)]
    if missing:
        raise ConfigError(
            "robot.torque_limits_Nm",
            f"{file} gives no positive effort limit for {', '.join(missing)}; set robot.torque_limits_Nm "
            f"({n} values)",
        )
    return tau


def _file_friction(model: pin.Model, file: str, kind: str) -> FrictionModel:
    damping, coulomb = np.array(model.damping), np.array(model.friction)
    if np.any(damping != 0) or np.any(coulomb != 0):
        what = "<dynamics damping friction>" if kind != "mjcf" else "joint damping, frictionloss"
        return FrictionModel.create(
            "viscous_coulomb",
            model.nv,
            viscous_Nms_per_rad=damping,
            coulomb_Nm=coulomb,
            source=f"{file} {what}",
        )
    return FrictionModel.none(model.nv)


def _tool(model: pin.Model, info: UrdfInfo, tool_frame: str | None) -> tuple[int, pin.SE3]:
    if tool_frame is None:
        tool_frame = default_tool_frame(model, info)
    if not model.existFrame(tool_frame):
        cands = tool_frame_candidates(model, info)
        raise ConfigError(
            "robot.tool_frame",
            f"no frame named {tool_frame!r} in {info.file}; candidates: {', '.join(cands) or '(none)'}",
        )
    frame = model.frames[model.getFrameId(tool_frame)]
    if frame.parentJoint == 0:
        raise ConfigError("robot.tool_frame", f"{tool_frame!r} is fixed to the base")
    if model.joints[frame.parentJoint].nv == 0:
        raise ConfigError(
            "robot.tool_frame", f"{tool_frame!r} moves with mimic joint {model.names[frame.parentJoint]!r}"
        )
    return int(frame.parentJoint), frame.placement


def from_file(
    path: str | Path,
    *,
    tool_frame: str | None = None,
    name: str | None = None,
    torque_limits_Nm=None,
    rated_payload_kg: float = 0.0,
    locked_joints: Mapping[str, float] | None = None,
    gravity_m_s2: float | None = None,
    friction_model: FrictionModel | None = None,
    friction: bool = False,
    poses: Mapping[str, np.ndarray] | None = None,
    description: str | None = None,
    source: str | None = None,
    package_dirs: Mapping[str, str | Path] | None = None,
    xacro_args: Mapping[str, object] | None = None,
) -> Robot:
    """Load a serial arm from a URDF, xacro, MJCF or SDF file.

    Parameters
    ----------
    path : path-like
        The robot file (type chosen by :func:`file_format`).
    tool_frame : str, optional
        Where payloads attach; default: the one end of the arm chain (:func:`default_tool_frame`).
    torque_limits_Nm : array_like, optional
        Overrides the file's effort limits (needed when the file gives none).
    locked_joints : mapping, optional
        Joint name -> value (rad or m) to freeze (``pinocchio.buildReducedModel``).
    gravity_m_s2 : float, optional
        Gravity along ``-z`` [m/s^2] (default 9.81).
    friction_model : FrictionModel, optional
        Replaces the file's damping and friction (which fill ``viscous_coulomb``).
    friction : bool
        Whether the plant applies it.
    poses : mapping, optional
        Named poses [rad or m], each checked against the limits. Default: ``home`` (and ``zero``
        if it lies within the limits).
    package_dirs, xacro_args : mapping, optional
        xacro only: package folders, ``<xacro:arg>`` values (:func:`expand_xacro`).

    Raises
    ------
    ConfigError
        One line naming the field and the problem (also :func:`simulability_problem`).
    """
    path = Path(path)
    opts = {"package_dirs": package_dirs, "xacro_args": xacro_args}
    loaded = load_robot_model(path, locked_joints=locked_joints, gravity_m_s2=gravity_m_s2, **opts)
    for note in loaded.notes:
        if note.startswith("Pinocchio refuses"):
            warnings.warn(note, stacklevel=2)
    model = loaded.model
    robot_name = name or model.name or path.stem.split(".")[0]
    limits = joint_limits(model, loaded.info, loaded.continuous, robot_name)
    file_poses = loaded.named_poses(limits)
    problem = simulability_problem(loaded, file_poses["home"])
    if problem:  # before the tool frame: a file that cannot be simulated says so first
        raise ConfigError("robot.urdf", problem)
    joint_id, placement = _tool(model, loaded.info, tool_frame)
    poses = file_poses if poses is None else poses
    check_link_inertias(model, path.name)
    robot = Robot(
        name=robot_name,
        model=model,
        tool_joint_id=joint_id,
        tool_placement=placement,
        position_limits_rad=limits,
        torque_limits_Nm=_torque_limits(model, path.name, torque_limits_Nm),
        poses=dict(poses),
        friction=friction,
        friction_model=friction_model or _file_friction(model, path.name, loaded.format),
        rated_payload_kg=rated_payload_kg,
        description=description or f"{loaded.format.upper()} {path.name}",
        source=source or str(path),
    )
    for key, q in robot.poses.items():
        robot.check_configuration(f"robot pose {key!r}", q)
    return robot
