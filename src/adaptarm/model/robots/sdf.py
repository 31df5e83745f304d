"""Read an SDF (Gazebo, Drake) file: Pinocchio's SDF parser, else adaptarm's SDF→URDF translation.

Pinocchio reads SDF only when it was compiled with ``libsdformat`` (``pin.WITH_SDFORMAT``); the
PyPI wheels of ``pin`` 4.1 are not. Then :func:`sdf_to_urdf` translates the file's one model
to URDF XML, which is loaded as a URDF (:func:`adaptarm.model.robots.urdf.load_urdf_model`), so
that every URDF check applies unchanged: inertials, limits, mimic, the tool frame, magnitudes,
the size cap, one-line errors naming the link or joint.

The translation covers a fixed-base serial arm's kinematics and dynamics (visuals, collisions,
sensors and plugins are dropped):

* the ``<model>`` under ``<sdf>``, or the one model of a ``<world>``. Several models, a nested
  ``<model>`` or an ``<include>`` are refused in one line (``gz sdf -p`` prints a file resolved);
* ``<pose>``: ``x y z roll pitch yaw``, fixed-axis RPY as in URDF (``degrees="true"``, or
  ``rotation_format="quat_xyzw"`` with ``x y z qx qy qz qw``). A link's pose is relative to the
  model frame, a joint's to its child link, a ``<frame>``'s to the frame it is attached to,
  unless ``relative_to`` (SDF 1.7) names a link, joint, frame or ``__model__``; an unknown
  name or a cycle is refused, naming the element;
* URDF puts a moving joint at its child link's frame, so the URDF frame of such a link is the
  SDF joint frame ``X_mj = X_mc X_cj`` (model ``m``, child link ``c``, joint ``j``; a fixed
  joint's child keeps its SDF link frame). A joint's URDF origin is ``inv(U_parent) U_child``
  (``U``: the URDF frames in the model), an inertial's is ``inv(U_link) X_ml X_l,inertial``,
  and the link's Pinocchio frame is put back where the SDF places it (``inv(U_link) X_ml``);
* ``<axis><xyz>`` is in the joint frame, or in the model frame (SDF 1.4, or
  ``use_parent_model_frame`` in 1.5 and 1.6), or in the frame ``expressed_in`` names (1.7);
  it is rotated into the joint frame and normalised;
* joint types ``revolute`` (``continuous`` when neither limit is given below SDF's ``1e16``),
  ``continuous``, ``prismatic`` and ``fixed``; a parent ``world`` fixes the arm to the world at
  the model's ``<pose>`` (a model fixed to nothing: its root link, where the file places it);
  ``ball``, ``universal``, ``revolute2``, ``screw`` and ``gearbox`` are refused naming the joint;
* ``<limit>`` lower, upper, effort and velocity (a negative or infinite effort or velocity
  means none: the URDF's 0, so effort limits are asked for), ``<dynamics>`` damping and
  friction (the ``viscous_coulomb`` friction model), ``<mimic joint>`` with ``multiplier``,
  ``offset`` and ``reference`` (URDF offset ``offset - multiplier * reference``);
* a ``<frame>`` attached to a link becomes a massless URDF link on it (a tool frame);
* an ``<inertial>`` needs ``<mass>`` and ``<inertia>`` (SDF's defaults, 1 kg and unit moments,
  are placeholders, not a link's); a link without one is massless, as in a URDF, and a moved
  one is refused by the loader's check.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots.urdf import MAX_URDF_BYTES, UrdfInfo, info_from_model, load_urdf_model, xml_root
from adaptarm.model.robots.urdf_checks import MAX_LINKS
from adaptarm.output.io import read_text_capped

__all__ = ["load_sdf_model", "load_translated_sdf", "sdf_supported", "sdf_to_urdf", "SdfTranslation"]

MODEL, WORLD = "__model__", "world"
NO_LIMIT = 1e16  # SDF's default joint limits: none
MOVING = ("revolute", "continuous", "prismatic")
_KEY = "robot.urdf"


def sdf_supported() -> bool:
    """Whether the installed Pinocchio reads SDF."""
    return bool(getattr(pin, "WITH_SDFORMAT", False))


@dataclass
class SdfTranslation:
    """An SDF model as URDF XML, and what the URDF cannot say.

    Attributes
    ----------
    urdf : str
        The URDF XML.
    link_offsets : dict of str to pinocchio.SE3
        Each link whose SDF frame is not its URDF frame: the SDF frame in the URDF frame.
    notes : list of str
        What the translation did on its own (printed by ``inspect``).
    """

    urdf: str
    link_offsets: dict[str, pin.SE3] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass
class _Model:
    """One SDF model's elements by name (links, joints and frames share one namespace)."""

    file: str
    name: str
    version: tuple[int, int]
    element: ET.Element
    links: dict[str, ET.Element]
    joints: dict[str, ET.Element]
    frames: dict[str, ET.Element]


