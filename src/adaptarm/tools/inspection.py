"""``adaptarm inspect ROBOT``: what a robot model holds, before any run.

``ROBOT`` is a built-in name, a robot file (URDF, xacro, MJCF, SDF: see
:mod:`adaptarm.model.robots.loader`) or a TOML file with a ``[robot]`` table. The report
lists the joints (type, limits, effort and velocity limits), the frames with the candidate
tool frames marked, the total mass, a home pose inside the limits, the gravity torque there
against the effort limits, the rated payload, the friction model and warnings (inertias that
violate the triangle inequality, zero-mass links, missing effort limits, mimic joints).

A robot that cannot be simulated (links without inertials on the moving chain, a singular
mass matrix) is said so in the report's first line, and no starter is written. Gripper and
finger joints (mimic groups, fingers) are locked for the starter at a named value, and the
report says so. :func:`starter_scenario` writes a scenario that runs on the robot and
:func:`starter_sweep` a payload sweep from 0 to the rated payload (or, without one, to the
largest load the effort limits hold: :func:`payload_range`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.base.units import DEG_PER_RAD
from adaptarm.model import robots
from adaptarm.model.payload import inertia_problem
from adaptarm.model.robots.loader import LoadedModel, load_robot_model, simulability_problem
from adaptarm.model.robots.urdf import (
    TOOL_FRAME_HOW,
    UrdfInfo,
    arm_ends,
    default_tool_frame,
    gripper_lock_value,
    joint_limits,
    mimic_groups,
    parse_urdf,
    tool_frame_candidates,
)

__all__ = [
    "gravity_torque",
    "gripper_joints",
    "inspect",
    "inspect_builtin",
    "inspect_file",
    "inspect_urdf",
    "Inspection",
    "JointRow",
    "payload_range",
    "PAYLOAD_TORQUE_SHARE",
    "starter_scenario",
    "starter_sweep",
    "TARGET_RANGE_SHARE",
    "TARGET_STEP_MAX_RAD",
]

PAYLOAD_TORQUE_SHARE = 0.8  # the share of each effort limit the holding torque may take (the rest: motion)
TARGET_RANGE_SHARE = 0.1  # the starter moves each joint by this share of its range ...
TARGET_STEP_MAX_RAD = math.radians(20.0)  # ... at most 20 deg (a continuous joint: 20 deg)


@dataclass
class JointRow:
    name: str
    kind: str  # revolute, continuous, prismatic, mimic
    lower: float
    upper: float
    effort: float
    velocity: float
    note: str = ""


@dataclass
class Inspection:
    """Everything ``adaptarm inspect`` prints."""

    name: str
    source: str
    joints: list[JointRow]
    frames: list[tuple[str, str]]  # (name, parent joint name)
    candidates: list[str]
    tool_frame: str | None
    total_mass_kg: float
    home: np.ndarray
    gravity_home_Nm: np.ndarray
    effort_limits_Nm: np.ndarray
    gravity_m_s2: float
    rated_payload_kg: float | None
    friction: str
    warnings: list[str] = field(default_factory=list)
    urdf: str | None = None
    builtin: str | None = None
    locked_joints: dict = field(default_factory=dict)
    tool_note: str = ""
    refused: str | None = None  # why the robot cannot be simulated
    tool_problem: str = ""  # why no tool frame was picked
    notes: list[str] = field(default_factory=list)  # what the loader and inspect did on their own
    gripper_locks: dict = field(default_factory=dict)  # joint -> value locked for the starter
    friction_in_file: bool = False
    robot_options: dict = field(default_factory=dict)  # package_dirs, xacro_args for the starter
    payload_max_kg: float = 0.0
    payload_note: str = ""

    @property
    def n(self) -> int:
        return len(self.home)

    def text(self) -> str:
        out = [f"CANNOT BE SIMULATED: {self.refused}"] if self.refused else []
        out += [f"robot {self.name} ({self.source})", f"joints ({self.n} coordinates):"]
        width = max([28, *(len(j.name) for j in self.joints)])
        out.append(
            f"  {'name':{width}s} {'type':10s} {'lower':>10s} {'upper':>10s} {'effort':>9s} {'velocity':>9s}"
        )
        out += [f"  {j.name:{width}s} {_row(j)}" for j in self.joints]
        out.append("frames (* candidate tool frame, > default):")
        for name, parent in self.frames:
            mark = ">" if name == self.tool_frame else ("*" if name in self.candidates else " ")
            out.append(f"  {mark} {name}  (on {parent})")
        if self.tool_note:
            out.append(f"  tool (payload attach point): {self.tool_note}")
        elif self.tool_frame is None:
            out.append(f"  no unambiguous default tool frame: {self.tool_problem or TOOL_FRAME_HOW}")
        out.append(f"total mass: {self.total_mass_kg:.4g} kg; gravity {self.gravity_m_s2:g} m/s^2")
        out.append("home pose: " + _vector(self.home, self.joints))
        out.append("gravity torque at home vs effort limit:")
        for j, g, lim in zip(
            self.joints_independent, self.gravity_home_Nm, self.effort_limits_Nm, strict=True
        ):
            ratio = f"{abs(g) / lim:.0%}" if lim > 0 else "no limit"
            out.append(f"  {j.name:{width}s} {g:9.3f} N m  of {lim:8.4g}  ({ratio})")
        rated = "unknown" if self.rated_payload_kg is None else f"{self.rated_payload_kg:g} kg"
        out.append(f"rated payload: {rated}")
        if self.payload_note:
            out.append(
                f"payload range of the starter sweep: 0 to {self.payload_max_kg:g} kg ({self.payload_note})"
            )
        out.append(f"friction: {self.friction}")
        out += [f"note: {n}" for n in self.notes]
        out.append("warnings:" if self.warnings else "warnings: none")
        out += [f"  - {w}" for w in self.warnings]
        return "\n".join(out) + "\n"

    @property
    def joints_independent(self) -> list[JointRow]:
        return [j for j in self.joints if j.kind != "mimic"]


def _row(j: JointRow) -> str:
    if j.kind == "mimic":
        return f"{j.kind:10s} {'-':>10s} {'-':>10s} {'-':>9s}     -  {j.note}"
    if j.kind == "prismatic":
        lo, hi, unit = f"{j.lower:.4g} m", f"{j.upper:.4g} m", "m/s"
    elif math.isinf(j.lower) and math.isinf(j.upper):
        lo, hi, unit = "-inf", "inf", "rad/s"
    else:
        lo, hi, unit = f"{j.lower * DEG_PER_RAD:.1f} deg", f"{j.upper * DEG_PER_RAD:.1f} deg", "rad/s"
    eff = f"{j.effort:.4g}" if j.effort > 0 else "MISSING"
    vel = f"{j.velocity:>5.3g} {unit}" if 0 < j.velocity < 1e300 else "    -"
    return f"{j.kind:10s} {lo:>10s} {hi:>10s} {eff:>9s} {vel}" + (f"  {j.note}" if j.note else "")


def _vector(q: np.ndarray, joints: list[JointRow]) -> str:
    parts = []
    for v, j in zip(q, [j for j in joints if j.kind != "mimic"], strict=True):
        parts.append(f"{v:.4g} m" if j.kind == "prismatic" else f"{v * DEG_PER_RAD:.2f} deg")
    return "(" + ", ".join(parts) + ")"


def _model_warnings(model: pin.Model) -> list[str]:
    w = []
    for j in range(1, model.njoints):
        body = model.inertias[j]
        name = model.names[j]
        if body.mass <= 0:
            w.append(f"the body of joint {name!r} has zero mass")
        problem = inertia_problem(np.asarray(body.inertia), tol=1e-9)
        if problem:
            w.append(f"the body of joint {name!r}: {problem}")
    return w


def _urdf_warnings(info: UrdfInfo) -> list[str]:
    w = []
    for link in info.links.values():
        if link.mass_kg is None or link.mass_kg == 0:
            if link.mass_kg == 0 or link.name in {j.child for j in info.joints.values() if j.type != "fixed"}:
                w.append(f"link {link.name!r} has zero mass")
            continue
        problem = inertia_problem(link.inertia, tol=1e-12)
        if problem:
            w.append(f"link {link.name!r}: {problem}")
    for j in info.joints.values():
        if (
            j.type in ("revolute", "continuous", "prismatic")
            and not j.mimic
            and not (j.effort and j.effort > 0)
        ):
            w.append(f"joint {j.name!r} has no effort limit: set robot.torque_limits_Nm")
        if j.mimic:
            w.append(f"joint {j.name!r} mimics {j.mimic!r} (it has no coordinate of its own)")
    return w


def gravity_torque(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Generalized gravity ``g(q)``, in memory and time linear in the number of joints.

    The recursive Newton-Euler passes with zero velocity and acceleration and the base
    accelerated by ``-gravity`` (Featherstone, *Rigid Body Dynamics Algorithms*, 2008,
    Table 5.1; the same as ``pinocchio.computeGeneralizedGravity``), on Pinocchio's spatial
    algebra and joint models, without a ``pinocchio.Data``: a Data holds four ``nv^3`` tensors
    (second-order derivatives), 32 GB for a 1000-joint chain.

    Parameters
    ----------
    model : pinocchio.Model
        The model (mimic joints add their torque to the joint they follow).
    q : ndarray, shape (model.nq,)
        Configuration [rad or m].

    Returns
    -------
    ndarray, shape (model.nv,)
        ``g(q)`` [N m or N].
    """
    nj = model.njoints
    placements: list[pin.SE3] = [pin.SE3.Identity()] * nj
    subspaces: list[np.ndarray] = [np.zeros((6, 0))] * nj
    accel: list[pin.Motion] = [-model.gravity] * nj
    forces: list[pin.Force] = [pin.Force.Zero()] * nj
    for i in range(1, nj):  # forward pass: a_i = iXp a_p (eq. 5.8 with v = 0, qdd = 0)
        jm = model.joints[i]
        jd = jm.createData()
        jm.calc(jd, np.asarray(q, float))
        placements[i] = model.jointPlacements[i] * jd.M
        subspaces[i] = np.asarray(jd.S, float).reshape(6, -1)
        accel[i] = placements[i].actInv(accel[model.parents[i]])
        forces[i] = model.inertias[i] * accel[i]
    tau = np.zeros(model.nv)
    for i in range(nj - 1, 0, -1):  # backward pass: tau_i = S_i^T f_i, f_p += pXi* f_i (eqs. 5.9-5.11)
        jm = model.joints[i]
        width = subspaces[i].shape[1]
        if width:
            tau[jm.idx_v : jm.idx_v + width] += subspaces[i].T @ forces[i].vector
        if model.parents[i] > 0:
            p = model.parents[i]
            forces[p] = forces[p] + placements[i].act(forces[i])
    return tau


