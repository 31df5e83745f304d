"""Read a URDF file with Pinocchio's URDF parser (the :class:`Robot` is built by ``loader.from_file``).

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
* ``<inertial>`` is validated at load: finite numbers, positive mass, positive-semidefinite
  inertia (zero moments: a point mass); a bad link is a :class:`ConfigError` naming it. Only an all-zero ``<inertial>``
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
from adaptarm.model.robots.urdf_checks import check_magnitudes, check_tree, urdfdom_reasons
from adaptarm.output.io import read_text_capped

MAX_URDF_BYTES = 16 << 20  # 16 MiB: a 1000-link chain is 0.4 MiB; meshes are separate files

__all__ = [
    "arm_ends",
    "deepest_end",
    "default_tool_frame",
    "finish_model",
    "gripper_bases",
    "gripper_lock_value",
    "home_pose",
    "info_from_model",
    "joint_limits",
    "load_urdf_model",
    "lock_joints",
    "mimic_groups",
    "parse_urdf",
    "SUPPORTED",
    "tool_frame_candidates",
    "TOOL_FRAME_HOW",
    "UrdfInfo",
    "UrdfJoint",
    "UrdfLink",
    "validate_urdf",
    "xml_root",
]

SUPPORTED = ("revolute", "continuous", "prismatic", "fixed")
_FINGER_WORDS = ("finger", "jaw", "knuckle")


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
    multiplier: float = 1.0
    offset: float = 0.0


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
    notes: list[str] = field(default_factory=list)  # what the loader did on its own (printed)
    auto_locked: dict[str, float] = field(default_factory=dict)  # joints the loader locked itself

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


def xml_root(text: str, file: str) -> ET.Element:
    """The root element of a robot file's XML text; a parse error is one line naming the file.

    Python's expat never fetches external entities and refuses an entity expansion that
    amplifies the input (a "billion laughs" file); the text itself is capped by the caller
    (:data:`MAX_URDF_BYTES`).
    """
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        raise ConfigError("robot.urdf", f"cannot parse {file}: {exc}") from None


def parse_urdf(text: str, file: str = "URDF") -> tuple[UrdfInfo, ET.Element]:
    """Parse the XML (not the physics) of a URDF; returns the facts and the element tree."""
    root = xml_root(text, file)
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
            multiplier=_float(mim, "multiplier", 1.0, what + " mimic", file),
            offset=_float(mim, "offset", 0.0, what + " mimic", file),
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
    _validate_mimics(info)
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
        if eig[0] < -1e-12 * max(1.0, abs(eig[-1])):  # zero is a point mass or a thin rod: allowed
            raise ConfigError(
                "robot.urdf",
                f"{where} has an inertia that is not positive definite (smallest eigenvalue {eig[0]:.3g} kg m^2)",
            )


def _validate_mimics(info: UrdfInfo) -> None:
    """A mimic of a missing or fixed joint, or of another mimic joint (a chain), is refused."""
    for j in info.joints.values():
        if not j.mimic:
            continue
        primary = info.joints.get(j.mimic)
        if primary is None:
            raise ConfigError(
                "robot.urdf",
                f"{info.file}: joint {j.name!r} mimics {j.mimic!r}, which is not a joint of the file",
            )
        if primary.type not in ("revolute", "continuous", "prismatic"):
            raise ConfigError(
                "robot.urdf",
                f"{info.file}: joint {j.name!r} mimics {j.mimic!r}, a {primary.type} joint with no coordinate",
            )
        if primary.mimic:
            raise ConfigError(
                "robot.urdf",
                f"{info.file}: mimic chain {j.name!r} -> {primary.name!r} -> {primary.mimic!r}: a mimic joint "
                f"must mimic an independent joint (make {j.name!r} mimic {primary.mimic!r})",
            )


def _position_range(model: pin.Model, jm) -> tuple[float | None, float | None]:
    """A one-coordinate joint's position limits as a URDF gives them (``None``: unlimited)."""
    if jm.nq != 1:
        return None, None
    lo, hi = float(model.lowerPositionLimit[jm.idx_q]), float(model.upperPositionLimit[jm.idx_q])
    if not (math.isfinite(lo) and math.isfinite(hi)) or max(abs(lo), abs(hi)) > 1e10 or lo > hi:
        return None, None
    return lo, hi


