"""Typed scenarios: frozen dataclasses built from TOML, validated, overridable with ``--set``.

A scenario file has the sections ``[robot]``, ``[payload]``, ``[controller]``,
``[estimator]``, ``[reference]``, ``[measurement]`` and ``[simulation]`` plus top-level
``name`` and ``description``. Every key, its type, unit, default and meaning is declared
once here (``_f(...)``); ``docs/scenarios.md`` is generated from these declarations and a
test checks that it is up to date. Degrees appear only in keys that say so (``*_deg``).
"""

from __future__ import annotations

import dataclasses
import difflib
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adaptarm.base.errors import ConfigError
from adaptarm.base.schema import KINDS, _err, coerce, markdown_rows, parse_section
from adaptarm.base.schema import key as _f
from adaptarm.control.estimators.config import EstimatorConfig
from adaptarm.output.outputs import check_name
from adaptarm.scenario import loaders, registry

__all__ = ["KINDS", "Scenario", "coerce", "from_dict", "load", "parse_override", "reference_markdown"]

# ---------------------------------------------------------------------------- declarations


ROBOT_NAMES = ("puma600", "puma560", "puma560-3", "egeland3", "ur5", "panda", "iiwa14")
CONTROLLERS = tuple(registry.BUILTIN)  # the built-in controller types; see adaptarm.scenario.registry
REFERENCES = ("hold", "step", "ramp", "reference_model", "quintic", "cartesian_step", "sines", "file")


@dataclass(frozen=True)
class RobotSection:
    """The plant and, unless a controller says otherwise, the controller's model."""

    name: str = _f("puma600", "str", "", "Built-in robot (see `adaptarm robots`).", choices=ROBOT_NAMES)
    urdf: str = _f(
        "",
        "str",
        "path",
        "Robot file to load instead of a built-in robot (relative to the scenario file): URDF, xacro, "
        "MJCF (.xml/.mjcf) or SDF.",
    )
    package_dirs: dict = _f(
        {}, "names", "path", 'xacro: ROS package folders, e.g. {ur_description = "../ur_description"}.'
    )
    xacro_args: dict = _f({}, "names", "", 'xacro: values of <xacro:arg>, e.g. {hand = "true"}.')
    tool_frame: str = _f(
        "",
        "str",
        "",
        "URDF frame where payloads attach (default: the only leaf link; refused, with the candidates, when ambiguous).",
    )
    torque_limits_Nm: list = _f(
        [],
        "vector",
        "N m",
        "Actuator torque limits: for a file without effort limits, or overriding any robot's.",
        min_value=0.0,
        max_value=1e6,
    )
    locked_joints: dict = _f(
        {},
        "joint_values",
        "rad or m",
        "URDF joints frozen at a value, e.g. {panda_finger_joint1 = 0.02} (Pinocchio buildReducedModel).",
        min_value=-1e3,
        max_value=1e3,
    )
    gravity_m_s2: float = _f(
        9.81, "float", "m/s^2", "Gravity along -z of the world.", min_value=0.0, max_value=100.0
    )
    friction: bool = _f(
        False,
        "friction",
        "",
        "true: the built-in robot's published friction (URDF: its `<dynamics damping friction>`); "
        "or a [robot.friction] table: model = none / viscous_coulomb / sigmoid and per-joint lists "
        "viscous_Nms_per_rad, coulomb_Nm, coulomb_smoothing_rad_s, sigmoid_a_Nm, sigmoid_b_s_per_rad, "
        "sigmoid_c_rad_s.",
    )
    torque_scale: list = _f(
        [],
        "vector",
        "",
        "Per-joint factor applied to logged torques by `adaptarm estimate` (default 1; written by `adaptarm calibrate`).",
    )
    armature_kgm2: list = _f(
        [], "vector", "kg m^2", "Per-joint rotor inertia reflected to the joint (Pinocchio model.armature)."
    )
    torque_constant_Nm_per_A: list = _f(
        [],
        "vector",
        "N m/A",
        "Per-joint torque per motor ampere, gear ratio included: logs with current{i}_A columns.",
    )


