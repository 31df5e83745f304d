"""Turn a validated :class:`~adaptarm.scenario.scenarios.Scenario` into objects and run it."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from adaptarm.base.errors import ConfigError, check_array
from adaptarm.base.units import RAD_PER_DEG
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.robots import Robot
from adaptarm.model.trajectories import Hold, Quintic, ReferenceModel, SaturatedRamp, Step, SumOfSines
from adaptarm.scenario import registry
from adaptarm.scenario.scenarios import Scenario
from adaptarm.sim import timing
from adaptarm.sim.loop import simulate
from adaptarm.sim.measurement import MeasurementModel, PayloadEvent
from adaptarm.sim.results import SimResult
from adaptarm.sim.samples import sample_reference

if TYPE_CHECKING:
    from adaptarm.scenario.cache import BuildCache

__all__ = [
    "build",
    "build_controller",
    "build_estimator",
    "build_parameter_map",
    "build_payload",
    "build_reference",
    "build_robot",
    "BuildContext",
    "caching",
    "check_timing",
    "input_files",
    "resolve_input",
    "run",
    "Setup",
    "solve_ik",
    "sym6",
]


@dataclass
class Setup:
    """Everything :func:`adaptarm.sim.loop.simulate` needs, built from a scenario."""

    scenario: Scenario
    plant: Robot
    model_robot: Robot
    controller: Any
    reference: Any
    measurement: MeasurementModel
    events: list[PayloadEvent]
    rng: np.random.Generator

    def run(self, *, keep_controller_state: bool = True) -> SimResult:
        with _named_source(self.scenario.source):
            return self.simulate(keep_controller_state=keep_controller_state)

    def simulate(
        self, *, backend: str | None = None, export_dir=None, keep_controller_state: bool = True
    ) -> SimResult:
        """Run it; ``backend`` (default ``simulation.backend``), ``export_dir`` and
        ``keep_controller_state`` as in :func:`simulate`."""
        sim = self.scenario.simulation
        return simulate(
            self.plant,
            self.controller,
            self.reference,
            duration_s=sim.duration_s,
            sample_period_s=sim.sample_period_s,
            plant_step_s=sim.plant_step_s,
            measurement=self.measurement,
            torque_limits=sim.torque_limits,
            events=self.events,
            rng=self.rng,
            pre_roll_s=sim.pre_roll_s,
            scenario=self.scenario.name,
            tracking_tolerance_rad=sim.tracking_tolerance_deg * RAD_PER_DEG,
            settling_window_s=sim.settling_window_s,
            backend=sim.backend if backend is None else backend,
            keep_controller_state=keep_controller_state,
            export_dir=export_dir,
        )


def resolve_input(sc: Scenario, name: str) -> Path:
    """A file named in a scenario: absolute, or relative to the scenario file's folder."""
    path = Path(name)
    if not path.is_absolute() and sc.source:
        path = Path(sc.source).parent / path
    return path.resolve()


def input_files(sc: Scenario) -> dict[str, Path]:
    """Every file a run of ``sc`` reads besides the scenario itself, by the key that names it."""
    files = {}
    if sc.robot.urdf:
        files["robot.urdf"] = resolve_input(sc, sc.robot.urdf)
    if sc.reference.type == "file" and sc.reference.file:
        files["reference.file"] = resolve_input(sc, sc.reference.file)
    return files


def build_robot(sc: Scenario) -> Robot:
    """The bare robot of the scenario (no payload)."""
    rs = sc.robot
    src = sc.source or None
    table = rs.friction if isinstance(rs.friction, dict) else None
    gravity = rs.gravity_m_s2
    if rs.urdf:
        path = resolve_input(sc, rs.urdf)
        robot = robots.from_urdf(
            path,
            tool_frame=rs.tool_frame or None,
            torque_limits_Nm=rs.torque_limits_Nm or None,
            locked_joints=rs.locked_joints or None,
            gravity_m_s2=gravity,
            friction=bool(rs.friction),
            package_dirs={k: resolve_input(sc, v) for k, v in rs.package_dirs.items()} or None,
            xacro_args=rs.xacro_args or None,
        )
        if rs.friction is True and not robot.friction_model.active:
            raise ConfigError(
                "robot.friction",
                f"{path.name} has no <dynamics damping friction>; give a [robot.friction] table",
                src,
            )
    else:
        if rs.locked_joints:
            raise ConfigError("robot.locked_joints", "applies to URDF robots (robot.urdf) only", src)
        if rs.tool_frame:
            raise ConfigError("robot.tool_frame", "applies to URDF robots (robot.urdf) only", src)
        options = {"friction": True} if rs.friction is True else {}
        robot = robots.get(rs.name, gravity_m_s2=gravity, **options)
        if rs.torque_limits_Nm:
            robot = _override_torque_limits(robot, rs.torque_limits_Nm, src)
    if table is not None:
        from adaptarm.model.robots.friction import FrictionModel

        fm = FrictionModel.from_table(table, robot.n)
        robot = dataclasses.replace(robot, friction=fm.active, friction_model=fm)
    return _with_drive(robot, rs, src, resolve_input(sc, rs.urdf) if rs.urdf else None)