def info_from_model(model: pin.Model, file: str) -> UrdfInfo:
    """The link/joint facts of a model built from another format (MJCF, SDF).

    Links are the body frames; each body's mass is that of its joint's body when the frame is
    the joint's first body, else the frame's own inertia.
    """
    info = UrdfInfo(name=model.name, file=file)
    frames = model.frames
    first_body: set[int] = set()
    for fid, f in enumerate(frames):
        if f.type != pin.FrameType.BODY:
            continue
        parent = frames[f.parentFrame]
        if parent.type == pin.FrameType.JOINT and f.parentJoint not in first_body:
            first_body.add(f.parentJoint)
            inertia = model.inertias[f.parentJoint]
        else:
            inertia = f.inertia
        info.links[f.name] = UrdfLink(f.name, float(inertia.mass), np.array(inertia.inertia))
        if parent.type in (pin.FrameType.JOINT, pin.FrameType.FIXED_JOINT) and fid > 0:
            up = frames[parent.parentFrame]
            kind, lower, upper = "fixed", None, None
            if parent.type == pin.FrameType.JOINT:
                jm = model.joints[parent.parentJoint]
                kind = "prismatic" if "JointModelP" in jm.shortname() else "revolute"
                lower, upper = _position_range(model, jm)
            info.joints[parent.name] = UrdfJoint(parent.name, kind, up.name, f.name, lower, upper)
        elif fid > 0:
            info.joints[f"{parent.name}->{f.name}"] = UrdfJoint(
                f"{parent.name}->{f.name}", "fixed", parent.name, f.name
            )
    for f in frames:  # MJCF sites: massless leaf links on their body (the attachment points)
        if f.type == pin.FrameType.OP_FRAME and frames[f.parentFrame].type == pin.FrameType.BODY:
            info.links[f.name] = UrdfLink(f.name, 0.0, np.zeros((3, 3)))
            body = frames[f.parentFrame].name
            info.joints[f"{body}->{f.name}"] = UrdfJoint(f"{body}->{f.name}", "fixed", body, f.name)
    return info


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
    joint (for the Panda: ``panda_link7``, ``panda_link8``, ``panda_hand``, ``panda_hand_tcp``;
    an MJCF's sites on those bodies count as links).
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
        if f.type in _LINK_FRAMES
        and f.name in info.links
        and f.parentJoint in joints
        and not info.is_finger(f.name)
    ]


_LINK_FRAMES = (pin.FrameType.BODY, pin.FrameType.OP_FRAME)  # OP_FRAME: an MJCF site
TOOL_FRAME_HOW = "set robot.tool_frame in the scenario, or pass --tool-frame NAME to adaptarm inspect"


def gripper_bases(info: UrdfInfo) -> list[str]:
    """Links that carry a gripper: the parents (not fingers themselves) of its joints.

    A gripper joint moves a finger (:meth:`UrdfInfo.is_finger`) or is mimicked.
    """
    mimicked = {j.mimic for j in info.joints.values() if j.mimic}
    out: list[str] = []
    for j in info.joints.values():
        if j.type == "fixed" or not (j.name in mimicked or info.is_finger(j.child)):
            continue
        if not info.is_finger(j.parent) and j.parent not in out:
            out.append(j.parent)
    return out