@dataclass(frozen=True)
class PayloadSection:
    """The true payload carried by the plant (the controllers are not told)."""

    mass_kg: float = _f(0.0, "float", "kg", "Payload mass.", min_value=0.0, max_value=1e4)
    com_m: list = _f(
        [0.0, 0.0, 0.0], "vector", "m", "Centre of mass in the tool frame.", min_value=-10.0, max_value=10.0
    )
    inertia_kgm2: list = _f(
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "vector",
        "kg m^2",
        "Inertia about the centre of mass: Ixx, Iyy, Izz, Ixy, Ixz, Iyz (tool axes).",
        min_value=-1e4,
        max_value=1e4,
    )
    pickup_s: float = _f(
        None,
        "float",
        "s",
        "If set, the payload is picked up at this time (absent before).",
        optional=True,
        min_value=0.0,
    )
    drop_s: float = _f(
        None, "float", "s", "If set, the payload is dropped at this time.", optional=True, min_value=0.0
    )
    changes: list = _f(
        [],
        "changes",
        "s, kg",
        "Further changes: a list of tables {t_s = ..., mass_kg = ...} (point loads at com_m).",
    )


@dataclass(frozen=True)
class ReferenceSection:
    """The joint reference."""

    type: str = _f("hold", "str", "", "Reference kind.", choices=REFERENCES)
    start_pose: str = _f("", "str", "", "Named robot pose to start from (see `adaptarm robots`).")
    start_deg: list = _f(
        [],
        "vector",
        "deg",
        "Start configuration (overrides start_pose).",
        min_value=-3600.0,
        max_value=3600.0,
    )
    start_joints: dict = _f(
        {},
        "joint_values",
        "rad, m",
        "Start values of named joints, in SI units (rad; m for prismatic joints); the others keep "
        "start_pose's (or the default start's). The way to give a prismatic joint's position.",
    )
    target_pose: str = _f("", "str", "", "Named robot pose to go to.")
    target_deg: list = _f(
        [],
        "vector",
        "deg",
        "Target configuration (overrides target_pose).",
        min_value=-3600.0,
        max_value=3600.0,
    )
    target_joints: dict = _f(
        {},
        "joint_values",
        "rad, m",
        "Target values of named joints (rad; m for prismatic joints); the others keep target_pose's "
        "(or the start's).",
    )
    tool_target_m: list = _f(
        [],
        "vector",
        "m",
        "cartesian_step: tool target in the world frame, solved by IK.",
        min_value=-100.0,
        max_value=100.0,
    )
    t_step_s: float = _f(0.0, "float", "s", "step: time of the step.")
    command: str = _f("step", "str", "", "reference_model: the command r.", choices=("step", "ramp"))
    ramp_time_s: float = _f(
        2.0, "float", "s", "ramp: the saturated ramp's duration T (Kim & Shin footnote 1).", min_value=0.0
    )
    natural_frequency_rad_s: float = _f(3.0, "floats", "rad/s", "reference_model: omega.")
    damping_ratio: float = _f(1.0, "floats", "", "reference_model: zeta.")
    t_start_s: float = _f(0.0, "float", "s", "quintic: start of the move.")
    move_time_s: float = _f(1.0, "float", "s", "quintic: duration of the move.", min_value=0.0)
    amplitude_deg: list = _f(
        [20.0], "vector", "deg", "sines: amplitude per joint.", min_value=-3600.0, max_value=3600.0
    )
    frequencies_hz: list = _f([0.3, 0.7, 1.1], "vector", "Hz", "sines: base frequencies.")
    file: str = _f(
        "",
        "str",
        "path",
        "file: trajectory CSV (e.g. from `adaptarm excite`), relative to the scenario file.",
    )


