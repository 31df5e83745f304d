"""Build a :class:`Robot` from a URDF file with Pinocchio's URDF parser.

What a URDF may contain, and what happens to it:

* ``revolute`` and ``prismatic`` joints: one coordinate each, limits from ``<limit>``. A
  prismatic joint's coordinate is in metres everywhere (never degrees); it must have
  ``lower < upper``. A revolute joint whose ``<limit>`` gives ``lower == upper`` (for example
  none at all) gets ``[-pi, pi]`` with a warning.
* ``continuous`` joints are mapped to revolute joints without position limits (one angle
  ``q`` in rad, limits ``(-inf, inf)``), not to Pinocchio's ``(cos, sin)`` joints, so that
  every joint vector in adaptarm keeps ``nq == nv`` (the choice is documented in
  docs/robots.md).
* ``<mimic>`` joints follow their primary joint (Pinocchio's ``mimic=True``): they have no
  coordinate of their own. The Panda with its fingers has 8 coordinates, not 9. (Pinocchio
  4.1's ABA and regressor refuse mimic joints: the plant then uses CRBA, and estimating
  controllers ask for the joint to be locked.)
* ``floating`` and ``planar`` joints are refused, naming the joint: make them ``fixed``, or
  lock a one-axis joint with ``locked_joints``.
* ``locked_joints = {name: value}`` freezes joints at ``value`` (rad or m) with Pinocchio's
  ``buildReducedModel``; their bodies join the parent link.
* ``<dynamics damping friction>`` fill a ``viscous_coulomb`` friction model.
* ``<inertial>`` is validated at load: finite numbers, positive mass, positive-definite
  inertia; a bad link is a :class:`ConfigError` naming it. Only an all-zero ``<inertial>``
  (mass and inertia 0, a massless placeholder link) is accepted without them.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots.friction import FrictionModel
from adaptarm.model.robots.robot import Robot, check_link_inertias
from adaptarm.model.robots.urdf_checks import check_magnitudes, check_tree, urdfdom_reasons
from adaptarm.output.io import read_text_capped

MAX_URDF_BYTES = 16 << 20  # 16 MiB: a 1000-link chain is 0.4 MiB; meshes are separate files

__all__ = [
    "from_urdf",
    "home_pose",
    "load_urdf_model",
    "lock_joints",
    "parse_urdf",
    "SUPPORTED",
    "tool_frame_candidates",
    "UrdfInfo",
    "UrdfJoint",
    "UrdfLink",
    "validate_urdf",
]

SUPPORTED = ("revolute", "continuous", "prismatic", "fixed")
_FINGER_WORDS = ("finger", "gripper_jaw", "knuckle")


@dataclass
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    velocity: float | None = None
    mimic: str | None = None
    damping: float = 0.0
    friction: float = 0.0


@dataclass
class UrdfLink:
    name: str
    mass_kg: float | None = None  # None: no <inertial>
    inertia: np.ndarray | None = None


@dataclass
class UrdfInfo:
    """The facts of a URDF file that Pinocchio's model does not keep."""

    name: str
    file: str
    joints: dict[str, UrdfJoint] = field(default_factory=dict)
    links: dict[str, UrdfLink] = field(default_factory=dict)

    @property
    def leaves(self) -> list[str]:
        """Links that are no joint's parent, in file order."""
        parents = {j.parent for j in self.joints.values()}
        return [name for name in self.links if name not in parents]

    def chain_to(self, link: str) -> list[UrdfJoint]:
        """Joints from the root to ``link``."""
        by_child = {j.child: j for j in self.joints.values()}
        out = []
        while link in by_child:
            j = by_child[link]
            out.append(j)
            link = j.parent
        return out[::-1]

    def is_finger(self, link: str) -> bool:
        """A gripper finger: named so, or moved by a mimic joint or a mimicked prismatic joint."""
        if any(w in link.lower() for w in _FINGER_WORDS):
            return True
        mimicked = {j.mimic for j in self.joints.values() if j.mimic}
        for j in self.chain_to(link)[::-1]:
            if j.type == "fixed":
                continue
            return j.mimic is not None or (j.type == "prismatic" and j.name in mimicked)
        return False