def _refuse(file: str, text: str) -> ConfigError:
    return ConfigError(_KEY, f"{file}: {text}")


def _numbers(text: str | None, where: str, file: str, *, finite: bool = True) -> list[float]:
    try:
        values = [float(x) for x in (text or "").split()]
    except ValueError:
        raise _refuse(file, f"{where} is {(text or '').strip()!r}, not numbers") from None
    if any(math.isnan(v) or (finite and math.isinf(v)) for v in values):
        raise _refuse(file, f"{where} is {(text or '').strip()!r}: its numbers must be finite")
    return values


def _scalar(el: ET.Element | None, tag: str, default, where: str, file: str, *, finite: bool = True):
    """The number in ``el``'s child ``tag`` (else its attribute ``tag``), or ``default``."""
    child = el.find(tag) if el is not None else None
    text = child.text if child is not None else (el.get(tag) if el is not None else None)
    if text is None or not text.strip():
        return default
    values = _numbers(text, f"{where} <{tag}>", file, finite=finite)
    if len(values) != 1:
        raise _refuse(file, f"{where} <{tag}> is {text.strip()!r}: one number expected")
    return values[0]


def _name(el: ET.Element, tag: str) -> str:
    return (el.findtext(tag) or "").strip()


def _is_true(text: str | None) -> bool:
    return (text or "").strip().lower() in ("true", "1")


def _pose(owner: ET.Element, where: str, file: str) -> tuple[pin.SE3, str]:
    """``owner``'s ``<pose>`` and its ``relative_to`` (``""``: the element's default frame)."""
    el = owner.find("pose")
    if el is None:
        return pin.SE3.Identity(), ""
    if (el.get("frame") or "").strip():
        raise _refuse(
            file,
            f"{where} <pose frame={el.get('frame')!r}>: SDF 1.5/1.6's frame attribute is not read; "
            "use relative_to (SDF 1.7)",
        )
    v = _numbers(el.text, f"{where} <pose>", file) or [0.0] * 6
    fmt = (el.get("rotation_format") or "euler_rpy").strip()
    if fmt == "quat_xyzw" and len(v) == 7:
        quat = np.array(v[3:])
        if not np.linalg.norm(quat) > 0:
            raise _refuse(file, f"{where} <pose> has a zero quaternion")
        qx, qy, qz, qw = quat / np.linalg.norm(quat)
        rot = pin.Quaternion(qw, qx, qy, qz).toRotationMatrix()
    elif fmt == "euler_rpy" and len(v) == 6:
        rpy = np.radians(v[3:]) if _is_true(el.get("degrees")) else np.array(v[3:])
        rot = pin.rpy.rpyToMatrix(*rpy)
    else:
        raise _refuse(
            file,
            f"{where} <pose> has {len(v)} numbers with rotation_format {fmt!r}; expected x y z roll pitch "
            'yaw, or x y z qx qy qz qw with rotation_format="quat_xyzw"',
        )
    return pin.SE3(rot, np.array(v[:3])), (el.get("relative_to") or "").strip()