def _descendants(info: UrdfInfo, link: str) -> list[str]:
    children = {}
    for j in info.joints.values():
        children.setdefault(j.parent, []).append(j.child)
    out, todo = [], [link]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def arm_ends(model: pin.Model, info: UrdfInfo) -> list[str]:
    """The candidate ends of the arm chain.

    With a gripper, the arm chain ends at its base link (:func:`gripper_bases`): the base, or
    the non-finger leaf links below it (a TCP frame such as the Panda's ``panda_hand_tcp``), so
    that camera or sensor branches beside the gripper are not ends. Without one: the leaf
    links moved by a joint that are not fingers.
    """
    moving = lambda link: model.existFrame(link) and model.frames[model.getFrameId(link)].parentJoint > 0  # noqa: E731
    leaves = set(info.leaves)
    bases = [b for b in gripper_bases(info) if moving(b)]
    if bases:
        below = [
            link
            for b in bases
            for link in _descendants(info, b)
            if link in leaves and not info.is_finger(link)
        ]
        ends = [link for link in below if moving(link)] or bases
        return list(dict.fromkeys(ends))
    return [leaf for leaf in info.leaves if moving(leaf) and not info.is_finger(leaf)]


def deepest_end(info: UrdfInfo, ends: list[str]) -> str | None:
    """The end farthest from the root in joints (fixed ones count), or ``None`` on a tie.

    ROS-Industrial files hang ``tool0`` below ``flange`` and sensor frames such as UR's
    ``ft_frame`` on the last link itself: the chain's end is the deepest one.
    """
    depth = {e: len(info.chain_to(e)) for e in ends}
    top = max(depth.values())
    deepest = [e for e, d in depth.items() if d == top]
    return deepest[0] if len(deepest) == 1 else None