def _float(el, attr: str, default: float | None, what: str, file: str) -> float | None:
    if el is None or el.get(attr) is None:
        return default
    text = el.get(attr)
    try:
        return float(text)
    except ValueError:
        raise ConfigError("robot.urdf", f"{file}: {what} {attr}={text!r} is not a number") from None


def parse_urdf(text: str, file: str = "URDF") -> tuple[UrdfInfo, ET.Element]:
    """Parse the XML (not the physics) of a URDF; returns the facts and the element tree."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ConfigError("robot.urdf", f"cannot parse {file}: {exc}") from None
    if root.tag != "robot":
        raise ConfigError("robot.urdf", f"{file}: the root element is <{root.tag}>, not <robot>")
    info = UrdfInfo(name=root.get("name", ""), file=file)
    for el in root.findall("link"):
        name = el.get("name", "")
        link = UrdfLink(name)
        inertial = el.find("inertial")
        if inertial is not None:
            what = f"link {name!r} inertial"
            link.mass_kg = _float(inertial.find("mass"), "value", 0.0, what + " mass", file)
            ine = inertial.find("inertia")
            v = {
                k: _float(ine, k, 0.0, what + " inertia", file)
                for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
            }
            link.inertia = np.array(
                [
                    [v["ixx"], v["ixy"], v["ixz"]],
                    [v["ixy"], v["iyy"], v["iyz"]],
                    [v["ixz"], v["iyz"], v["izz"]],
                ]
            )
        info.links[name] = link
    for el in root.findall("joint"):
        name = el.get("name", "")
        what = f"joint {name!r}"
        lim, dyn, mim = el.find("limit"), el.find("dynamics"), el.find("mimic")
        info.joints[name] = UrdfJoint(
            name=name,
            type=el.get("type", ""),
            parent=(el.find("parent").get("link", "") if el.find("parent") is not None else ""),
            child=(el.find("child").get("link", "") if el.find("child") is not None else ""),
            lower=_float(lim, "lower", None, what + " limit", file),
            upper=_float(lim, "upper", None, what + " limit", file),
            effort=_float(lim, "effort", None, what + " limit", file),
            velocity=_float(lim, "velocity", None, what + " limit", file),
            mimic=mim.get("joint") if mim is not None else None,
            damping=_float(dyn, "damping", 0.0, what + " dynamics", file),
            friction=_float(dyn, "friction", 0.0, what + " dynamics", file),
        )
    return info, root


def validate_urdf(info: UrdfInfo) -> None:
    """Refuse what adaptarm cannot simulate honestly; every message names the joint or link."""
    file = info.file
    for j in info.joints.values():
        if j.type not in SUPPORTED:
            raise ConfigError(
                "robot.urdf",
                f"{file}: joint {j.name!r} has type {j.type!r}, which adaptarm does not support "
                f"(supported: {', '.join(SUPPORTED)}); make it 'fixed' in the URDF, or model it as "
                "revolute/prismatic joints",
            )
        if j.type in ("revolute", "prismatic") and j.lower is not None and j.upper is not None:
            if j.lower > j.upper:
                raise ConfigError(
                    "robot.urdf",
                    f"{file}: joint {j.name!r} has lower limit {j.lower:g} > upper limit {j.upper:g}; "
                    "swap them in the URDF",
                )
        if j.type == "prismatic" and not (
            j.lower is not None and j.upper is not None and math.isfinite(j.lower) and j.upper > j.lower
        ):
            raise ConfigError(
                "robot.urdf",
                f"{file}: prismatic joint {j.name!r} needs <limit lower=... upper=...> in metres with "
                "lower < upper (adaptarm never invents a travel range)",
            )
        for key in ("effort", "velocity"):
            v = getattr(j, key)
            if v is not None and not math.isfinite(v):
                raise ConfigError("robot.urdf", f"{file}: joint {j.name!r} has a non-finite {key} limit")
    for link in info.links.values():
        if link.mass_kg is None:
            continue
        where = f"{file}: link {link.name!r}"
        if not np.all(np.isfinite(link.inertia)):
            raise ConfigError("robot.urdf", f"{where} has a non-finite inertia")
        if link.mass_kg == 0 and not np.any(link.inertia):
            continue  # a massless placeholder (e.g. UR's ee_link): allowed, `inspect` lists it
        if not math.isfinite(link.mass_kg) or link.mass_kg <= 0:
            raise ConfigError(
                "robot.urdf",
                f"{where} has mass {link.mass_kg:g} kg; an <inertial> with an inertia needs a positive "
                "mass (give both as zero, or remove the <inertial>, for a massless link)",
            )
        eig = np.linalg.eigvalsh(link.inertia)
        if eig[0] <= 0:
            raise ConfigError(
                "robot.urdf",
                f"{where} has an inertia that is not positive definite (smallest eigenvalue {eig[0]:.3g} kg m^2)",
            )


def _continuous_to_revolute(root: ET.Element) -> list[str]:
    """Rewrite continuous joints as revolute ones (limits are dropped later); return their names."""
    names = []
    for el in root.findall("joint"):
        if el.get("type") == "continuous":
            names.append(el.get("name", ""))
            el.set("type", "revolute")
            lim = el.find("limit")
            if lim is None:
                lim = ET.SubElement(el, "limit")
            lim.set("lower", f"{-math.pi!r}")
            lim.set("upper", f"{math.pi!r}")
            lim.set("effort", lim.get("effort", "0"))
            lim.set("velocity", lim.get("velocity", "0"))
    return names


def tool_frame_candidates(model: pin.Model, info: UrdfInfo) -> list[str]:
    """Frames a payload may sensibly attach to: link frames moved by the last arm joint.

    These are the leaf links that are not fingers and every other link frame on the same
    joint (for the Panda: ``panda_link7``, ``panda_link8``, ``panda_hand``, ``panda_hand_tcp``).
    """
    joints = set()
    for leaf in info.leaves:
        if info.is_finger(leaf) or not model.existFrame(leaf):
            continue
        jid = model.frames[model.getFrameId(leaf)].parentJoint
        if jid > 0:
            joints.add(jid)
    if not joints:  # every leaf is a finger: the joint that carries the hand
        for leaf in info.leaves:
            if model.existFrame(leaf):
                jid = model.frames[model.getFrameId(leaf)].parentJoint
                if jid > 0:
                    joints.add(int(model.parents[jid]))
        joints.discard(0)
    return [
        f.name
        for f in model.frames
        if f.type == pin.FrameType.BODY and f.parentJoint in joints and not info.is_finger(f.name)
    ]


def _default_tool_frame(model: pin.Model, info: UrdfInfo) -> str:
    moving_leaves = [
        leaf
        for leaf in info.leaves
        if model.existFrame(leaf) and model.frames[model.getFrameId(leaf)].parentJoint > 0
    ]
    if len(moving_leaves) == 1 and not info.is_finger(moving_leaves[0]):
        return moving_leaves[0]
    why = (
        f"it has {len(moving_leaves)} leaf links ({', '.join(moving_leaves)})"
        if len(moving_leaves) != 1
        else f"its only leaf link {moving_leaves[0]!r} is a finger"
    )
    cands = tool_frame_candidates(model, info)
    raise ConfigError(
        "robot.tool_frame",
        f"{info.file} has no unambiguous attach point for the payload: {why}; set robot.tool_frame "
        f"to one of: {', '.join(cands) if cands else '(no candidate found)'}",
    )


def lock_joints(
    model: pin.Model, locked: Mapping[str, float], file: str, mimic_of: Mapping[str, str] | None = None
) -> pin.Model:
    """``buildReducedModel`` with ``locked`` joints (name -> value, rad or m) frozen.

    ``mimic_of`` maps mimic joint names to their primary; a mimic joint whose primary is
    locked is locked with it.
    """
    q_ref = pin.neutral(model)
    ids = []
    for name, value in locked.items():
        key = f"robot.locked_joints.{name}"
        if not model.existJointName(name):
            movable = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv > 0]
            raise ConfigError(key, f"{file} has no joint {name!r}; its joints are {', '.join(movable)}")
        jid = model.getJointId(name)
        jm = model.joints[jid]
        if jm.nv == 0:
            raise ConfigError(key, f"{name!r} is a mimic joint; lock the joint it mimics instead")
        v = float(value)
        lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
        if not math.isfinite(v) or v < lo - 1e-12 or v > hi + 1e-12:
            raise ConfigError(key, f"{v:g} is outside the joint's limits [{lo:g}, {hi:g}]")
        q_ref[jm.idx_q] = v
        ids.append(jid)
    # A mimic joint whose primary is locked is locked with it.
    for mimic, primary in (mimic_of or {}).items():
        if primary in locked and model.existJointName(mimic):
            jid = model.getJointId(mimic)
            if jid not in ids:
                ids.append(jid)
    try:
        return pin.buildReducedModel(model, sorted(ids), q_ref)
    except (RuntimeError, ValueError) as exc:
        raise ConfigError("robot.locked_joints", f"Pinocchio cannot lock {sorted(locked)}: {exc}") from None


def _limits(model: pin.Model, info: UrdfInfo, continuous: set[str], robot_name: str) -> np.ndarray:
    rows = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nv == 0:
            continue
        name = model.names[j]
        lo, hi = float(model.lowerPositionLimit[jm.idx_q]), float(model.upperPositionLimit[jm.idx_q])
        if name in continuous:
            lo, hi = -math.inf, math.inf
        elif not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            warnings.warn(
                f"{robot_name}: revolute joint {name!r} gives no usable limits; using [-180, 180] deg",
                stacklevel=3,
            )
            lo, hi = -math.pi, math.pi
        rows.append((lo, hi))
    return np.array(rows, dtype=float).reshape(-1, 2)


def home_pose(limits: np.ndarray) -> np.ndarray:
    """Zero where zero lies within the limits, else the middle of the range."""
    lo, hi = limits[:, 0], limits[:, 1]
    finite = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(finite, 0.5 * (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0)), 0.0)
    return np.where((lo <= 0.0) & (hi >= 0.0), 0.0, mid)


def load_urdf_model(
    path: str | Path, *, locked_joints: Mapping[str, float] | None = None, gravity_m_s2: float | None = None
) -> tuple[pin.Model, UrdfInfo, set[str]]:
    """Parse, validate and build (mimic honoured, continuous mapped, joints locked)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("robot.urdf", f"file not found: {path}")
    text = read_text_capped(path, "robot.urdf", MAX_URDF_BYTES)
    info, root = parse_urdf(text, path.name)
    check_tree(root, path.name)
    check_magnitudes(root, path.name)
    validate_urdf(info)
    continuous = set(_continuous_to_revolute(root))
    xml = ET.tostring(root, encoding="unicode")
    model = urdfdom_reasons(lambda: pin.buildModelFromXML(xml, mimic=True), path.name)
    if locked_joints:
        mimic_of = {j.name: j.mimic for j in info.joints.values() if j.mimic}
        model = lock_joints(model, locked_joints, path.name, mimic_of)
    if model.nv == 0:
        raise ConfigError("robot.urdf", f"{path.name} has no movable joints")
    if gravity_m_s2 is not None:
        if not (math.isfinite(gravity_m_s2) and gravity_m_s2 >= 0):
            raise ConfigError("robot.gravity_m_s2", f"must be a finite number >= 0, got {gravity_m_s2}")
        model.gravity = pin.Motion(np.array([0.0, 0.0, -float(gravity_m_s2)]), np.zeros(3))
    return model, info, continuous