def _version(root: ET.Element, file: str) -> tuple[int, int]:
    text = root.get("version", "")
    try:
        major, minor = (int(p) for p in text.strip().split(".")[:2])
    except ValueError:
        raise _refuse(file, f"<sdf version={text!r}> is not an SDFormat version such as 1.7") from None
    return major, minor


def _the_model(root: ET.Element, file: str) -> ET.Element:
    """The one ``<model>`` (under ``<sdf>`` or its ``<world>``); includes and nesting refused."""
    if root.tag != "sdf":
        raise _refuse(file, f"the root element is <{root.tag}>, not <sdf>")
    for inc in root.iter("include"):
        uri = _name(inc, "uri") or "(no uri)"
        raise _refuse(
            file,
            f"<include> of {uri} is not resolved by adaptarm: print the file resolved with "
            "`gz sdf -p FILE > resolved.sdf` and load that, or load the included model's own .sdf",
        )
    models = root.findall("model") + [m for w in root.findall("world") for m in w.findall("model")]
    if not models:
        raise _refuse(file, "no <model> under <sdf> or its <world>")
    if len(models) > 1:
        names = ", ".join(repr(m.get("name", "")) for m in models[:8])
        raise _refuse(
            file,
            f"{len(models)} models ({names}); adaptarm reads one arm: save the arm's <model> in a file of its own",
        )
    model = models[0]
    nested = model.find("model")
    if nested is not None:
        raise _refuse(
            file,
            f"model {model.get('name', '')!r} nests model {nested.get('name', '')!r}; adaptarm reads one flat "
            "model: move the nested model's links and joints into the outer one (or load the arm's URDF)",
        )
    if (model.get("placement_frame") or "").strip():
        raise _refuse(file, f"model {model.get('name', '')!r} placement_frame= is not supported; remove it")
    return model


def _read_model(text: str, file: str) -> _Model:
    root = xml_root(text, file)
    version = _version(root, file)
    model = _the_model(root, file)
    found: dict[str, dict[str, ET.Element]] = {"link": {}, "joint": {}, "frame": {}}
    seen: set[str] = set()
    for tag, elements in found.items():
        for el in model.findall(tag):
            name = el.get("name", "")
            if not name or name in (MODEL, WORLD) or name in seen:
                why = (
                    "has no name"
                    if not name
                    else "is a reserved name"
                    if name in (MODEL, WORLD)
                    else "names two elements (links, joints and frames share one namespace)"
                )
                raise _refuse(file, f"{tag} {name!r} {why}")
            seen.add(name)
            elements[name] = el
    if len(found["link"]) > MAX_LINKS:
        raise _refuse(file, f"{len(found['link'])} links; adaptarm reads models of at most {MAX_LINKS} links")
    return _Model(file, model.get("name", ""), version, model, found["link"], found["joint"], found["frame"])


def _body(m: _Model, name: str, what: str) -> str:
    """The link a frame, joint or link name is fixed to (``__model__`` or ``world`` as such)."""
    seen: list[str] = []
    while name not in m.links:
        if name in (MODEL, WORLD):
            return name
        if name in seen:
            raise _refuse(m.file, f"{what}: attached_to forms a cycle: {' -> '.join([*seen, name])}")
        seen.append(name)
        if name in m.frames:
            name = (m.frames[name].get("attached_to") or "").strip() or MODEL
        elif name in m.joints:
            name = _name(m.joints[name], "child")
        else:
            raise _refuse(
                m.file, f"{what} names {name!r}, which is no link, joint or frame of model {m.name!r}"
            )
    return name