def _with_drive(robot: Robot, rs, src: str | None, urdf: Path | None = None) -> Robot:
    """``robot.armature_kgm2`` (else the URDF's Drake rotor inertia) into the model;
    ``torque_scale`` / ``torque_constant_Nm_per_A`` kept in ``robot.drive``."""
    from adaptarm.model.robots.drake import drake_armature

    drive = {}
    for key in ("torque_scale", "armature_kgm2", "torque_constant_Nm_per_A"):
        v = getattr(rs, key)
        if v:
            arr = check_array(f"robot.{key}", v, (robot.n,))
            if np.any(arr < 0) or (key != "armature_kgm2" and np.any(arr == 0)):
                raise ConfigError(
                    f"robot.{key}", f"must be {'>= 0' if key == 'armature_kgm2' else '> 0'}", src
                )
            drive[key] = arr
    armature = drive.pop("armature_kgm2", None)
    if armature is None and urdf is not None:
        armature = drake_armature(urdf, robot.joint_names)
    if armature is not None:
        import pinocchio as pin

        model, bare = pin.Model(robot.model), pin.Model(robot.bare_model)
        model.armature = armature.copy()
        bare.armature = armature.copy()
        robot = dataclasses.replace(robot, model=model, _bare_model=bare)
    if drive:
        robot = dataclasses.replace(robot, drive=drive)
    return robot


def _override_torque_limits(robot: Robot, limits: list, src: str | None) -> Robot:
    """A built-in robot with ``robot.torque_limits_Nm`` in place of its published limits."""
    tau = np.asarray(limits, float)
    if tau.shape != (robot.n,) or np.any(tau <= 0):
        raise ConfigError(
            "robot.torque_limits_Nm",
            f"{robot.name} has {robot.n} joints; expected {robot.n} positive values, got {len(limits)}",
            src,
        )
    return dataclasses.replace(robot, torque_limits_Nm=tau)


def _with_joints(
    robot: Robot, key: str, q: np.ndarray | None, joints: dict, source: str
) -> np.ndarray | None:
    """``q`` with the named joints set to SI values (``reference.start_joints`` / ``target_joints``)."""
    if not joints:
        return q
    if q is None:
        raise ConfigError(key, "names some joints only: give the rest by a pose too", source or None)
    q = np.array(q, dtype=float)
    for name, value in joints.items():
        if name not in robot.joint_names:
            raise ConfigError(
                f"{key}.{name}",
                f"{robot.name} has no joint {name!r}; its joints are {', '.join(robot.joint_names)}",
                source or None,
            )
        q[robot.joint_names.index(name)] = value
    return robot.check_configuration(key, q)


def _joint_vector(
    robot: Robot, key: str, deg: list, pose: str, default: np.ndarray | None, source: str
) -> np.ndarray:
    if deg:
        prismatic = [
            nm for nm, k in zip(robot.joint_names, robot.joint_kinds, strict=True) if k == "prismatic"
        ]
        if prismatic:
            raise ConfigError(
                key,
                f"{robot.name} has prismatic joints ({', '.join(prismatic)}) whose values are metres, not "
                f"degrees: use {key.replace('_deg', '_joints')} = {{NAME = VALUE}} (rad or m), "
                f"{key.replace('_deg', '_pose')} with a named pose, or lock them with robot.locked_joints",
                source or None,
            )
        v = np.asarray(deg, dtype=float) * RAD_PER_DEG
        if v.shape != (robot.n,):
            raise ConfigError(key, f"expected {robot.n} angles, got {len(deg)}", source or None)
        return robot.check_configuration(key, v)
    if pose:
        if pose not in robot.poses:
            raise ConfigError(
                key.replace("_deg", "_pose"),
                f"{robot.name} has no pose {pose!r}; it has {', '.join(robot.poses)}",
                source or None,
            )
        return np.array(robot.poses[pose])
    if default is None:
        raise ConfigError(key, "is required for this reference type", source or None)
    return default