@dataclass(frozen=True)
class MeasurementSection:
    """What the controller measures."""

    mode: str = _f(
        "position_velocity", "str", "", "Measured signals.", choices=("position", "position_velocity")
    )
    position_noise_std_rad: float = _f(
        0.0, "float", "rad", "Std of Gaussian position noise.", min_value=0.0, max_value=1.0
    )
    velocity_noise_std_rad_s: float = _f(
        0.0, "float", "rad/s", "Std of Gaussian velocity noise.", min_value=0.0, max_value=100.0
    )
    position_resolution_rad: float = _f(
        0.0, "float", "rad", "Encoder quantisation step (0: none).", min_value=0.0, max_value=1.0
    )
    torque_noise_std_Nm: float = _f(
        0.0,
        "float",
        "N m",
        "`run --log`: std of Gaussian noise on the logged joint torque.",
        min_value=0.0,
        max_value=1e5,
    )
    torque_resolution_Nm: float = _f(
        0.0,
        "float",
        "N m",
        "`run --log`: quantisation step of the logged joint torque (0: none).",
        min_value=0.0,
        max_value=1e5,
    )


@dataclass(frozen=True)
class SimulationSection:
    """Timing and integration."""

    duration_s: float = _f(2.0, "float", "s", "Logged duration.", min_value=0.0)
    sample_period_s: float = _f(0.001, "float", "s", "Controller sample period T.", min_value=0.0)
    plant_step_s: float = _f(
        None, "float", "s", "RK4 step; must divide T (default T).", optional=True, min_value=0.0
    )
    pre_roll_s: float = _f(
        0.0,
        "float",
        "s",
        "Closed-loop run before t = 0 on the initial reference (not logged).",
        min_value=0.0,
    )
    torque_limits: str = _f(
        "flag",
        "str",
        "",
        "Torque beyond the robot's limits: clip it, apply it and count the samples (flag), or ignore the limits.",
        choices=("clip", "flag", "off"),
    )
    tracking_tolerance_deg: float = _f(
        20.0,
        "float",
        "deg",
        "Status tracking_failed: a joint error beyond this outside the settling windows (docs/concepts.md).",
        min_value=0.0,
    )
    settling_window_s: float = _f(
        0.5,
        "float",
        "s",
        "Tracking transients allowed for this long after t = 0, each payload event and each reference jump.",
        min_value=0.0,
    )
    seed: int = _f(0, "int", "", "Seed of the measurement-noise generator.", min_value=0)
    backend: str = _f(
        "auto",
        "str",
        "",
        "Simulation loop: the C++ core (native), the Python reference (python), or native when the "
        "plant and controller have a native twin and python otherwise (auto; metrics.json says which ran and why).",
        choices=("auto", "python", "native"),
    )


SECTIONS: dict[str, type] = {
    "robot": RobotSection,
    "payload": PayloadSection,
    "controller": None,  # a tagged union on controller.type: the registry's Config classes
    "estimator": None,  # a tagged union on estimator.type: adaptarm.control.estimators.config
    "reference": ReferenceSection,
    "measurement": MeasurementSection,
    "simulation": SimulationSection,
}


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scenario."""

    name: str = "scenario"
    description: str = ""
    robot: RobotSection = field(default_factory=RobotSection)
    payload: PayloadSection = field(default_factory=PayloadSection)
    controller: Any = field(default_factory=lambda: registry.controller_type(registry.DEFAULT_TYPE).config())
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    reference: ReferenceSection = field(default_factory=ReferenceSection)
    measurement: MeasurementSection = field(default_factory=MeasurementSection)
    simulation: SimulationSection = field(default_factory=SimulationSection)
    source: str = ""  # the file it came from, for error messages and relative paths

    def __post_init__(self) -> None:
        # Built in code (Scenario(controller=EgelandConfig())): the estimator section follows
        # the controller, as it does when parsed (auto -> the controller's own estimator).
        ctrl = registry.controller_type(self.controller.type, self.source or None)
        cls = registry.estimator_config(self.estimator.type, ctrl, self.source or None)
        if type(self.estimator) is not cls:
            names = {f.name for f in dataclasses.fields(cls)}
            shared = {f.name: getattr(self.estimator, f.name) for f in dataclasses.fields(self.estimator)}
            object.__setattr__(self, "estimator", cls(**{k: v for k, v in shared.items() if k in names}))

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (what a TOML file would hold)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for sec in SECTIONS:
            out[sec] = dataclasses.asdict(getattr(self, sec))
        return out

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A new scenario with dotted keys replaced, validated like a file.

        Overriding ``controller.type`` keeps only the current controller keys that the new
        type also has (the shared ones); every explicitly overridden key must belong to it.
        """
        raw = self.to_dict()
        _apply_overrides(raw, overrides, self.source)
        return from_dict(raw, source=self.source)