def _joint_ends(m: _Model) -> dict[str, tuple[str, str, str]]:
    """Joint name -> (type, parent link or ``world``, child link); unsupported types refused."""
    out = {}
    for name, el in m.joints.items():
        kind = el.get("type", "")
        if kind not in (*MOVING, "fixed"):  # ball, universal, revolute2, screw, gearbox, ...
            raise _refuse(
                m.file,
                f"joint {name!r} has type {kind!r}, which adaptarm does not support (supported: revolute, "
                "continuous, prismatic, fixed); model it as revolute or prismatic joints, or make it fixed",
            )
        parent = _body(m, _name(el, "parent"), f"joint {name!r} <parent>")
        child = _body(m, _name(el, "child"), f"joint {name!r} <child>")
        if parent == MODEL or child in (MODEL, WORLD):
            raise _refuse(
                m.file, f"joint {name!r} joins {parent!r} to {child!r}: a joint joins links (or world)"
            )
        out[name] = (kind, parent, child)
    return out


def _placements(m: _Model) -> dict[str, pin.SE3]:
    """Every link, joint and frame in the model frame, ``relative_to`` chains resolved."""
    graph: dict[str, tuple[pin.SE3, str, str]] = {}  # name -> (pose, relative to, what)
    for kind, elements in (("link", m.links), ("joint", m.joints), ("frame", m.frames)):
        for name, el in elements.items():
            pose, rel = _pose(el, f"{kind} {name!r}", m.file)
            if not rel:  # the defaults: a link's model, a joint's child, a frame's attached_to
                default = {"link": MODEL, "joint": _name(el, "child"), "frame": el.get("attached_to") or ""}
                rel = default[kind].strip() or MODEL
            graph[name] = (pose, rel, f"{kind} {name!r}")
    out = {MODEL: pin.SE3.Identity()}
    for start in graph:
        chain: list[str] = []
        name = start
        while name not in out:
            if name not in graph:
                raise _refuse(
                    m.file,
                    f"{graph[chain[-1]][2]} <pose relative_to={name!r}>: no link, joint or frame of model "
                    f"{m.name!r} is named {name!r}",
                )
            if name in chain:
                loop = " -> ".join([*chain[chain.index(name) :], name])
                raise _refuse(
                    m.file, f"the <pose relative_to> of {graph[name][2]} goes round a cycle: {loop}"
                )
            chain.append(name)
            name = graph[name][1]
        for name in reversed(chain):
            out[name] = out[graph[name][1]] * graph[name][0]
    return out


def _origin(parent: ET.Element, x: pin.SE3) -> None:
    rpy = pin.rpy.matrixToRpy(x.rotation)
    ET.SubElement(
        parent,
        "origin",
        xyz=" ".join(repr(float(v)) for v in x.translation),
        rpy=" ".join(repr(float(v)) for v in rpy),
    )


def _inertial(m: _Model, name: str, urdf_link: ET.Element, x_urdf_link: pin.SE3) -> None:
    """The link's ``<inertial>`` in its URDF frame ``x_urdf_link`` (the SDF frame in the URDF one)."""
    inertial = m.links[name].find("inertial")
    if inertial is None:
        return
    where = f"link {name!r} <inertial>"
    if _is_true(inertial.get("auto")):
        raise _refuse(
            m.file,
            f"{where} auto=true (from the collision geometry) is not computed by adaptarm; give <mass> and "
            "<inertia> (gz sdf -p --expand-auto-inertials prints them)",
        )
    pose, rel = _pose(inertial, where, m.file)
    if rel:
        raise _refuse(
            m.file, f"{where} <pose relative_to={rel!r}>: an inertial's pose is relative to its link"
        )
    mass, ine = _scalar(inertial, "mass", None, where, m.file), inertial.find("inertia")
    moments = {
        k: _scalar(ine, k, None if k in ("ixx", "iyy", "izz") else 0.0, where + " <inertia>", m.file)
        for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
    }
    if mass is None or ine is None or None in moments.values():
        raise _refuse(
            m.file,
            f"{where} lacks <mass> or <inertia> ixx iyy izz: SDF's defaults (1 kg, unit moments) are "
            "placeholders, not the link's; give them",
        )
    el = ET.SubElement(urdf_link, "inertial")
    _origin(el, x_urdf_link * pose)
    ET.SubElement(el, "mass", value=repr(mass))
    ET.SubElement(el, "inertia", {k: repr(v) for k, v in moments.items()})