def _from_model(
    model: pin.Model,
    *,
    name: str,
    source: str,
    limits: np.ndarray,
    continuous: set[str],
    effort: np.ndarray,
    home: np.ndarray,
    candidates: list[str],
    tool_frame: str | None,
    rated: float | None,
    friction: str,
    warnings: list[str],
) -> Inspection:
    rows: list[JointRow] = []
    k = 0
    for j in range(1, model.njoints):
        jm = model.joints[j]
        jn = model.names[j]
        if jm.nv == 0:
            rows.append(JointRow(jn, "mimic", math.nan, math.nan, 0.0, 0.0, "mimic joint"))
            continue
        kind = "prismatic" if "JointModelP" in jm.shortname() else "revolute"
        if jn in continuous:
            kind = "continuous"
        rows.append(
            JointRow(
                jn,
                kind,
                float(limits[k, 0]),
                float(limits[k, 1]),
                float(effort[k]),
                float(model.velocityLimit[jm.idx_v]),
            )
        )
        k += 1
    frames = [
        (f.name, model.names[f.parentJoint])
        for f in model.frames
        if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)
    ]
    g = gravity_torque(model, home)
    mass = float(sum(model.inertias[j].mass for j in range(model.njoints)))
    return Inspection(
        name=name,
        source=source,
        joints=rows,
        frames=frames,
        candidates=candidates,
        tool_frame=tool_frame,
        total_mass_kg=mass,
        home=np.asarray(home, float),
        gravity_home_Nm=g,
        effort_limits_Nm=np.asarray(effort, float),
        gravity_m_s2=float(np.linalg.norm(model.gravity.linear)),
        rated_payload_kg=rated,
        friction=friction,
        warnings=warnings,
    )


