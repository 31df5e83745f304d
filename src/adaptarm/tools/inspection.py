"""``adaptarm inspect ROBOT``: what a robot model holds, before any run.

``ROBOT`` is a built-in name, a URDF file or a TOML file with a ``[robot]`` table. The report
lists the joints (type, limits, effort and velocity limits), the frames with the candidate
tool frames marked, the total mass, a home pose inside the limits, the gravity torque there
against the effort limits, the rated payload, the friction model and warnings (inertias that
violate the triangle inequality, zero-mass links, missing effort limits, mimic joints).
:func:`starter_scenario` writes a scenario that runs on the robot.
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
from adaptarm.model.robots.urdf import (
    UrdfInfo,
    home_pose,
    joint_limits,
    load_urdf_model,
    parse_urdf,
    tool_frame_candidates,
)

__all__ = ["inspect", "inspect_builtin", "inspect_urdf", "Inspection", "JointRow", "starter_scenario"]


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

    @property
    def n(self) -> int:
        return len(self.home)

    def text(self) -> str:
        out = [f"robot {self.name} ({self.source})", f"joints ({self.n} coordinates):"]
        out.append(
            f"  {'name':28s} {'type':10s} {'lower':>10s} {'upper':>10s} {'effort':>9s} {'velocity':>9s}"
        )
        for j in self.joints:
            if j.kind == "prismatic":
                lo, hi, unit = f"{j.lower:.4g} m", f"{j.upper:.4g} m", "m/s"
            elif math.isinf(j.lower) and math.isinf(j.upper):
                lo, hi, unit = "-inf", "inf", "rad/s"
            else:
                lo, hi, unit = f"{j.lower * DEG_PER_RAD:.1f} deg", f"{j.upper * DEG_PER_RAD:.1f} deg", "rad/s"
            eff = f"{j.effort:.4g}" if j.effort > 0 else "MISSING"
            vel = f"{j.velocity:>5.3g} {unit}" if 0 < j.velocity < 1e300 else "    -"
            out.append(
                f"  {j.name:28s} {j.kind:10s} {lo:>10s} {hi:>10s} {eff:>9s} {vel}"
                + (f"  {j.note}" if j.note else "")
            )
        out.append("frames (* candidate tool frame, > default):")
        for name, parent in self.frames:
            mark = ">" if name == self.tool_frame else ("*" if name in self.candidates else " ")
            out.append(f"  {mark} {name}  (on {parent})")
        if self.tool_note:
            out.append(f"  tool (payload attach point): {self.tool_note}")
        elif self.tool_frame is None:
            out.append(
                "  no unambiguous default tool frame: set robot.tool_frame to one of "
                + ", ".join(self.candidates)
            )
        out.append(f"total mass: {self.total_mass_kg:.4g} kg; gravity {self.gravity_m_s2:g} m/s^2")
        out.append("home pose: " + _vector(self.home, self.joints))
        out.append("gravity torque at home vs effort limit:")
        for j, g, lim in zip(
            self.joints_independent, self.gravity_home_Nm, self.effort_limits_Nm, strict=True
        ):
            ratio = f"{abs(g) / lim:.0%}" if lim > 0 else "no limit"
            out.append(f"  {j.name:28s} {g:9.3f} N m  of {lim:8.4g}  ({ratio})")
        rated = "unknown" if self.rated_payload_kg is None else f"{self.rated_payload_kg:g} kg"
        out.append(f"rated payload: {rated}")
        out.append(f"friction: {self.friction}")
        out.append("warnings:" if self.warnings else "warnings: none")
        out += [f"  - {w}" for w in self.warnings]
        return "\n".join(out) + "\n"

    @property
    def joints_independent(self) -> list[JointRow]:
        return [j for j in self.joints if j.kind != "mimic"]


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
    data = model.createData()
    g = pin.computeGeneralizedGravity(model, data, home).copy()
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


def inspect_urdf(
    path: str | Path,
    *,
    locked_joints: dict | None = None,
    tool_frame: str | None = None,
    gravity_m_s2: float | None = None,
    rated_payload_kg: float | None = None,
) -> Inspection:
    path = Path(path)
    model, info, continuous = load_urdf_model(path, locked_joints=locked_joints, gravity_m_s2=gravity_m_s2)
    import warnings as _w

    with _w.catch_warnings():
        _w.simplefilter("ignore")
        limits = joint_limits(model, info, continuous, path.name)
    home = home_pose(limits)
    effort = np.array(
        [model.effortLimit[model.joints[j].idx_v] for j in range(1, model.njoints) if model.joints[j].nv > 0]
    )
    candidates = tool_frame_candidates(model, info)
    chosen = tool_frame
    if chosen is None:
        from adaptarm.model.robots.urdf import default_tool_frame

        try:
            chosen = default_tool_frame(model, info)
        except ConfigError:
            chosen = None
    damping, coulomb = np.array(model.damping), np.array(model.friction)
    friction = (
        f"viscous_coulomb from <dynamics>: damping {damping.tolist()} N m s/rad, friction {coulomb.tolist()} N m"
        if np.any(damping) or np.any(coulomb)
        else "none in the URDF"
    )
    warnings = _urdf_warnings(info)
    for jname in sorted(continuous):
        warnings.append(f"joint {jname!r} is continuous: mapped to a revolute joint without limits")
    ins = _from_model(
        model,
        name=model.name or path.stem,
        source=str(path),
        limits=limits,
        continuous=continuous,
        effort=effort,
        home=home,
        candidates=candidates,
        tool_frame=chosen,
        rated=rated_payload_kg,
        friction=friction,
        warnings=warnings,
    )
    ins.urdf = str(path)
    ins.locked_joints = dict(locked_joints or {})
    return ins


def inspect(spec: str) -> Inspection:
    """Inspect a built-in name, a URDF file or a robot TOML (a ``[robot]`` table)."""
    if spec in robots.names():
        return inspect_builtin(spec)
    path = Path(spec)
    if path.suffix.lower() == ".urdf":
        return inspect_urdf(path)
    if path.suffix.lower() == ".toml":
        from adaptarm.scenario import scenarios

        raw = scenarios.read_toml(path, "robot")
        if not isinstance(raw.get("robot"), dict):
            raise ConfigError("robot", "the TOML file has no [robot] table", str(path))
        sc = scenarios.from_dict({"robot": raw["robot"]}, source=str(path))
        rs = sc.robot
        if rs.urdf:
            urdf = Path(rs.urdf) if Path(rs.urdf).is_absolute() else path.parent / rs.urdf
            ins = inspect_urdf(
                urdf,
                locked_joints=rs.locked_joints or None,
                tool_frame=rs.tool_frame or None,
                gravity_m_s2=rs.gravity_m_s2,
            )
            if rs.torque_limits_Nm:
                ins.effort_limits_Nm = np.asarray(rs.torque_limits_Nm, float)
                ins.warnings = [w for w in ins.warnings if "no effort limit" not in w]
            return ins
        return inspect_builtin(rs.name)
    raise ConfigError(
        "ROBOT", f"{spec!r} is not a built-in robot ({', '.join(robots.names())}), a .urdf or a .toml file"
    )


def _toml_list(v) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


def starter_scenario(ins: Inspection, out_path: str | Path) -> str:
    """TOML text of a scenario that runs on the inspected robot (paths relative to ``out_path``)."""
    out_path = Path(out_path)
    lines = [
        f'name = "{ins.name}-starter"',
        f'description = "Starter scenario written by adaptarm inspect for {ins.name}."',
        "",
        "[robot]",
    ]
    if ins.builtin:
        lines.append(f'name = "{ins.builtin}"')
    else:
        rel = os.path.relpath(Path(ins.urdf).resolve(), out_path.resolve().parent)
        lines.append(f'urdf = "{Path(rel).as_posix()}"')
        tool = ins.tool_frame or (ins.candidates[-1] if ins.candidates else "")
        lines.append(f'tool_frame = "{tool}"   # candidates: {", ".join(ins.candidates)}')
        if ins.locked_joints:
            lines.append(
                "locked_joints = {" + ", ".join(f"{k} = {v:g}" for k, v in ins.locked_joints.items()) + "}"
            )
        if np.any(ins.effort_limits_Nm <= 0):
            lines.append(
                f"# torque_limits_Nm = [...]   # REQUIRED: the URDF gives no effort limit for some joints ({ins.n} values)"
            )
    if ins.gravity_m_s2 != 9.81:
        lines.append(f"gravity_m_s2 = {ins.gravity_m_s2:g}")
    mass = ins.rated_payload_kg if ins.rated_payload_kg else 1.0
    prismatic = any(j.kind == "prismatic" for j in ins.joints_independent)
    lines += [
        "",
        "[payload]",
        f"mass_kg = {mass:g}   # {'the rated payload' if ins.rated_payload_kg else 'a guess: the URDF gives no rated payload'}",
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
    ]
    start = "home" if not ins.builtin else _first_pose(ins.builtin)
    if prismatic:
        lines += ['type = "hold"', f'start_pose = "{start}"   # prismatic joints: poses by name only']
    else:
        target = _target(ins)
        lines += [
            'type = "quintic"',
            f'start_pose = "{start}"',
            f"target_deg = {_toml_list(target * DEG_PER_RAD)}   # home + min(20 % of the range, 45 deg), inside the limits",
            "move_time_s = 2.0",
        ]
    lines += [
        "",
        "[measurement]",
        'mode = "position_velocity"',
        "",
        "[simulation]",
        "duration_s = 3.0",
        "sample_period_s = 0.001",
        "",
    ]
    return "\n".join(lines)


def _first_pose(name: str) -> str:
    r = robots.get(name)
    for key in ("home", "start", "zero"):
        if key in r.poses:
            return key
    return next(iter(r.poses))


def _target(ins: Inspection) -> np.ndarray:
    out = []
    for q, j in zip(ins.home, ins.joints_independent, strict=True):
        if math.isinf(j.lower) or math.isinf(j.upper):
            out.append(q + np.pi / 6)
            continue
        step = min(0.2 * (j.upper - j.lower), np.pi / 4)
        t = q + step if q + step <= j.upper else q - step
        out.append(min(max(t, j.lower), j.upper))
    return np.array(out)