def _axis_xyz(m: _Model, name: str, x_joint: pin.SE3, placed: dict[str, pin.SE3]) -> np.ndarray:
    """The joint's unit axis in its own frame ``x_joint`` (model coordinates)."""
    axis = m.joints[name].find("axis")
    xyz_el = axis.find("xyz") if axis is not None else None
    where = f"joint {name!r} <axis><xyz>"
    xyz = np.array(_numbers(xyz_el.text, where, m.file) if xyz_el is not None else [0.0, 0.0, 1.0])
    xyz = xyz if xyz.size else np.array([0.0, 0.0, 1.0])
    if xyz.shape != (3,):
        raise _refuse(m.file, f"{where} has {xyz.size} numbers, not 3")
    frame = (xyz_el.get("expressed_in") or "").strip() if xyz_el is not None else ""
    if not frame and (
        m.version < (1, 5) or _is_true(axis.findtext("use_parent_model_frame") if axis is not None else None)
    ):
        frame = MODEL
    if frame:
        if frame not in placed or frame == WORLD:
            raise _refuse(m.file, f"{where} expressed_in={frame!r}: no link, joint or frame is named so")
        xyz = x_joint.rotation.T @ placed[frame].rotation @ xyz
    norm = float(np.linalg.norm(xyz))
    if not norm > 0:
        raise _refuse(m.file, f"{where} is 0 0 0: a moving joint needs a direction")
    return xyz / norm


def _limits(m: _Model, name: str, kind: str) -> tuple[str, dict[str, str], list[str]]:
    """The URDF type and ``<limit>`` attributes of a moving joint, and notes."""
    axis = m.joints[name].find("axis")
    lim = axis.find("limit") if axis is not None else None
    where = f"joint {name!r} <limit>"
    lo, hi = (_scalar(lim, k, None, where, m.file, finite=False) for k in ("lower", "upper"))
    attrs = {}
    for key in ("effort", "velocity"):  # negative (SDF's default) or infinite: none, the URDF's 0
        v = _scalar(lim, key, None, where, m.file, finite=False)
        attrs[key] = repr(v) if v is not None and 0 <= v < math.inf else "0"
    unset = [v is None or abs(v) >= NO_LIMIT for v in (lo, hi)]
    notes = []
    if kind == "revolute" and all(unset):
        kind = "continuous"
        notes.append(f"joint {name!r}: a revolute joint without limits (SDF's default), read as continuous")
    elif kind == "revolute" and any(unset):
        raise _refuse(
            m.file, f"{where} gives only one of lower and upper; give both, or neither (continuous)"
        )
    if kind != "continuous":
        attrs.update({k: repr(v) for k, v, u in (("lower", lo, unset[0]), ("upper", hi, unset[1])) if not u})
    return kind, attrs, notes


def _joint_extras(m: _Model, name: str, joint: ET.Element) -> list[str]:
    """``<dynamics>`` and ``<mimic>`` of a moving joint into the URDF ``joint``; notes."""
    axis = m.joints[name].find("axis")
    dyn = axis.find("dynamics") if axis is not None else None
    where = f"joint {name!r} <dynamics>"
    damping, friction = (_scalar(dyn, k, 0.0, where, m.file) for k in ("damping", "friction"))
    if damping or friction:
        ET.SubElement(joint, "dynamics", damping=repr(damping), friction=repr(friction))
    notes = []
    stiffness = _scalar(dyn, "spring_stiffness", 0.0, where, m.file)
    if stiffness:
        notes.append(f"joint {name!r}: its spring (<spring_stiffness> {stiffness:g}) is not simulated")
    mimic = axis.find("mimic") if axis is not None else None
    if mimic is not None:
        where = f"joint {name!r} <mimic>"
        if (mimic.get("axis") or "axis").strip() != "axis":
            raise _refuse(
                m.file, f"{where} axis={mimic.get('axis')!r}: only a leader's first axis exists here"
            )
        mult, off, ref = (
            _scalar(mimic, k, d, where, m.file)
            for k, d in (("multiplier", 1.0), ("offset", 0.0), ("reference", 0.0))
        )
        leader = (mimic.get("joint") or "").strip()
        ET.SubElement(joint, "mimic", joint=leader, multiplier=repr(mult), offset=repr(off - mult * ref))
    return notes