def inspect_builtin(name: str) -> Inspection:
    r = robots.get(name)
    model = r.bare_model
    tool = None
    for f in model.frames:
        if f.parentJoint == r.tool_joint_id and f.placement.isApprox(r.tool_placement):
            tool = f.name
    candidates = [
        f.name
        for f in model.frames
        if f.parentJoint == r.tool_joint_id
        and f.type == pin.FrameType.BODY
        and "finger" not in f.name.lower()
    ]
    w = [f"{m}" for m in _model_warnings(model)] if not r.source.startswith("example-robot-data") else []
    if r.source.startswith("example-robot-data"):
        urdf_path = r.source.split(": ", 1)[1].split(" (")[0]
        from adaptarm.model.robots.arms import erd_urdf

        info, _ = parse_urdf(erd_urdf(urdf_path).read_text(encoding="utf-8"), Path(urdf_path).name)
        w = _urdf_warnings(info)
    ins = _from_model(
        model,
        name=name,
        source=r.source or r.description,
        limits=np.asarray(r.position_limits_rad),
        continuous=set(),
        effort=np.asarray(r.torque_limits_Nm),
        home=r.home_pose,
        candidates=candidates,
        tool_frame=tool or f"joint {model.names[r.tool_joint_id]} + tool placement",
        rated=r.rated_payload_kg or None,
        friction=r.friction_model.describe() + ("" if r.friction else " (off unless robot.friction = true)"),
        warnings=w,
    )
    ins.builtin = name
    ins.tool_frame = tool
    if tool is None:
        p = np.asarray(r.tool_placement.translation)
        ins.tool_note = f"frame of joint {model.names[r.tool_joint_id]!r} offset by ({', '.join(f'{x:.4g}' for x in p)}) m"
    return ins