def solve_ik(
    robot: Robot, target_m: np.ndarray, q_start: np.ndarray, *, field: str = "reference.tool_target_m"
) -> np.ndarray:
    """Joint configuration placing the tool point at ``target_m`` (damped least squares from ``q_start``)."""
    q = np.array(q_start, dtype=float)
    for _ in range(200):
        err = target_m - robot.tool_position(q)
        if np.linalg.norm(err) < 1e-12:
            break
        J = robot.tool_jacobian(q)
        q += J.T @ np.linalg.solve(J @ J.T + 1e-9 * np.eye(3), err)
    if np.linalg.norm(target_m - robot.tool_position(q)) > 1e-9:
        raise ConfigError(field, f"tool target {target_m.tolist()} m is out of reach")
    return robot.check_configuration(field, q)


def build_reference(sc: Scenario, robot: Robot):
    r = sc.reference
    src = sc.source
    default_start = np.array(robot.poses["start"]) if "start" in robot.poses else robot.home_pose
    if r.start_deg and r.start_joints:
        raise ConfigError("reference.start_joints", "give start_deg or start_joints, not both", src or None)
    start = _joint_vector(robot, "reference.start_deg", r.start_deg, r.start_pose, default_start, src)
    start = _with_joints(robot, "reference.start_joints", start, r.start_joints, src)
    if r.type == "hold":
        return Hold(start)
    if r.type == "file":
        from adaptarm.model.trajectories import read_trajectory

        if not r.file:
            raise ConfigError("reference.file", "is required for type = 'file'", src or None)
        return read_trajectory(resolve_input(sc, r.file), robot.n, src or None)
    if r.type == "sines":
        amp = (
            np.broadcast_to(np.asarray(r.amplitude_deg, float) * RAD_PER_DEG, (robot.n,))
            if len(r.amplitude_deg) in (1, robot.n)
            else None
        )
        if amp is None:
            raise ConfigError("reference.amplitude_deg", f"expected 1 or {robot.n} values", src or None)
        if not r.frequencies_hz or min(r.frequencies_hz) <= 0:
            raise ConfigError("reference.frequencies_hz", "expected positive frequencies", src or None)
        return SumOfSines(start, np.array(amp), tuple(r.frequencies_hz))
    if r.type == "cartesian_step":
        if len(r.tool_target_m) != 3:
            raise ConfigError("reference.tool_target_m", "expected [x, y, z]", src or None)
        target = solve_ik(robot, np.asarray(r.tool_target_m, float), start)
    else:
        if r.target_deg and r.target_joints:
            raise ConfigError(
                "reference.target_joints", "give target_deg or target_joints, not both", src or None
            )
        base = start if r.target_joints and not (r.target_deg or r.target_pose) else None
        target = (
            base
            if base is not None
            else _joint_vector(robot, "reference.target_deg", r.target_deg, r.target_pose, None, src)
        )
        target = _with_joints(robot, "reference.target_joints", target, r.target_joints, src)
    if r.type in ("step", "cartesian_step"):
        return Step(start, target, r.t_step_s)
    if r.type == "ramp":
        return SaturatedRamp(start, target, r.ramp_time_s)
    if r.type == "quintic":
        return Quintic(start, target, r.t_start_s, r.move_time_s)
    if r.type == "reference_model":
        cmd = Step(start, target, 0.0) if r.command == "step" else SaturatedRamp(start, target, r.ramp_time_s)
        return ReferenceModel(cmd, r.natural_frequency_rad_s, r.damping_ratio)
    raise AssertionError(r.type)