def _urdf_frames(m: _Model, ends: dict, placed: dict[str, pin.SE3]) -> dict[str, pin.SE3]:
    """Each link's URDF frame in the model: its SDF joint frame when a joint moves it."""
    frames = {link: placed[link] for link in m.links}
    frames[WORLD] = placed[WORLD]
    for name, (kind, _, child) in ends.items():
        if kind != "fixed":
            frames[child] = placed[name]
    return frames


def _root(m: _Model, ends: dict, robot: ET.Element, frames: dict[str, pin.SE3]) -> list[str]:
    """Fix a model joined to no world where the file places its root link; notes."""
    children = {child for _, _, child in ends.values()}
    roots = [link for link in m.links if link not in children]
    if len(roots) > 1 or (roots and any(parent == WORLD for _, parent, _ in ends.values())):
        raise _refuse(
            m.file,
            f"links {', '.join(map(repr, roots[:6]))} hang on no joint (free bodies); adaptarm simulates one "
            "fixed-base arm: join them by joints (the base to world), or remove them",
        )
    if not roots:
        return []
    root, world = roots[0], frames[WORLD]
    if not world.actInv(frames[root]).isIdentity(1e-15):
        joint = ET.SubElement(robot, "joint", name=f"world_to_{root}", type="fixed")
        ET.SubElement(joint, "parent", link=WORLD)
        ET.SubElement(joint, "child", link=root)
        _origin(joint, world.actInv(frames[root]))
    return [
        f"no joint fixes model {m.name!r} to the world: its root link {root!r} is fixed where the file places it"
    ]


def _joints(m: _Model, ends: dict, robot: ET.Element, frames, placed) -> list[str]:
    notes: list[str] = []
    for name, (kind, parent, child) in ends.items():
        if kind in MOVING:
            kind, attrs, more = _limits(m, name, kind)
            notes += more
        joint = ET.SubElement(robot, "joint", name=name, type=kind)
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=child)
        _origin(joint, frames[parent].actInv(frames[child]))
        if kind != "fixed":
            xyz = _axis_xyz(m, name, frames[child], placed)
            ET.SubElement(joint, "axis", xyz=" ".join(repr(float(v)) for v in xyz))
            ET.SubElement(joint, "limit", attrs)
            notes += _joint_extras(m, name, joint)
    return notes


def _tool_frames(m: _Model, robot: ET.Element, frames, placed) -> None:
    """Each ``<frame>`` attached to a link: a massless URDF link on a fixed joint."""
    names = set(m.joints)
    for name in m.frames:
        body = _body(m, name, f"frame {name!r} attached_to")
        if body not in m.links:
            continue  # attached to the model frame: a reference frame only
        ET.SubElement(robot, "link", name=name)
        joint_name = f"{body}_to_{name}"
        while joint_name in names:
            joint_name += "_"
        names.add(joint_name)
        joint = ET.SubElement(robot, "joint", name=joint_name, type="fixed")
        ET.SubElement(joint, "parent", link=body)
        ET.SubElement(joint, "child", link=name)
        _origin(joint, frames[body].actInv(placed[name]))