def gripper_joints(loaded: LoadedModel, keep: set[str]) -> dict[str, tuple[float, str]]:
    """Movable gripper joints of a model and where to lock them: joint -> (value, its name).

    A gripper joint is the primary of a mimic group or a joint whose child link is a finger
    (:meth:`UrdfInfo.is_finger`: named finger/jaw/knuckle, moved by a mimic joint, or a
    mimicked prismatic joint). Joints in ``keep`` are left alone; a model of only gripper
    joints is left alone too (it is a gripper, not an arm with one).
    """
    model, info = loaded.model, loaded.info
    primaries = set(mimic_groups(info))
    out = {}
    for j in range(1, model.njoints):
        name = model.names[j]
        joint = info.joints.get(name)
        if model.joints[j].nv == 0 or joint is None or name in keep or joint.mimic:
            continue
        if name in primaries or info.is_finger(joint.child):
            out[name] = gripper_lock_value(joint)
    if len(out) == model.nv:
        return {}
    return out


def payload_range(
    model: pin.Model, tool_frame: str, poses: list[np.ndarray], effort: np.ndarray
) -> tuple[float, str]:
    """The largest point mass at ``tool_frame`` held within ``PAYLOAD_TORQUE_SHARE`` of the limits.

    For each pose ``q`` the holding torque is ``g(q) + m J_tool(q)^T [0, 0, g0]`` (a point mass
    ``m`` adds ``m`` times the gravity torque of 1 kg at the tool); ``m`` is the largest value
    with ``|g(q) + m g_1(q)| <= PAYLOAD_TORQUE_SHARE * tau_max`` for every joint and pose, capped at
    a third of the arm's mass and rounded down to two significant digits. This is an estimate
    from the file, not a rated payload.
    """
    loaded = pin.Model(model)
    frame = loaded.frames[loaded.getFrameId(tool_frame)]
    loaded.inertias[frame.parentJoint] = loaded.inertias[frame.parentJoint] + frame.placement.act(
        pin.Inertia(1.0, np.zeros(3), np.zeros((3, 3)))
    )
    best = math.inf
    for q in poses:  # g(q) without a pinocchio.Data: its nv^3 tensors would not fit a long chain
        g0 = gravity_torque(model, q)
        g1 = gravity_torque(loaded, q) - g0
        for a, b, lim in zip(g0, g1, effort, strict=True):
            room = PAYLOAD_TORQUE_SHARE * lim - abs(a)
            if abs(b) > 1e-12:
                best = min(best, room / abs(b))
    arm = float(sum(model.inertias[j].mass for j in range(model.njoints)))
    how = (
        f"no rated payload: the largest point load at {tool_frame} whose holding torque at home and at "
        f"the starter's target stays within {PAYLOAD_TORQUE_SHARE:.0%} of the effort limits, "
        "capped at 1/3 of the arm's mass"
    )
    best = min(best, arm / 3.0)
    if not math.isfinite(best) or best <= 0:
        return 0.0, how
    digits = 1 - int(math.floor(math.log10(best)))
    return math.floor(best * 10**digits) / 10**digits, how


def _load_for_starter(path: Path, locked: dict, gravity, opts: dict) -> tuple[LoadedModel, dict]:
    """The model with the user's locks, then with its gripper joints locked too."""
    loaded = load_robot_model(path, locked_joints=locked or None, gravity_m_s2=gravity, **opts)
    grip = gripper_joints(loaded, set(locked))
    if grip:
        both = {**locked, **{k: v for k, (v, _) in grip.items()}}
        loaded = load_robot_model(path, locked_joints=both, gravity_m_s2=gravity, **opts)
        loaded.notes.append(
            "gripper joints locked for the starter (robot.locked_joints): "
            + ", ".join(f"{k} at {v:g} ({label})" for k, (v, label) in grip.items())
        )
    return loaded, grip


def _file_friction_text(model: pin.Model, kind: str) -> tuple[str, bool]:
    damping, coulomb = np.array(model.damping), np.array(model.friction)
    if not (np.any(damping) or np.any(coulomb)):
        return f"none in the {kind.upper()} file", False
    what = "<dynamics>" if kind != "mjcf" else "joint damping and frictionloss"
    return (
        f"viscous_coulomb from {what}: damping {damping.tolist()} N m s/rad, friction {coulomb.tolist()} N m "
        "(a starter turns it on when its trial runs end ok with it)",
        True,
    )


