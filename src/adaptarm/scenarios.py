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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import loaders
from .errors import ConfigError
from .outputs import check_name

# ---------------------------------------------------------------------------- declarations
KINDS = ("float", "int", "bool", "str", "floats", "vector", "matrix", "changes", "joint_values", "friction")


def _f(
    default: Any,
    kind: str,
    unit: str,
    doc: str,
    *,
    choices: tuple[str, ...] | None = None,
    optional: bool = False,
    min_value: float | None = None,
    max_value: float | None = None,
):
    """Declare a scenario key: its default, kind, unit and one-line meaning."""
    meta = {
        "kind": kind,
        "unit": unit,
        "doc": doc,
        "choices": choices,
        "optional": optional,
        "min": min_value,
        "max": max_value,
    }
    if isinstance(default, list):
        return field(default_factory=lambda d=tuple(default): list(d), metadata=meta)
    if isinstance(default, dict):
        items = tuple(default.items())
        return field(default_factory=lambda d=items: dict(d), metadata=meta)
    return field(default=default, metadata=meta)


ROBOT_NAMES = ("puma600", "puma560", "puma560-3", "egeland3", "ur5", "panda")
CONTROLLERS = (
    "computed_torque",
    "computed_torque_oracle",
    "pd_gravity",
    "egeland",
    "kim_shin",
    "slotine_li",
    "craig_hsu_sastry",
)
REFERENCES = ("hold", "step", "ramp", "reference_model", "quintic", "cartesian_step", "sines")


@dataclass(frozen=True)
class RobotSection:
    """The plant and, unless a controller says otherwise, the controller's model."""

    name: str = _f("puma600", "str", "", "Built-in robot (see `adaptarm robots`).", choices=ROBOT_NAMES)
    urdf: str = _f(
        "", "str", "path", "URDF file to load instead of a built-in robot (relative to the scenario file)."
    )
    tool_frame: str = _f(
        "",
        "str",
        "",
        "URDF frame where payloads attach (default: the only leaf link; refused, with the candidates, when ambiguous).",
    )
    torque_limits_Nm: list = _f(
        [], "vector", "N m", "Actuator torque limits for a URDF without effort limits."
    )
    locked_joints: dict = _f(
        {},
        "joint_values",
        "rad or m",
        "URDF joints frozen at a value, e.g. {panda_finger_joint1 = 0.02} (Pinocchio buildReducedModel).",
    )
    gravity_m_s2: float = _f(9.81, "float", "m/s^2", "Gravity along -z of the world.", min_value=0.0)
    friction: bool = _f(
        False,
        "friction",
        "",
        "true: the built-in robot's published friction (URDF: its `<dynamics damping friction>`); "
        "or a [robot.friction] table: model = none / viscous_coulomb / sigmoid and per-joint lists "
        "viscous_Nms_per_rad, coulomb_Nm, coulomb_smoothing_rad_s, sigmoid_a_Nm, sigmoid_b_s_per_rad, "
        "sigmoid_c_rad_s.",
    )