def sdf_to_urdf(text: str, file: str = "SDF") -> SdfTranslation:
    """Translate an SDF's one model to URDF XML (the subset of the module doc).

    Parameters
    ----------
    text : str
        The SDF XML.
    file : str
        The file name, for the messages.

    Returns
    -------
    SdfTranslation
        The URDF, each link's SDF frame in its URDF frame where they differ, notes.

    Raises
    ------
    ConfigError
        One line naming the element, for what the subset does not hold.
    """
    m = _read_model(text, file)
    ends = _joint_ends(m)
    placed = _placements(m)
    world_pose, rel = _pose(m.element, f"model {m.name!r}", file)
    if rel:
        raise _refuse(
            file, f"model {m.name!r} <pose relative_to={rel!r}>: give the model's pose in the world"
        )
    placed[WORLD] = world_pose.inverse()  # the world frame in the model's
    frames = _urdf_frames(m, ends, placed)
    robot = ET.Element("robot", name=m.name)
    offsets = {}
    for name in m.links:
        offset = frames[name].actInv(placed[name])  # the SDF link frame in its URDF frame
        _inertial(m, name, ET.SubElement(robot, "link", name=name), offset)
        if frames[name] is not placed[name]:
            offsets[name] = offset
    notes = ["read by adaptarm's SDF-to-URDF translation (this Pinocchio has no SDFormat)"]
    notes += _root(m, ends, robot, frames)
    notes += _joints(m, ends, robot, frames, placed)
    _tool_frames(m, robot, frames, placed)
    if any(el.get("link") == WORLD for el in robot.iter("parent")):
        robot.insert(0, ET.Element("link", name=WORLD))
    return SdfTranslation(ET.tostring(robot, encoding="unicode"), offsets, notes)


def load_translated_sdf(
    path: str | Path,
    *,
    locked_joints: Mapping[str, float] | None = None,
    gravity_m_s2: float | None = None,
) -> tuple[pin.Model, UrdfInfo, set[str]]:
    """An SDF file's model through :func:`sdf_to_urdf` and the URDF path (:func:`load_urdf_model`).

    Each link's Pinocchio body frame is then moved to where the SDF places the link.

    Parameters
    ----------
    path : path-like
        The SDF file (at most :data:`~adaptarm.model.robots.urdf.MAX_URDF_BYTES`).
    locked_joints : mapping, optional
        Joint name -> value (rad or m) to freeze.
    gravity_m_s2 : float, optional
        Gravity along ``-z`` [m/s^2].

    Returns
    -------
    tuple
        The model, the URDF facts (notes included) and the continuous joints' names.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(_KEY, f"file not found: {path}")
    sdf = sdf_to_urdf(read_text_capped(path, _KEY, MAX_URDF_BYTES), path.name)
    model, info, continuous = load_urdf_model(
        path, locked_joints=locked_joints, gravity_m_s2=gravity_m_s2, text=sdf.urdf
    )
    for link, offset in sdf.link_offsets.items():
        if model.existFrame(link, pin.FrameType.BODY):
            fid = model.getFrameId(link, pin.FrameType.BODY)
            model.frames[fid].placement = model.frames[fid].placement * offset
    info.notes += sdf.notes
    return model, info, continuous


def load_sdf_model(path: Path) -> tuple[pin.Model, UrdfInfo, list[str], dict]:  # pragma: no cover
    """The Pinocchio model of an SDF file by Pinocchio's own parser (needs ``pin.WITH_SDFORMAT``)."""
    root = xml_root(read_text_capped(path, _KEY, MAX_URDF_BYTES), path.name)
    link = root.find("model/link")
    if link is None:
        raise ConfigError(_KEY, f"{path.name}: no <model> with a <link>")
    root_link = link.get("name", "")
    try:
        built = pin.buildModelsFromSdf(str(path), root_link_name=root_link, geometry_types=[])
        model = built[0] if isinstance(built, tuple) else built
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(_KEY, f"cannot parse {path.name}: {first}") from None
    return model, info_from_model(model, path.name), [], {}