def sym6(v, key: str, source: str) -> np.ndarray:
    """3x3 symmetric matrix from the six numbers Ixx, Iyy, Izz, Ixy, Ixz, Iyz."""
    if not isinstance(v, list) or len(v) != 6:
        raise ConfigError(key, "expected 6 numbers: Ixx, Iyy, Izz, Ixy, Ixz, Iyz", source or None)
    ixx, iyy, izz, ixy, ixz, iyz = v
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def build_payload(sc: Scenario) -> tuple[Payload | None, list[PayloadEvent]]:
    """Initial plant payload and the events that change it."""
    p = sc.payload
    inertia = sym6(p.inertia_kgm2, "payload.inertia_kgm2", sc.source)
    if not isinstance(p.com_m, list) or len(p.com_m) != 3:
        raise ConfigError("payload.com_m", "expected [x, y, z]", sc.source or None)
    try:
        full = Payload(p.mass_kg, np.asarray(p.com_m, float), inertia) if p.mass_kg > 0 else None
    except ConfigError as exc:
        field = {"payload.inertia_about_com_kgm2": "payload.inertia_kgm2"}.get(exc.field, exc.field)
        raise ConfigError(field, exc.problem, sc.source or None) from None
    events: list[PayloadEvent] = []
    initial = full
    if p.pickup_s is not None:
        initial = None
        events.append(PayloadEvent(p.pickup_s, full))
    if p.drop_s is not None:
        if p.pickup_s is not None and p.drop_s <= p.pickup_s:
            raise ConfigError("payload.drop_s", "must come after payload.pickup_s", sc.source or None)
        events.append(PayloadEvent(p.drop_s, None))
    for ch in p.changes:
        events.append(
            PayloadEvent(ch["t_s"], Payload.point_mass(ch["mass_kg"], p.com_m) if ch["mass_kg"] > 0 else None)
        )
    return initial, events


def build_parameter_map(sc: Scenario) -> ParameterMap:
    e = sc.estimator
    return ParameterMap.for_kind(
        e.parameters,
        point_m=e.point_m,
        inertia_about_origin_kgm2=sym6(e.nominal_inertia_kgm2, "estimator.nominal_inertia_kgm2", sc.source),
    )


def _theta0(sc: Scenario, pmap: ParameterMap) -> np.ndarray:
    th = np.zeros(pmap.p) if not sc.estimator.theta0 else np.asarray(sc.estimator.theta0, float)
    if th.shape != (pmap.p,):
        raise ConfigError(
            "estimator.theta0", f"expected {pmap.p} values for parameters = {pmap.kind!r}", sc.source or None
        )
    return th


def _bounds(sc: Scenario, pmap: ParameterMap, key: str):
    v = getattr(sc.estimator, key)
    if not v:
        return None
    if len(v) != pmap.p:
        raise ConfigError(f"estimator.{key}", f"expected {pmap.p} values", sc.source or None)
    return np.asarray(v, float)


@dataclass
class BuildContext:
    """What a controller factory (``from_config(ctx, config)``) may use to build itself.

    Attributes
    ----------
    scenario : Scenario
    robot : Robot
        The bare robot: the controller's nominal model (no payload).
    plant : Robot
        The true plant with its initial payload (only an oracle may look at it).
    reference : Reference
    measurement : MeasurementModel
    """

    scenario: Scenario
    robot: Robot
    plant: Robot
    reference: Any
    measurement: MeasurementModel

    def design_pose(self) -> np.ndarray:
        """``controller.q_design_deg``, else midway between the reference's start and end [rad]."""
        c = self.scenario.controller
        if c.q_design_deg:
            return _joint_vector(
                self.robot, "controller.q_design_deg", c.q_design_deg, "", None, self.scenario.source
            )
        with np.errstate(all="ignore"):  # only positions are used; a bad reference is refused later
            q0, *_ = sample_reference(self.reference, np.array([-1e-9, 1e9]))  # a sweep worker's memo
        return 0.5 * (q0[0] + q0[1])

    def model_with_point_load(self, mass_kg: float) -> Robot:
        """The nominal model carrying a point load of ``mass_kg`` at ``payload.com_m``."""
        if mass_kg > 0:
            return self.robot.with_payload(Payload.point_mass(mass_kg, self.scenario.payload.com_m))
        return self.robot

    def parameter_map(self) -> ParameterMap:
        """The unknown payload parameters of ``[estimator]``."""
        return build_parameter_map(self.scenario)

    def theta0(self, pmap: ParameterMap) -> np.ndarray:
        """The initial estimate of ``[estimator]``."""
        return _theta0(self.scenario, pmap)

    def estimator(self, pmap: ParameterMap):
        """The estimator of ``[estimator]`` (a :class:`~adaptarm.control.estimators.ParameterEstimator`).

        The controller's ``Config.ESTIMATORS`` names the types it takes (default first).
        """
        est = build_estimator(self.scenario, pmap)
        if est is None:
            c = self.scenario.controller.type
            raise ConfigError(
                "estimator.type",
                f"controller {c!r} takes no estimator: list the types it takes in its Config.ESTIMATORS",
                self.scenario.source or None,
            )
        return est