def inspect_file(
    path: str | Path,
    *,
    locked_joints: dict | None = None,
    tool_frame: str | None = None,
    gravity_m_s2: float | None = None,
    rated_payload_kg: float | None = None,
    package_dirs: dict | None = None,
    xacro_args: dict | None = None,
) -> Inspection:
    """Inspect a robot file (URDF, xacro, MJCF, SDF) as its starter scenario will run it."""
    import warnings as _w

    path = Path(path)
    opts = {"package_dirs": package_dirs or None, "xacro_args": xacro_args or None}
    loaded, grip = _load_for_starter(path, dict(locked_joints or {}), gravity_m_s2, opts)
    model, info, continuous = loaded.model, loaded.info, loaded.continuous
    with _w.catch_warnings():
        _w.simplefilter("ignore")
        limits = joint_limits(model, info, continuous, path.name)
    home = loaded.named_poses(limits)["home"]
    effort = np.array(
        [model.effortLimit[model.joints[j].idx_v] for j in range(1, model.njoints) if model.joints[j].nv > 0]
    )
    chosen, problem = tool_frame, ""
    if chosen is None:
        try:
            chosen = default_tool_frame(model, info)
        except ConfigError as exc:
            chosen, problem = None, str(exc).split(": ", 1)[1]
        ends = arm_ends(model, info)
        if chosen is not None and len(ends) > 1:
            loaded.notes.append(
                f"tool frame {chosen}: the deepest of the arm chain's ends ({', '.join(ends)}); "
                "--tool-frame NAME picks another"
            )
    friction, in_file = _file_friction_text(model, loaded.format)
    if loaded.urdf_based:
        warnings = _urdf_warnings(info)
    else:
        warnings = _model_warnings(model)
        names = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv > 0]
        warnings += [
            f"joint {n!r} has no effort limit: set robot.torque_limits_Nm"
            for n, t in zip(names, effort, strict=True)
            if not (math.isfinite(t) and t > 0)
        ]
    warnings += [
        f"joint {jn!r} is continuous: mapped to a revolute joint without limits" for jn in sorted(continuous)
    ]
    ins = _from_model(
        model,
        name=model.name or path.name.split(".")[0],
        source=str(path),
        limits=limits,
        continuous=continuous,
        effort=effort,
        home=home,
        candidates=tool_frame_candidates(model, info),
        tool_frame=chosen,
        rated=rated_payload_kg,
        friction=friction,
        warnings=warnings,
    )
    ins.urdf, ins.tool_problem, ins.notes, ins.friction_in_file = str(path), problem, loaded.notes, in_file
    auto = {k: v for k, v in info.auto_locked.items() if k in mimic_groups(info)}  # primaries only
    ins.locked_joints = {**auto, **dict(locked_joints or {}), **{k: v for k, (v, _) in grip.items()}}
    ins.gripper_locks = grip
    ins.robot_options = {k: dict(v) for k, v in opts.items() if v}
    ins.refused = simulability_problem(loaded, home)
    if chosen is not None and model.existFrame(chosen) and ins.refused is None:
        ins.payload_max_kg, ins.payload_note = _payload(ins, model, chosen, effort)
    return ins


def _payload(ins: Inspection, model: pin.Model, tool: str, effort: np.ndarray) -> tuple[float, str]:
    if ins.rated_payload_kg:
        return float(ins.rated_payload_kg), "the rated payload"
    if np.any(~(effort > 0)) or np.any(~np.isfinite(effort)):
        return 0.0, ""
    return payload_range(model, tool, [ins.home, _target(ins)], effort)


inspect_urdf = inspect_file  # the 0.1 name


def inspect(
    spec: str,
    *,
    tool_frame: str | None = None,
    xacro_args: dict | None = None,
    package_dirs: dict | None = None,
) -> Inspection:
    """Inspect a built-in name, a robot file or a robot TOML (a ``[robot]`` table).

    ``tool_frame``, ``xacro_args`` and ``package_dirs`` (relative paths: from the working
    folder) apply to a robot file; a starter written from the inspection keeps them.
    """
    file_options = {"tool_frame": tool_frame, "xacro_args": xacro_args, "package_dirs": package_dirs}
    if spec in robots.names():
        given = [k for k, v in file_options.items() if v]
        if given:
            raise ConfigError(
                f"--{given[0].replace('_', '-')}", "applies to robot files only, not to a built-in"
            )
        return inspect_builtin(spec)
    path = Path(spec)
    if path.suffix.lower() == ".toml":
        if xacro_args or package_dirs:
            raise ConfigError("--xacro-arg", "give robot.xacro_args / robot.package_dirs in the TOML file")
        return _inspect_toml(path, tool_frame)
    if path.name.lower().endswith(".xacro") or path.suffix.lower() in (".urdf", ".xml", ".mjcf", ".sdf"):
        if not path.is_file():
            raise ConfigError("ROBOT", f"file not found: {path}")
        dirs = {k: Path(v).resolve() for k, v in (package_dirs or {}).items()}
        return inspect_file(path, tool_frame=tool_frame, xacro_args=xacro_args, package_dirs=dirs)
    raise ConfigError(
        "ROBOT",
        f"{spec!r} is not a built-in robot ({', '.join(robots.names())}), a robot file (.urdf, .xacro, "
        ".xml/.mjcf, .sdf) or a .toml file",
    )