@dataclass(frozen=True)
class PayloadSection:
    """The true payload carried by the plant (the controllers are not told)."""

    mass_kg: float = _f(0.0, "float", "kg", "Payload mass.", min_value=0.0)
    com_m: list = _f([0.0, 0.0, 0.0], "vector", "m", "Centre of mass in the tool frame.")
    inertia_kgm2: list = _f(
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "vector",
        "kg m^2",
        "Inertia about the centre of mass: Ixx, Iyy, Izz, Ixy, Ixz, Iyz (tool axes).",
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
class ControllerSection:
    """Which controller runs and its gains. Keys that do not apply to `type` are ignored."""

    type: str = _f("computed_torque", "str", "", "Controller.", choices=CONTROLLERS)
    model_payload_mass_kg: float = _f(
        0.0,
        "float",
        "kg",
        "Point load assumed by a fixed-model controller (computed_torque, pd_gravity).",
        min_value=0.0,
    )
    bandwidth_rad_s: float = _f(
        20.0,
        "floats",
        "rad/s",
        "Loop bandwidth w: every gain key left unset follows from it, damping_ratio and the inertia "
        "M_ii(q_design) (docs/robots.md, 'Gains that fit the arm'). Not used by kim_shin.",
    )
    kp_per_s2: float = _f(
        None,
        "floats",
        "1/s^2",
        "Position gain of the linearised loop (computed torque, Egeland: G1 = -kp, Craig); unset: w^2.",
        optional=True,
    )
    kd_per_s: float = _f(
        None,
        "floats",
        "1/s",
        "Velocity gain of the linearised loop (Egeland: G2 = -kd); unset: 2 zeta w.",
        optional=True,
    )
    kp_Nm_per_rad: float = _f(
        None, "floats", "N m/rad", "PD+gravity stiffness; unset: w^2 M_ii(q_design).", optional=True
    )
    kd_Nms_per_rad: float = _f(
        None,
        "floats",
        "N m s/rad",
        "PD+gravity damping (also Slotine-Li K_D); unset: 2 zeta w M_ii (Slotine-Li: w (zeta + sqrt(zeta^2 - 1)) M_ii).",
        optional=True,
    )
    lambda_per_s: float = _f(
        None,
        "floats",
        "1/s",
        "Slotine-Li and Craig sliding-surface bandwidth Lambda; unset: Craig w, Slotine-Li w (zeta - sqrt(zeta^2 - 1)).",
        optional=True,
    )
    mode: str = _f(
        "position", "str", "", "Egeland: what the estimator uses.", choices=("position", "position_velocity")
    )
    K1: float = _f(1.0, "floats", "", "Egeland position-estimator gain K1 (eq. 17a).")
    K2_times_T: float = _f(0.2, "floats", "", "Egeland K2 * T (eq. 17b); the paper's K2 = 0.2/T.")
    prediction: str = _f(
        "euler",
        "str",
        "",
        "Egeland predictor: the paper's Euler step or the exact ZOH one.",
        choices=("euler", "exact"),
    )
    natural_frequency_rad_s: float = _f(3.0, "floats", "rad/s", "Kim-Shin reference-model omega (eq. 3).")
    damping_ratio: float = _f(
        1.0,
        "floats",
        "",
        "Damping ratio zeta of the loop-bandwidth form; Kim-Shin: reference-model zeta (eq. 3).",
    )
    Q_position: float = _f(10.0, "floats", "", "Kim-Shin diag(Q), position entries (eq. 13).")
    Q_velocity: float = _f(1.0, "floats", "", "Kim-Shin diag(Q), velocity entries (eq. 13).")
    F: float = _f(2000.0, "matrix", "", "Kim-Shin integral feedback adaptation gain (eq. 10).")
    F_prime: float = _f(0.0, "matrix", "", "Kim-Shin proportional feedback adaptation gain (eq. 10).")
    M: float = _f(2000.0, "matrix", "", "Kim-Shin integral feedforward adaptation gain (eq. 11).")
    M_prime: float = _f(0.0, "matrix", "", "Kim-Shin proportional feedforward adaptation gain (eq. 11).")
    G_position: float = _f(1.0, "floats", "", "Kim-Shin weight G on q (eq. 10).")
    G_velocity: float = _f(1.0, "floats", "", "Kim-Shin weight G on qd (eq. 10).")
    N: float = _f(1.0, "matrix", "", "Kim-Shin weight N on r (eq. 11).")
    q_design_deg: list = _f(
        [],
        "vector",
        "deg",
        "Configuration whose inertia M(q_design) scales the gains (Kim-Shin: K_y, K_r; default: midway start-target).",
    )
    decoupled: bool = _f(True, "bool", "", "Kim-Shin: per-joint adaptation loops (else full matrices).")
    velocity_filter_cutoff_hz: float = _f(
        50.0, "float", "Hz", "Velocity from positions (when not measured): low-pass cut-off.", min_value=0.0
    )
    acceleration_filter_cutoff_hz: float = _f(
        30.0, "float", "Hz", "Craig-Hsu-Sastry: cut-off of the filtered velocity derivative.", min_value=0.0
    )


@dataclass(frozen=True)
class EstimatorSection:
    """The unknown payload parameters and how they are estimated."""

    parameters: str = _f(
        "mass", "str", "", "Unknown parameters theta.", choices=("mass", "mass_first_moment", "full")
    )
    point_m: list = _f(
        [0.0, 0.0, 0.0], "vector", "m", "For parameters = 'mass': where the point load sits (tool frame)."
    )
    nominal_inertia_kgm2: list = _f(
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "vector",
        "kg m^2",
        "For 'mass_first_moment': the known inertia about the tool origin (Ixx, Iyy, Izz, Ixy, Ixz, Iyz).",
    )
    theta0: list = _f([], "vector", "SI", "Initial estimate (default: zeros).")
    P0: float = _f(1.0, "matrix", "", "RPEM initial covariance P(0): number, diagonal or matrix.")
    V: float = _f(0.01, "matrix", "", "RPEM parameter random-walk covariance per sample (eq. 11).")
    W: float = _f(1e-6, "matrix", "", "RPEM measurement noise covariance (eq. 9).")
    trace_limit: float = _f(
        None, "float", "", "Cap on trace(P) (default 1000 trace(P0)).", optional=True, min_value=0.0
    )
    theta_min: list = _f([], "vector", "SI", "Lower bound the estimate is projected onto (empty: none).")
    theta_max: list = _f([], "vector", "SI", "Upper bound the estimate is projected onto (empty: none).")
    dead_zone: float = _f(
        0.0, "float", "", "Skip updates with normalised innovation below this.", min_value=0.0
    )
    gamma: float = _f(
        5.0,
        "matrix",
        "",
        "Slotine-Li / Craig adaptation gain Gamma (default 5: within 2 % of a 2 kg load in 3 s on ur5 and panda).",
    )
    project: bool = _f(
        True, "bool", "", "Slotine-Li / Craig: project theta onto the physical set (mass >= 0)."
    )


@dataclass(frozen=True)
class ReferenceSection:
    """The joint reference."""

    type: str = _f("hold", "str", "", "Reference kind.", choices=REFERENCES)
    start_pose: str = _f("", "str", "", "Named robot pose to start from (see `adaptarm robots`).")
    start_deg: list = _f([], "vector", "deg", "Start configuration (overrides start_pose).")
    target_pose: str = _f("", "str", "", "Named robot pose to go to.")
    target_deg: list = _f([], "vector", "deg", "Target configuration (overrides target_pose).")
    tool_target_m: list = _f(
        [], "vector", "m", "cartesian_step: tool target in the world frame, solved by IK."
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
    amplitude_deg: list = _f([20.0], "vector", "deg", "sines: amplitude per joint.")
    frequencies_hz: list = _f([0.3, 0.7, 1.1], "vector", "Hz", "sines: base frequencies.")


@dataclass(frozen=True)
class MeasurementSection:
    """What the controller measures."""

    mode: str = _f(
        "position_velocity", "str", "", "Measured signals.", choices=("position", "position_velocity")
    )
    position_noise_std_rad: float = _f(0.0, "float", "rad", "Std of Gaussian position noise.", min_value=0.0)
    velocity_noise_std_rad_s: float = _f(
        0.0, "float", "rad/s", "Std of Gaussian velocity noise.", min_value=0.0
    )
    position_resolution_rad: float = _f(
        0.0, "float", "rad", "Encoder quantisation step (0: none).", min_value=0.0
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
    "controller": ControllerSection,
    "estimator": EstimatorSection,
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
    controller: ControllerSection = field(default_factory=ControllerSection)
    estimator: EstimatorSection = field(default_factory=EstimatorSection)
    reference: ReferenceSection = field(default_factory=ReferenceSection)
    measurement: MeasurementSection = field(default_factory=MeasurementSection)
    simulation: SimulationSection = field(default_factory=SimulationSection)
    source: str = ""  # the file it came from, for error messages and relative paths

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (what a TOML file would hold)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for sec in SECTIONS:
            out[sec] = dataclasses.asdict(getattr(self, sec))
        return out

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A new scenario with dotted keys replaced, validated like a file."""
        raw = self.to_dict()
        for key, value in overrides.items():
            _set_dotted(raw, key, value, self.source)
        return from_dict(raw, source=self.source)


# ---------------------------------------------------------------------------- validation
def _err(key: str, problem: str, source: str) -> ConfigError:
    return ConfigError(key, problem, source or None)


def _number(key: str, v: Any, source: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(key, f"expected a number, got {type(v).__name__} {v!r}", source)
    f = float(v)
    if f != f or f in (float("inf"), float("-inf")):
        raise _err(key, "must be finite", source)
    return f


def _coerce(key: str, meta: dict, v: Any, source: str) -> Any:
    kind = meta["kind"]
    if v is None:
        if meta["optional"]:
            return None
        raise _err(key, "must not be empty", source)
    if kind == "str":
        if not isinstance(v, str):
            raise _err(key, f"expected a string, got {type(v).__name__} {v!r}", source)
        if meta["choices"] and v not in meta["choices"]:
            hint = difflib.get_close_matches(v, meta["choices"], n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise _err(key, f"{v!r} is not one of {', '.join(meta['choices'])}{extra}", source)
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise _err(key, f"expected true or false, got {v!r}", source)
        return v
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise _err(key, f"expected an integer, got {v!r}", source)
        if meta["min"] is not None and v < meta["min"]:
            raise _err(key, f"must be >= {meta['min']:g}, got {v}", source)
        if meta["max"] is not None and v > meta["max"]:
            raise _err(key, f"must be <= {meta['max']:g}, got {v}", source)
        return v
    if kind == "float":
        f = _number(key, v, source)
        if meta["min"] is not None and f < meta["min"]:
            raise _err(key, f"must be >= {meta['min']:g}, got {f:g}", source)
        if meta["max"] is not None and f > meta["max"]:
            raise _err(key, f"must be <= {meta['max']:g}, got {f:g}", source)
        return f
    if kind == "floats":
        if isinstance(v, (list, tuple)):
            return [_number(f"{key}[{i}]", x, source) for i, x in enumerate(v)]
        return _number(key, v, source)
    if kind == "vector":
        if not isinstance(v, (list, tuple)):
            raise _err(key, f"expected a list of numbers, got {type(v).__name__} {v!r}", source)
        return [_number(f"{key}[{i}]", x, source) for i, x in enumerate(v)]
    if kind == "matrix":
        if isinstance(v, (list, tuple)):
            if not v:
                raise _err(key, "expected a number, a diagonal or a square matrix, got an empty list", source)
            if any(isinstance(r, (list, tuple)) for r in v):
                if not all(isinstance(r, (list, tuple)) and len(r) == len(v) for r in v):
                    raise _err(key, "a matrix must be a square list of equal-length rows", source)
                return [
                    [_number(f"{key}[{i}][{j}]", x, source) for j, x in enumerate(r)] for i, r in enumerate(v)
                ]
            return [_number(f"{key}[{i}]", x, source) for i, x in enumerate(v)]
        return _number(key, v, source)
    if kind == "joint_values":
        if not isinstance(v, dict):
            raise _err(key, "expected a table {joint_name = value, ...}", source)
        return {str(k): _number(f"{key}.{k}", x, source) for k, x in v.items()}
    if kind == "friction":
        if isinstance(v, bool):
            return v
        if not isinstance(v, dict):
            raise _err(key, "expected true, false or a [robot.friction] table", source)
        out: dict[str, Any] = {}
        for k, x in v.items():
            if k == "model":
                if not isinstance(x, str):
                    raise _err(f"{key}.model", "expected a string", source)
                out[k] = x
            elif isinstance(x, (list, tuple)):
                out[k] = [_number(f"{key}.{k}[{i}]", y, source) for i, y in enumerate(x)]
            else:
                out[k] = _number(f"{key}.{k}", x, source)
        return out
    if kind == "changes":
        if not isinstance(v, list):
            raise _err(key, "expected a list of tables {t_s = ..., mass_kg = ...}", source)
        out = []
        for i, item in enumerate(v):
            if not isinstance(item, dict) or set(item) != {"t_s", "mass_kg"}:
                raise _err(f"{key}[{i}]", "expected a table with exactly t_s and mass_kg", source)
            t = _number(f"{key}[{i}].t_s", item["t_s"], source)
            m = _number(f"{key}[{i}].mass_kg", item["mass_kg"], source)
            if t < 0 or m < 0:
                raise _err(f"{key}[{i}]", "t_s and mass_kg must be >= 0", source)
            out.append({"t_s": t, "mass_kg": m})
        return out
    raise AssertionError(kind)


# Keys that were replaced: the old spelling is refused with the new one named.
REPLACED_KEYS = {
    "simulation.saturate_torque": 'replaced by simulation.torque_limits = "clip" (was true) or "flag" (was false)',
}


def _section(name: str, cls: type, raw: Any, source: str):
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise _err(name, "must be a table", source)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in raw.items():
        dotted = f"{name}.{key}"
        if dotted in REPLACED_KEYS:
            raise _err(dotted, REPLACED_KEYS[dotted], source)
        if key not in fields:
            hint = difflib.get_close_matches(key, list(fields), n=1)
            extra = f" (did you mean {name}.{hint[0]}?)" if hint else ""
            raise _err(dotted, f"unknown key{extra}", source)
        kwargs[key] = _coerce(dotted, fields[key].metadata, value, source)
    return cls(**kwargs)


def from_dict(raw: dict[str, Any], *, source: str = "") -> Scenario:
    """Validate a nested dict into a :class:`Scenario` (unknown keys and bad types are errors)."""
    if not isinstance(raw, dict):
        raise _err("scenario", "must be a table", source)
    kwargs: dict[str, Any] = {"source": source}
    for key, value in raw.items():
        if key in ("name", "description"):
            if not isinstance(value, str):
                raise _err(key, "expected a string", source)
            kwargs[key] = check_name(key, value, source) if key == "name" else value
        elif key in SECTIONS:
            kwargs[key] = _section(key, SECTIONS[key], value, source)
        else:
            hint = difflib.get_close_matches(key, [*SECTIONS, "name", "description"], n=1)
            extra = f" (did you mean {hint[0]}?)" if hint else ""
            raise _err(key, f"unknown section or key{extra}", source)
    return Scenario(**kwargs)


def read_toml(path: str | Path, what: str = "scenario") -> dict[str, Any]:
    """Parse a TOML file through the bounded loader (:mod:`adaptarm.loaders`)."""
    return loaders.read_toml(path, what)


def load(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read a scenario TOML file and apply ``overrides`` (dotted keys)."""
    path = Path(path)
    raw = read_toml(path)
    for key, value in (overrides or {}).items():
        _set_dotted(raw, key, value, str(path))
    return from_dict(raw, source=str(path))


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


def reference_markdown() -> str:
    """The scenario reference (``docs/scenarios.md``), generated from the declarations."""
    lines = [
        "# Scenario reference",
        "",
        "Generated from `adaptarm.scenarios` by `adaptarm scenario-doc`; a test keeps it in sync.",
        "Every key is optional; the default is used when it is absent. Override any key on the",
        "command line with `--set section.key=VALUE` (VALUE is TOML; bare words are strings).",
        "",
        "Top level: `name` (string), `description` (string).",
        "",
    ]
    for name, cls in SECTIONS.items():
        lines += [
            f"## [{name}]",
            "",
            (cls.__doc__ or "").strip(),
            "",
            "| key | type | unit | default | meaning |",
            "|---|---|---|---|---|",
        ]
        for f in dataclasses.fields(cls):
            meta = f.metadata
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            kind = meta["kind"] + (f" ({' / '.join(meta['choices'])})" if meta["choices"] else "")
            shown = "unset" if default is None else repr(default).replace("'", '"').replace("|", "\\|")
            lines.append(f"| `{f.name}` | {kind} | {meta['unit'] or '-'} | `{shown}` | {meta['doc']} |")
        lines.append("")
    lines += [
        "Kinds: `float` a number; `int` an integer; `bool` true/false; `str` a string;",
        "`floats` a number or a list of numbers (one per joint); `vector` a list of numbers; `matrix` a number",
        "(times identity), a list (diagonal) or a list of lists; `changes` a list of tables;",
        "`joint_values` a table of joint name = value (rad for revolute, m for prismatic joints);",
        "`friction` true/false or a table (see `robot.friction`).",
        "",
    ]
    return "\n".join(lines)