# Keys that were replaced: the old spelling is refused with the new one named.
REPLACED_KEYS = {
    "simulation.saturate_torque": 'replaced by simulation.torque_limits = "clip" (was true) or "flag" (was false)',
}


def _section(name: str, cls: type | None, raw: Any, source: str, controller: Any = None):
    """Parse one section; ``controller`` (its parsed config) picks the estimator's keys."""
    if name in ("controller", "estimator"):
        table = {} if raw is None else raw
        if not isinstance(table, dict):
            raise _err(name, "must be a table", source)
        if name == "controller":
            kind = registry.controller_type(table.get("type", registry.DEFAULT_TYPE), source or None)
            table, cls, owner = {"type": kind.name, **table}, kind.config, f"controller type {kind.name!r}"
        else:
            ctrl = registry.controller_type(controller.type, source or None)
            cls = registry.estimator_config(table.get("type", "auto"), ctrl, source or None)
            owner = f"estimator type {cls.KIND!r}" if cls.KIND != "none" else f"controller {ctrl.name!r}"
        return parse_section(name, cls, table, source, replaced=REPLACED_KEYS, owner=owner)
    return parse_section(name, cls, raw, source, replaced=REPLACED_KEYS)


def from_dict(raw: dict[str, Any], *, source: str = "") -> Scenario:
    """Validate a nested dict into a :class:`Scenario` (unknown keys and bad types are errors)."""
    if not isinstance(raw, dict):
        raise _err("scenario", "must be a table", source)
    kwargs: dict[str, Any] = {"source": source}
    # the controller first: its type decides which keys [estimator] may have (even when absent)
    kwargs["controller"] = _section("controller", None, raw.get("controller"), source)
    kwargs["estimator"] = _section("estimator", None, raw.get("estimator"), source, kwargs["controller"])
    for key, value in raw.items():
        if key in ("controller", "estimator"):
            continue
        if key in ("name", "description"):
            if not isinstance(value, str):
                raise _err(key, "expected a string", source)
            kwargs[key] = check_name(key, value, source) if key == "name" else value
        elif key in SECTIONS:
            kwargs[key] = _section(key, SECTIONS[key], value, source, kwargs["controller"])
        else:
            hint = difflib.get_close_matches(key, [*SECTIONS, "name", "description"], n=1)
            extra = f" (did you mean {hint[0]}?)" if hint else ""
            raise _err(key, f"unknown section or key{extra}", source)
    return Scenario(**kwargs)


def read_toml(path: str | Path, what: str = "scenario") -> dict[str, Any]:
    """Parse a TOML file through the bounded loader (:mod:`adaptarm.scenario.loaders`)."""
    return loaders.read_toml(path, what)