def _inspect_toml(path: Path, tool_frame: str | None) -> Inspection:
    from adaptarm.scenario import scenarios

    raw = scenarios.read_toml(path, "robot")
    if not isinstance(raw.get("robot"), dict):
        raise ConfigError("robot", "the TOML file has no [robot] table", str(path))
    rs = scenarios.from_dict({"robot": raw["robot"]}, source=str(path)).robot
    if not rs.urdf:
        ins = inspect_builtin(rs.name)
        if rs.torque_limits_Nm:
            if len(rs.torque_limits_Nm) != ins.n or min(rs.torque_limits_Nm) <= 0:
                raise ConfigError(
                    "robot.torque_limits_Nm",
                    f"{rs.name} has {ins.n} joints; expected {ins.n} positive values",
                    str(path),
                )
            ins.effort_limits_Nm = np.asarray(rs.torque_limits_Nm, float)
            ins.robot_options["torque_limits_Nm"] = list(rs.torque_limits_Nm)
        return ins
    here = lambda p: Path(p) if Path(p).is_absolute() else path.parent / p  # noqa: E731
    ins = inspect_file(
        here(rs.urdf),
        locked_joints=rs.locked_joints or None,
        tool_frame=tool_frame or rs.tool_frame or None,
        gravity_m_s2=rs.gravity_m_s2,
        package_dirs={k: here(v) for k, v in rs.package_dirs.items()},
        xacro_args=rs.xacro_args,
    )
    if rs.torque_limits_Nm:
        ins.effort_limits_Nm = np.asarray(rs.torque_limits_Nm, float)
        ins.warnings = [w for w in ins.warnings if "no effort limit" not in w]
        ins.robot_options["torque_limits_Nm"] = list(rs.torque_limits_Nm)
        if ins.tool_frame and ins.refused is None and len(ins.effort_limits_Nm) == ins.n:
            ins.payload_max_kg, ins.payload_note = _payload(
                ins, _model_of(ins), ins.tool_frame, ins.effort_limits_Nm
            )
    return ins


def _model_of(ins: Inspection) -> pin.Model:
    opts = {k: v for k, v in ins.robot_options.items() if k in ("package_dirs", "xacro_args")}
    locked = ins.locked_joints or None
    return load_robot_model(ins.urdf, locked_joints=locked, gravity_m_s2=ins.gravity_m_s2, **opts).model


def _num(x: float) -> str:
    """Six significant digits when they give ``x`` back exactly, else the shortest exact form
    (a lock at a limit must not be rounded outside it)."""
    short = f"{x:.6g}"
    return short if float(short) == float(x) else repr(float(x))


def _toml_list(v) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _toml_table(d: dict) -> str:
    def val(v):
        return (
            _num(v)
            if isinstance(v, (int, float))
            else f'"{Path(v).as_posix() if isinstance(v, Path) else v}"'
        )

    return "{" + ", ".join(f'"{k}" = {val(v)}' for k, v in d.items()) + "}"


def _check_starter(ins: Inspection) -> None:
    """Refuse a starter that could not run (one line naming the reason)."""
    if ins.refused:
        raise ConfigError("robot", f"no starter written: {ins.refused}")
    if ins.builtin:
        return
    if ins.tool_frame is None:
        raise ConfigError("robot.tool_frame", f"no starter written: {ins.tool_problem}")
    missing = [j.name for j, t in zip(ins.joints_independent, ins.effort_limits_Nm, strict=True) if not t > 0]
    if missing:
        raise ConfigError(
            "robot.torque_limits_Nm",
            f"no starter written: the file gives no effort limit for {', '.join(missing)}; write a robot TOML "
            f"([robot] urdf = ..., torque_limits_Nm = [{ins.n} values]) and inspect that",
        )


def _robot_lines(ins: Inspection, out_path: Path, friction: bool) -> list[str]:
    if ins.builtin:
        extra = ins.robot_options.get("torque_limits_Nm")
        return [f'name = "{ins.builtin}"'] + ([f"torque_limits_Nm = {_toml_list(extra)}"] if extra else [])
    here = out_path.resolve().parent

    def rel(p) -> str:  # relative to the scenario, unless that climbs out of three folders
        r = Path(os.path.relpath(Path(p).resolve(), here)).as_posix()
        return Path(p).resolve().as_posix() if r.startswith("../../../") else r

    lines = [
        f'urdf = "{rel(ins.urdf)}"',
        f'tool_frame = "{ins.tool_frame}"   # candidates: {", ".join(ins.candidates)}',
    ]
    if ins.locked_joints:
        lines.append("locked_joints = " + _toml_table(ins.locked_joints))
        if ins.gripper_locks:
            lines.append(
                "# gripper joints locked by inspect: "
                + ", ".join(f"{k} at {v:g} ({label})" for k, (v, label) in ins.gripper_locks.items())
            )
    if ins.robot_options.get("package_dirs"):
        lines.append(
            "package_dirs = " + _toml_table({k: rel(v) for k, v in ins.robot_options["package_dirs"].items()})
        )
    if ins.robot_options.get("xacro_args"):
        lines.append("xacro_args = " + _toml_table(ins.robot_options["xacro_args"]))
    if ins.robot_options.get("torque_limits_Nm"):
        lines.append(f"torque_limits_Nm = {_toml_list(ins.robot_options['torque_limits_Nm'])}")
    if friction:
        lines.append("friction = true   # the file's damping and friction (viscous_coulomb)")
    elif ins.friction_in_file:
        lines.append(
            "friction = false   # the file has damping and friction: see the note of adaptarm inspect"
        )
    return lines