def default_tool_frame(model: pin.Model, info: UrdfInfo) -> str:
    """The one end of the arm chain (:func:`arm_ends`, :func:`deepest_end` among several).

    None, or several equally deep, are refused with the candidates and how to choose.
    """
    ends = arm_ends(model, info)
    if len(ends) == 1:
        return ends[0]
    if ends and deepest_end(info, ends):
        return deepest_end(info, ends)
    moving = [
        leaf
        for leaf in info.leaves
        if model.existFrame(leaf) and model.frames[model.getFrameId(leaf)].parentJoint > 0
    ]
    why = (
        f"it has {len(ends)} leaf links ({', '.join(ends)}) that are not fingers, equally deep"
        if ends
        else f"its {len(moving)} leaf links ({', '.join(moving)}) are all fingers"
    )
    cands = tool_frame_candidates(model, info)
    raise ConfigError(
        "robot.tool_frame",
        f"{info.file} has no unambiguous attach point for the payload: {why}; {TOOL_FRAME_HOW}, one of: "
        f"{', '.join(cands) if cands else '(no candidate found)'}",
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


def joint_limits(model: pin.Model, info: UrdfInfo, continuous: set[str], robot_name: str) -> np.ndarray:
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


def gripper_lock_value(joint: UrdfJoint) -> tuple[float, str]:
    """Where a gripper joint is locked by default, and the name of that value.

    A prismatic finger is locked at its upper limit ("open": the fingers of the URDFs of the
    field open along +axis); a revolute gripper joint at 0 rad when 0 is inside its limits
    (the "zero" position, open for Robotiq's 2F grippers), else at its lower limit.
    """
    lo = joint.lower if joint.lower is not None else 0.0
    hi = joint.upper if joint.upper is not None else 0.0
    if joint.type == "prismatic":
        return hi, "open (upper limit)"
    if lo <= 0.0 <= hi or joint.type == "continuous":
        return 0.0, "zero"
    return lo, "lower limit"


def mimic_groups(info: UrdfInfo) -> dict[str, list[str]]:
    """Primary joint -> the joints that mimic it."""
    groups: dict[str, list[str]] = {}
    for j in info.joints.values():
        if j.mimic:
            groups.setdefault(j.mimic, []).append(j.name)
    return groups


def _mimic_value(info: UrdfInfo, mimic: str, primary_value: float) -> float:
    j = info.joints[mimic]
    v = j.multiplier * primary_value + j.offset
    lo = j.lower if j.lower is not None and j.type != "continuous" else -math.inf
    hi = j.upper if j.upper is not None and j.type != "continuous" else math.inf
    return float(min(max(v, lo), hi)) if lo < hi else v


def _build_with_mimic_fallback(xml: str, info: UrdfInfo, locked: Mapping[str, float]) -> pin.Model:
    """``buildModelFromXML(mimic=True)``; refused, ``mimic=False`` with each mimic group locked.

    Pinocchio 4.1 visits a link's child joints alphabetically and refuses a mimic joint
    visited before its primary (Robotiq's ``left_inner_knuckle_joint`` before ``finger_joint``).
    Then every mimic group (primary and mimics) is locked: the primary at ``locked[primary]``
    or :func:`gripper_lock_value`, each mimic at ``multiplier * q_primary + offset``.
    """
    try:  # urdfdom's own reasons are captured into the one-line error (urdf_checks)
        return urdfdom_reasons(lambda: pin.buildModelFromXML(xml, mimic=True), info.file)
    except ConfigError as exc:
        groups = mimic_groups(info)
        if not groups:
            raise
        why = str(exc).split(": cannot parse ", 1)[-1]
    model = urdfdom_reasons(lambda: pin.buildModelFromXML(xml, mimic=False), info.file)
    parts = []
    for primary, mimics in groups.items():
        if primary in locked:
            value, label = float(locked[primary]), "robot.locked_joints"
        else:
            value, label = gripper_lock_value(info.joints[primary])
        info.auto_locked[primary] = value
        for m in mimics:
            info.auto_locked[m] = _mimic_value(info, m, value)
        parts.append(f"{primary} at {value:g} ({label}) with {', '.join(mimics)}")
    info.notes.append(
        f"Pinocchio refuses the mimic joints ({why}); loaded with mimic=False and locked the mimic "
        f"groups: {'; '.join(parts)}"
    )
    return model


def load_urdf_model(
    path: str | Path,
    *,
    locked_joints: Mapping[str, float] | None = None,
    gravity_m_s2: float | None = None,
    text: str | None = None,
) -> tuple[pin.Model, UrdfInfo, set[str]]:
    """Parse, validate and build (mimic honoured or locked, continuous mapped, joints locked).

    ``text`` is the URDF when it does not come from ``path`` itself (an expanded xacro).
    """
    path = Path(path)
    if text is None:
        if not path.is_file():
            raise ConfigError("robot.urdf", f"file not found: {path}")
        text = read_text_capped(path, "robot.urdf", MAX_URDF_BYTES)
    info, root = parse_urdf(text, path.name)
    check_tree(root, path.name)
    check_magnitudes(root, path.name)
    validate_urdf(info)
    continuous = set(_continuous_to_revolute(root))
    locked = dict(locked_joints or {})
    model = _build_with_mimic_fallback(ET.tostring(root, encoding="unicode"), info, locked)
    locked = {**info.auto_locked, **{k: v for k, v in locked.items() if k not in info.auto_locked}}
    if locked:
        mimic_of = {j.name: j.mimic for j in info.joints.values() if j.mimic}
        model = lock_joints(model, locked, path.name, mimic_of)
    finish_model(model, path.name, gravity_m_s2)
    return model, info, continuous


def finish_model(model: pin.Model, file: str, gravity_m_s2: float | None) -> None:
    """Refuse a model without movable joints; set gravity along ``-z`` (in place)."""
    if model.nv == 0:
        raise ConfigError("robot.urdf", f"{file} has no movable joints")
    if gravity_m_s2 is not None:
        if not (math.isfinite(gravity_m_s2) and gravity_m_s2 >= 0):
            raise ConfigError("robot.gravity_m_s2", f"must be a finite number >= 0, got {gravity_m_s2}")
        model.gravity = pin.Motion(np.array([0.0, 0.0, -float(gravity_m_s2)]), np.zeros(3))