def load(
    path: str | Path,
    overrides: dict[str, Any] | None = None,
    *,
    read: Callable[[Path], dict[str, Any]] | None = None,
) -> Scenario:
    """Read a scenario TOML file and apply ``overrides`` (dotted keys).

    ``read(path)`` returns the file's parsed tables (default :func:`read_toml`); a sweep worker
    passes a cached reader (:class:`adaptarm.scenario.cache.BuildCache`). It must return a dict
    the caller may change: the overrides are applied to it in place.
    """
    path = Path(path)
    raw = read_toml(path) if read is None else read(path)
    _apply_overrides(raw, overrides or {}, str(path))
    try:
        return from_dict(raw, source=str(path))
    except ConfigError as exc:  # a bad value the user gave by --set is not blamed on the file alone
        key = next((k for k in overrides or {} if re.match(rf"{re.escape(k)}(\Z|[.\[])", exc.field)), None)
        if key is None or exc.source != str(path):
            raise
        raise ConfigError(exc.field, exc.problem, f"{path} (the override {key})") from None


def _apply_overrides(raw: dict, overrides: dict[str, Any], source: str) -> None:
    """Set dotted keys in ``raw``.

    Switching ``controller.type`` keeps only the controller keys the new type also has (a
    sweep over types shares one base file), and the ``[estimator]`` keys its estimator has;
    an estimator type the new controller cannot take falls back to ``auto``. Switching
    ``estimator.type`` likewise keeps the shared estimator keys. Every key given explicitly
    must still belong to its type.
    """
    table = raw.get("controller")
    old_ctrl = table.get("type", registry.DEFAULT_TYPE) if isinstance(table, dict) else registry.DEFAULT_TYPE
    new_ctrl = overrides.get("controller.type", old_ctrl)
    ctrl_changed = new_ctrl != old_ctrl
    if ctrl_changed and isinstance(table, dict):
        keep = {f.name for f in dataclasses.fields(registry.controller_type(new_ctrl, source or None).config)}
        raw["controller"] = {k: v for k, v in table.items() if k in keep}
    est = raw.get("estimator")
    if isinstance(est, dict) and isinstance(est.get("type", "auto"), str):
        new_est = overrides.get("estimator.type", est.get("type", "auto"))
        if ctrl_changed or new_est != est.get("type", "auto"):
            ctrl = registry.controller_type(new_ctrl, source or None)
            known = est.get("type", "auto") in ("auto", *registry.ESTIMATORS)
            if "estimator.type" not in overrides and known and new_est not in ("auto", *ctrl.estimators):
                est = {k: v for k, v in est.items() if k != "type"}
                new_est = "auto"
            if isinstance(new_est, str):
                raw["estimator"] = estimator_keys_for(est, new_est, ctrl, source)
    for key, value in overrides.items():
        _set_dotted(raw, key, value, source)


def estimator_keys_for(table: dict, estimator_type: str, controller, source: str = "") -> dict:
    """``table`` without the keys that belong to other estimator types only.

    A key of another type is dropped (a sweep switching types shares one base file); any
    other key, a typo included, stays and is refused by the parser.
    """
    from adaptarm.control.estimators import config

    chosen = registry.estimator_config(estimator_type, controller, source or None)
    keep = {f.name for f in dataclasses.fields(chosen)}
    other = {f.name for c in registry.ESTIMATORS.values() for f in dataclasses.fields(getattr(config, c))}
    return {k: v for k, v in table.items() if k in keep or k not in other}


def _set_dotted(raw: dict, key: str, value: Any, source: str) -> None:
    parts = key.split(".")
    if len(parts) == 1 and parts[0] in ("name", "description"):
        raw[parts[0]] = value
        return
    if len(parts) == 3 and parts[0] == "robot" and parts[1] in _TABLE_KEYS and parts[2]:
        sec = raw.setdefault("robot", {})
        if not isinstance(sec, dict):
            raise _err("robot", "must be a table", source)
        table = sec.get(parts[1])
        if not isinstance(table, dict):  # e.g. friction = true/false: the table replaces it
            table = sec[parts[1]] = {}
        table[parts[2]] = value
        return
    if len(parts) != 2 or parts[0] not in SECTIONS or not parts[1]:
        raise _err(
            key,
            "override keys look like section.key, e.g. payload.mass_kg "
            "(or robot.friction.KEY, robot.locked_joints.JOINT)",
            source,
        )
    sec = raw.setdefault(parts[0], {})
    if not isinstance(sec, dict):
        raise _err(parts[0], "must be a table", source)
    sec[parts[1]] = value