def starter_scenario(ins: Inspection, out_path: str | Path, *, trial: bool = True) -> str:
    """TOML text of a scenario that runs on the inspected robot (paths relative to ``out_path``).

    When the file has damping or friction, the starter turns it on. With ``trial``, inspect
    then runs the starter once: the controllers do not model friction, and when the run does
    not end ``ok`` with it but does without it, the starter keeps friction off; either way a
    note (printed by ``inspect``) says which and why.

    Raises :class:`ConfigError` (nothing written) for a robot that cannot be simulated, has no
    unambiguous tool frame or lacks effort limits.
    """
    _check_starter(ins)
    out_path = Path(out_path)
    text = _starter_text(ins, out_path, friction=ins.friction_in_file)
    if not (ins.friction_in_file and trial):
        return text
    status, why = _trial(text, out_path)
    if status == "ok":
        ins.notes.append(
            "friction on in the starter (the file's damping and friction); its trial runs (0 kg and the starter's payload) did not fail"
        )
        return text
    off = _starter_text(ins, out_path, friction=False)
    status_off, _ = _trial(off, out_path)
    if status_off != "ok":
        ins.notes.append(
            f"friction on in the starter; a trial run ended {status!r} ({why}), and without friction too"
        )
        return text
    ins.notes.append(
        f"friction OFF in the starter: with the file's damping and friction a trial run ended {status!r} "
        f"({why}); the controllers do not model friction (docs/robots.md, 'Starter scenarios')"
    )
    return off


def _trial(text: str, out_path: Path) -> tuple[str, str]:
    """The first failing status (and why) of the starter's runs with its payload and with none (the
    sweep's ends); ``"ok"`` when neither fails (a torque-limited or still-converging run is a run)."""
    import tomllib

    from adaptarm.scenario import build, scenarios
    from adaptarm.sim.verdict import is_failure

    sc = scenarios.from_dict(tomllib.loads(text), source=str(out_path.resolve()))
    for mass in (sc.payload.mass_kg, 0.0):  # the two ends of the starter sweep
        res = build.run(sc.with_overrides({"payload.mass_kg": mass}))
        if is_failure(res.status):
            return res.status, f"payload {mass:g} kg: " + (res.message or "").split("\n")[0]
    return "ok", ""


def _starter_text(ins: Inspection, out_path: Path, *, friction: bool) -> str:
    lines = [
        f'name = "{ins.name}-starter"',
        f'description = "Starter scenario written by adaptarm inspect for {ins.name}."',
        "",
        "[robot]",
        *_robot_lines(ins, out_path, friction),
    ]
    if ins.gravity_m_s2 != 9.81:
        lines.append(f"gravity_m_s2 = {ins.gravity_m_s2:g}")
    friction_table, sim_lines = _friction_lines(ins, lines, out_path) if friction else ([], [])
    if friction_table:
        lines = [x for x in lines if not x.startswith("friction = true")] + friction_table
    mass = ins.rated_payload_kg or ins.payload_max_kg or 1.0
    why = "the rated payload" if ins.rated_payload_kg else (ins.payload_note or "a guess")
    lines += [
        "",
        "[payload]",
        f"mass_kg = {mass:g}   # {why}",
        "",
        "[controller]",
        'type = "egeland"',
        'mode = "position_velocity"',
        "bandwidth_rad_s = 20.0   # every gain follows from the bandwidth and M_ii at the design pose",
        "damping_ratio = 1.0",
        "",
        "[estimator]",
        'parameters = "mass"',
        "",
        "[reference]",
        'type = "quintic"',
        f'start_pose = "{"home" if not ins.builtin else _first_pose(ins.builtin)}"',
    ]
    target = _target(ins)
    names = [j.name for j in ins.joints_independent]
    lines.append(
        "target_joints = {"
        + ", ".join(f'"{n}" = {_num(v)}' for n, v in zip(names, target, strict=True))
        + "}"
        "   # rad or m: home + min(10 % of the range, 20 deg), inside the limits"
    )
    lines += [
        "move_time_s = 2.0",
        "",
        "[measurement]",
        'mode = "position_velocity"',
        "",
        "[simulation]",
        "duration_s = 3.0",
        f"sample_period_s = {SAMPLE_PERIOD_S:g}",
        *sim_lines,
        "",
    ]
    return "\n".join(lines)


SAMPLE_PERIOD_S = 0.001
_DECIMAL_DIVISORS = (1, 2, 4, 5, 8, 10, 16, 20, 25, 40, 50, 80, 100)  # T / k is a short decimal


def _friction_robot(lines: list[str], out_path: Path):
    import tomllib

    from adaptarm.scenario import build, scenarios

    raw = tomllib.loads("\n".join(lines))
    return build.build_robot(scenarios.from_dict({"robot": raw["robot"]}, source=str(out_path.resolve())))