def build_estimator(sc: Scenario, pmap: ParameterMap):
    """The estimator of the scenario's ``[estimator]`` section (``None`` for type ``none``).

    The section's class was picked from ``estimator.type`` and the controller when the
    scenario was parsed (:func:`adaptarm.scenario.registry.estimator_config`); it builds the estimator.
    """
    return sc.estimator.build(
        _theta0(sc, pmap), pmap, sc.simulation.sample_period_s, lambda key: _bounds(sc, pmap, key)
    )


def build_controller(sc: Scenario, robot: Robot, plant: Robot, reference, measurement: MeasurementModel):
    """The controller named by ``controller.type``, built by its registered factory."""
    kind = registry.controller_type(sc.controller.type, sc.source or None)
    return kind.build(BuildContext(sc, robot, plant, reference, measurement), sc.controller)


@contextlib.contextmanager
def _named_source(source: str):
    """Attach the scenario file to errors raised deeper down without one."""
    try:
        yield
    except ConfigError as exc:
        if exc.source is None and source:
            raise ConfigError(exc.field, exc.problem, source) from None
        raise


def build(sc: Scenario, *, cache: BuildCache | None = None) -> Setup:
    """Build every object a scenario describes; raises :class:`ConfigError` on bad input.

    ``cache`` (a :class:`adaptarm.scenario.cache.BuildCache`; by default the one made active
    by :func:`caching`, if any) supplies the robot and the reference when an earlier run of
    the same worker built them from the same sections.
    """
    if not isinstance(sc, Scenario):
        raise TypeError(f"sc: expected a Scenario (adaptarm.load(path)), got {type(sc).__name__}")
    with _named_source(sc.source):
        return _build(sc, cache if cache is not None else _active_cache)


_active_cache: BuildCache | None = None


@contextlib.contextmanager
def caching(cache: BuildCache | None) -> Iterator[BuildCache | None]:
    """Within the block, :func:`build` (and :func:`run`) take robots and references from ``cache``.

    The cache is the process's (every thread sees it): enter the block once, around the threads.
    """
    global _active_cache
    previous, _active_cache = _active_cache, cache
    try:
        yield cache
    finally:
        _active_cache = previous


def check_timing(sc: Scenario, n_joints: int) -> timing.TimingPlan:
    """Validate every timing key of a scenario (sizes bounded before anything is allocated)."""
    sim, p, r = sc.simulation, sc.payload, sc.reference
    events = [("payload.pickup_s", p.pickup_s), ("payload.drop_s", p.drop_s)]
    events += [(f"payload.changes[{i}].t_s", ch["t_s"]) for i, ch in enumerate(p.changes)]
    for key in ("t_step_s", "t_start_s"):
        timing.check_time_key(f"reference.{key}", getattr(r, key))
    for key in ("move_time_s", "ramp_time_s"):
        timing.check_time_key(f"reference.{key}", getattr(r, key), positive=True)
    return timing.plan(
        duration_s=sim.duration_s,
        sample_period_s=sim.sample_period_s,
        plant_step_s=sim.plant_step_s,
        pre_roll_s=sim.pre_roll_s,
        n_joints=n_joints,
        event_times_s=[(k, t) for k, t in events if t is not None],
    )


def _build(sc: Scenario, cache: BuildCache | None = None) -> Setup:
    robot = build_robot(sc) if cache is None else cache.robot(sc)
    check_timing(sc, robot.n)
    payload, events = build_payload(sc)
    plant = robot.with_payload(payload) if payload is not None else robot
    reference = build_reference(sc, robot) if cache is None else cache.reference(sc, robot)
    m = sc.measurement
    meas = MeasurementModel(
        m.mode, m.position_noise_std_rad, m.velocity_noise_std_rad_s, m.position_resolution_rad
    )
    controller = build_controller(sc, robot, plant, reference, meas)
    return Setup(
        sc, plant, robot, controller, reference, meas, events, np.random.default_rng(sc.simulation.seed)
    )


def run(sc: Scenario, *, keep_controller_state: bool = True) -> SimResult:
    """Build and simulate a scenario (``keep_controller_state`` as in :func:`simulate`)."""
    return build(sc).run(keep_controller_state=keep_controller_state)