_TABLE_KEYS = ("friction", "locked_joints")


def parse_override(text: str) -> tuple[str, Any]:
    """``"payload.mass_kg=2.5"`` -> ``("payload.mass_kg", 2.5)``; values are TOML, bare words are strings."""
    if "=" not in text:
        raise ConfigError("--set", f"expected key=value, got {text!r}")
    key, value = text.split("=", 1)
    key, value = key.strip(), value.strip()
    if not key:
        raise ConfigError("--set", f"empty key in {text!r}")
    return key, loaders.parse_toml_value(value, key)


def _controller_markdown() -> list[str]:
    header = ["| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
    lines = [
        "## [controller]",
        "",
        "A tagged union on `type`: each controller type has its own keys, declared once in its",
        "module's `Config` (`adaptarm.scenario.registry`); a key the chosen type lacks is an error.",
        "",
    ]
    for name in registry.BUILTIN:
        cls = registry.controller_type(name).config
        lines += [f'### type = "{name}"', "", (cls.__doc__ or "").strip(), "", *header]
        lines += markdown_rows(cls)
        lines.append("")
    return lines


def _estimator_markdown() -> list[str]:
    from adaptarm.control.estimators import config

    header = ["| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
    takes = [
        f"{name}: {', '.join(registry.controller_type(name).estimators)}"
        for name in registry.BUILTIN
        if registry.controller_type(name).estimators
    ]
    lines = [
        "## [estimator]",
        "",
        "A tagged union on `type` (`adaptarm.control.estimators.config`). The keys below are shared by",
        "every type; each type adds its own, and a key the chosen type lacks is an error.",
        "`auto` (the default) is the controller's own estimator, the first it takes",
        f"({'; '.join(takes)}); a controller that takes none accepts the shared keys only.",
        "",
        *header,
        *markdown_rows(config.EstimatorConfig),
        "",
    ]
    shared = {f.name for f in dataclasses.fields(config.EstimatorConfig)}
    for name, cls_name in registry.ESTIMATORS.items():
        cls = getattr(config, cls_name)
        own = [r for r in markdown_rows(cls) if r.split("`")[1] not in shared]
        lines += [f'### type = "{name}"', "", (cls.__doc__ or "").strip(), "", *header, *own, ""]
    return lines


def reference_markdown() -> str:
    """The scenario reference (``docs/scenarios.md``), generated from the declarations."""
    lines = [
        "# Scenario reference",
        "",
        "Generated from `adaptarm.scenario.scenarios` by `adaptarm scenario-doc`; a test keeps it in sync.",
        "Every key is optional; the default is used when it is absent. Override any key on the",
        "command line with `--set section.key=VALUE` (VALUE is TOML; bare words are strings).",
        "",
        "Top level: `name` (string), `description` (string).",
        "",
    ]
    header = ["| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
    for name, cls in SECTIONS.items():
        if cls is None:
            lines += _controller_markdown() if name == "controller" else _estimator_markdown()
            continue
        lines += [f"## [{name}]", "", (cls.__doc__ or "").strip(), "", *header]
        lines += markdown_rows(cls)
        lines.append("")
    lines += [
        "Kinds: `float` a number; `int` an integer; `bool` true/false; `str` a string;",
        "`floats` a number or a list of numbers (one per joint); `vector` a list of numbers; `matrix` a number",
        "(times identity), a list (diagonal) or a list of lists; `changes` a list of tables;",
        "`joint_values` a table of joint name = value (rad for revolute, m for prismatic joints);",
        "`friction` true/false or a table (see `robot.friction`); `names` a table of name = text.",
        "",
    ]
    return "\n".join(lines)