def _friction_lines(ins: Inspection, lines: list[str], out_path: Path) -> tuple[list[str], list[str]]:
    """Friction of the file kept on: ``([robot.friction] lines, [simulation] lines)``.

    RK4 is stable for a step ``h < 2.78 M_ii / slope_i`` (:func:`check_friction_step`), the
    slope of smoothed Coulomb friction being ``B + Fc / s``. The starter takes the shortest
    step ``T / k`` (``k`` in :data:`_DECIMAL_DIVISORS`, at most 10) inside 90 % of that limit;
    when even ``T / 10`` is too long, it widens the Coulomb smoothing ``s`` to the smallest
    value stable at ``T / 10`` (a [robot.friction] table with the file's B and Fc) and says so.
    """
    from adaptarm.sim.plant import friction_step_limit_s

    robot = _friction_robot(lines, out_path)
    h_max = friction_step_limit_s(robot)
    need = SAMPLE_PERIOD_S / (0.9 * h_max)
    steps = next((k for k in _DECIMAL_DIVISORS if k >= need and k <= 10), None)
    table: list[str] = []
    if steps is None:
        steps, h = 10, SAMPLE_PERIOD_S / 10
        fm = robot.friction_model
        lim = np.clip(robot.position_limits_rad, -np.pi, np.pi)
        m_ii = np.diag(robot.mass_matrix(np.mean(lim, axis=1)))
        room = 0.9 * 2.78 * m_ii / h - fm.viscous_Nms_per_rad
        if np.any(room <= 0):
            raise ConfigError(
                "robot.friction",
                f"no starter written: the file's viscous friction needs an RK4 step below {h_max:.3g} s; "
                "give a [robot.friction] table",
            )
        smooth = float(np.max(fm.coulomb_Nm / room))
        smooth = math.ceil(smooth * 10 ** (1 - math.floor(math.log10(smooth)))) / 10 ** (
            1 - math.floor(math.log10(smooth))
        )
        table = [
            "",
            "[robot.friction]   # the file's damping and friction; Coulomb smoothed so RK4 stays stable at T / 10",
            'model = "viscous_coulomb"',
            f"viscous_Nms_per_rad = {_toml_list(fm.viscous_Nms_per_rad)}",
            f"coulomb_Nm = {_toml_list(fm.coulomb_Nm)}",
            f"coulomb_smoothing_rad_s = {smooth:g}   # Fc tanh(qd / s); the file's 1e-3 rad/s needs h < {h_max:.3g} s",
        ]
        ins.notes.append(
            f"the starter's Coulomb friction is smoothed over {smooth:g} rad/s: with the default 1e-3 rad/s, "
            f"RK4 needs a step below {h_max:.3g} s"
        )
    sim = (
        []
        if steps == 1
        else [
            f"plant_step_s = {SAMPLE_PERIOD_S / steps:g}   # T / {steps}: inside RK4's stability limit under the "
            "file's friction (adaptarm.sim.plant.check_friction_step)"
        ]
    )
    return table, sim


def starter_sweep(ins: Inspection, scenario_path: str | Path, out_path: str | Path, steps: int = 5) -> str:
    """TOML text of a payload sweep over the starter scenario: ``steps`` masses from 0 kg.

    The top mass is the rated payload, or :func:`payload_range`'s estimate (printed by inspect).
    """
    _check_starter(ins)
    top = ins.rated_payload_kg or ins.payload_max_kg
    if not top or top <= 0:
        raise ConfigError("--sweep-out", f"no payload range for {ins.name}: {ins.payload_note or 'unknown'}")
    rel = os.path.relpath(Path(scenario_path).resolve(), Path(out_path).resolve().parent)
    masses = [float(f"{m:.6g}") for m in np.linspace(0.0, top, steps)]  # a grid, not a limit: rounded
    return "\n".join(
        [
            f'name = "{ins.name}-payload"',
            f'description = "Payload sweep written by adaptarm inspect: 0 to {top:g} kg ({ins.payload_note or "rated"})."',
            f'base = "{Path(rel).as_posix()}"',
            'metrics = ["max_abs_tracking_error_deg", "rms_tracking_error_deg", "peak_abs_torque_Nm"]',
            "",
            "[grid]",
            f'"payload.mass_kg" = {_toml_list(masses)}',
            "",
        ]
    )


def _first_pose(name: str) -> str:
    r = robots.get(name)
    for key in ("home", "start", "zero"):
        if key in r.poses:
            return key
    return next(iter(r.poses))


def _target(ins: Inspection) -> np.ndarray:
    """The starter's target: each joint moved by min(10 % of its range, 20 deg); a slider by 10 %."""
    out = []
    for q, j in zip(ins.home, ins.joints_independent, strict=True):
        if math.isinf(j.lower) or math.isinf(j.upper):
            out.append(q + TARGET_STEP_MAX_RAD)
            continue
        step = TARGET_RANGE_SHARE * (j.upper - j.lower)
        step = step if j.kind == "prismatic" else min(step, TARGET_STEP_MAX_RAD)
        t = q + step if q + step <= j.upper else q - step
        out.append(min(max(t, j.lower), j.upper))
    return np.array(out)