def from_urdf(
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
) -> Robot:
    """Load a serial arm from URDF.

    Parameters
    ----------
    path : path-like
        The URDF file.
    tool_frame : str, optional
        Name of the link or frame where payloads attach. Without it, the single leaf link is
        used; more than one leaf, or a finger, is refused with the list of candidates.
    torque_limits_Nm : array_like, optional
        Overrides the URDF ``effort`` limits (needed when the URDF gives none).
    locked_joints : mapping, optional
        Joint name -> value (rad or m) to freeze (``pinocchio.buildReducedModel``).
    gravity_m_s2 : float, optional
        Gravity along ``-z`` (default 9.81).
    friction_model : FrictionModel, optional
        Replaces the URDF's ``<dynamics damping friction>`` (which fill ``viscous_coulomb``).
    friction : bool
        Whether the plant applies the friction model.
    poses : mapping, optional
        Named poses [rad or m]; each is checked against the limits. Default: ``home`` (and
        ``zero`` if it lies within the limits).
    """
    path = Path(path)
    model, info, continuous = load_urdf_model(path, locked_joints=locked_joints, gravity_m_s2=gravity_m_s2)
    robot_name = name or model.name or path.stem
    if tool_frame is None:
        tool_frame = _default_tool_frame(model, info)
    if not model.existFrame(tool_frame):
        cands = tool_frame_candidates(model, info)
        raise ConfigError(
            "robot.tool_frame",
            f"no frame named {tool_frame!r} in {path.name}; candidates: {', '.join(cands) or '(none)'}",
        )
    frame = model.frames[model.getFrameId(tool_frame)]
    joint_id, placement = frame.parentJoint, frame.placement
    if joint_id == 0:
        raise ConfigError("robot.tool_frame", f"{tool_frame!r} is fixed to the base")
    if model.joints[joint_id].nv == 0:
        raise ConfigError(
            "robot.tool_frame", f"{tool_frame!r} moves with mimic joint {model.names[joint_id]!r}"
        )
    limits = _limits(model, info, continuous, robot_name)
    n = model.nv
    if torque_limits_Nm is None:
        tau = np.array(
            [
                model.effortLimit[model.joints[j].idx_v]
                for j in range(1, model.njoints)
                if model.joints[j].nv > 0
            ]
        )
        names = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv > 0]
        missing = [nm for nm, t in zip(names, tau, strict=True) if not (math.isfinite(t) and t > 0)]
        if missing:
            raise ConfigError(
                "robot.torque_limits_Nm",
                f"{path.name} gives no positive effort limit for {', '.join(missing)}; "
                f"set robot.torque_limits_Nm ({n} values)",
            )
    else:
        tau = np.asarray(torque_limits_Nm, float)
        if tau.shape != (n,) or np.any(~np.isfinite(tau)) or np.any(tau <= 0):
            raise ConfigError("robot.torque_limits_Nm", f"expected {n} positive values")
    if friction_model is None:
        damping, coulomb = np.array(model.damping), np.array(model.friction)
        if np.any(damping != 0) or np.any(coulomb != 0):
            friction_model = FrictionModel.create(
                "viscous_coulomb",
                n,
                viscous_Nms_per_rad=damping,
                coulomb_Nm=coulomb,
                source=f"{path.name} <dynamics damping friction>",
            )
        else:
            friction_model = FrictionModel.none(n)
    check_link_inertias(model, path.name)
    if poses is None:
        home = home_pose(limits)
        poses = {"home": home}
        if np.allclose(home, 0.0):
            poses["zero"] = np.zeros(n)
    robot = Robot(
        name=robot_name,
        model=model,
        tool_joint_id=int(joint_id),
        tool_placement=placement,
        position_limits_rad=limits,
        torque_limits_Nm=tau,
        poses=dict(poses),
        friction=friction,
        friction_model=friction_model,
        rated_payload_kg=rated_payload_kg,
        description=description or f"URDF {path.name}",
        source=source or str(path),
    )
    for key, q in robot.poses.items():
        robot.check_configuration(f"robot pose {key!r}", q)
    return robot
