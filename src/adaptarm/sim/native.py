"""The native (C++) backend: builds the C++ twins of a Python plant and controller and runs the loop.

The C++ core (``cpp/``, Python module ``adaptarm_native``) implements the plant and some of the
built-in controllers with the same order of floating-point operations as their Python twins in
:mod:`adaptarm.sim.plant` and :mod:`adaptarm.control.controllers`; Python stays the readable
reference. Every Python class with a twin says how to build it (``native_args()``, the keyword
arguments of the C++ constructor of the same name), so this module reaches into no object. The
loop's inputs are one :class:`adaptarm_native.LoopInput`, built once from the
:class:`~adaptarm.sim.loop.LoopPlan` (:func:`loop_input`) for both :func:`run_plan` and
:func:`write_case`. Measurement noise is drawn here, from the same seeded generator and in the
same order as :func:`adaptarm.sim.loop.simulate`, and handed to the C++ loop precomputed: both
backends see identical inputs. After a native run the Python controller is reset as the Python
loop resets it and brought to its twin's final state
(:meth:`~adaptarm.control.twin_state.TwinState.load_native_state`): whichever backend ran, the
object then holds the state a Python run leaves.

Backends: ``"python"``, ``"native"`` (an error if the scenario has no native twin) and ``"auto"``
(native when every part has a twin, else python; :func:`supports` says why not).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adaptarm.base import memo
from adaptarm.base.errors import ConfigError, DivergenceError
from adaptarm.control.controllers.base import Controller, Measurement
from adaptarm.control.controllers.baselines import CraigHsuSastry, SlotineLi
from adaptarm.control.controllers.computed_torque import ComputedTorque
from adaptarm.control.controllers.egeland import EgelandAdaptiveCT
from adaptarm.control.controllers.kim_shin import KimShinAMFC
from adaptarm.control.controllers.pd_gravity import PDGravity
from adaptarm.model.robots import Robot
from adaptarm.sim.plant import FRICTION_KINDS, Plant, native_plant_args
from adaptarm.sim.results import SimResult

__all__ = [
    "available",
    "BACKENDS",
    "controller_twin",
    "export_case",
    "floor_step_us",
    "loop_input",
    "plant_twin",
    "run_plan",
    "Support",
    "supports",
    "unsupported_reason",
    "write_case",
]

BACKENDS = ("auto", "python", "native")
_LIMITS = {"clip": 0, "flag": 1, "off": 2}
_TWINS = (ComputedTorque, PDGravity, EgelandAdaptiveCT, SlotineLi, CraigHsuSastry, KimShinAMFC)
_EXPORTABLE = {ComputedTorque: 0, PDGravity: 1, EgelandAdaptiveCT: 2}  # what cpp/examples reads

try:  # the extension is optional: without it every scenario runs on python
    import adaptarm_native as _native

    IMPORT_ERROR = ""
    if not hasattr(_native, "LoopInput"):  # pragma: no cover - a build of an older cpp/
        _native = None
        IMPORT_ERROR = "the native extension is out of date (no LoopInput): rebuild it (make install)"
except ImportError as exc:  # pragma: no cover - exercised only without the extension
    _native = None
    IMPORT_ERROR = f"the native extension is not installed ({exc})"


def available() -> bool:
    """Whether the C++ extension ``adaptarm_native`` imports."""
    return _native is not None


def _robot_reason(robot: Robot, role: str) -> str | None:
    if robot.has_mimic:
        return f"the {role} has mimic joints (the native plant has no mimic forward dynamics)"
    if robot.model.nq != robot.model.nv:
        return f"the {role} has joints whose configuration is not one angle (nq != nv)"
    if robot.friction and robot.friction_model.model not in FRICTION_KINDS:
        return f"the {role}'s friction model {robot.friction_model.model!r} has no native twin"
    return None


_told_missing = False  # the missing extension is reported once per process


def _missing_extension() -> str:
    """The reason for the fallback; the first time, also a warning that says what happens."""
    global _told_missing
    if not _told_missing:
        _told_missing = True
        warnings.warn(f"{IMPORT_ERROR}: every run uses the python backend", RuntimeWarning, stacklevel=3)
    return IMPORT_ERROR


def unsupported_reason(plant: Robot, controller: Controller) -> str | None:
    """Why ``(plant, controller)`` cannot run natively, or ``None`` when it can (any loop options)."""
    if _native is None:
        return _missing_extension()
    if type(controller) not in _TWINS:
        return (
            f"controller {type(controller).__name__} ({controller.name!r}) has no native twin "
            f"(native: {', '.join(c.__name__ for c in _TWINS)})"
        )
    if isinstance(controller, EgelandAdaptiveCT):
        from adaptarm.control.estimators import RLSEstimator, RPEMEstimator

        if type(controller.estimator) not in (RPEMEstimator, RLSEstimator):
            return f"the native Egeland controller has RPEM and RLS only, not {type(controller.estimator).__name__}"
    return _robot_reason(plant, "plant") or _robot_reason(controller.robot, "controller's model")


@dataclass(frozen=True)
class Support:
    """Whether the native loop runs a plan: true when ``reason`` is ``None``, else ``reason`` says why not."""

    reason: str | None = None

    def __bool__(self) -> bool:
        return self.reason is None


def supports(plan) -> Support:
    """Whether the C++ loop runs ``plan`` (a :class:`~adaptarm.sim.loop.LoopPlan`): the one check of
    both backends (:func:`adaptarm.sim.loop.simulate`'s choice and :func:`run_plan`'s refusal).
    Every loop option runs natively (torque limits under every ``estimator.clipped_torque`` mode
    included): only the plant and the controller decide (:func:`unsupported_reason`)."""
    return Support(unsupported_reason(plan.plant, plan.controller))


def floor_step_us(robot: Robot, number: int) -> float:
    """The C++-timed cost of one step at the dynamics floor (4 ``aba`` + 1 ``rnea``), in µs."""
    return _native.floor_step_us(robot.model.saveToString(), number)


def plant_twin(robot: Robot):
    """The C++ plant of ``robot`` (its model and, when enabled, its friction).

    In a sweep worker (:func:`adaptarm.base.memo.memoizing`) the model is not written and read
    as text each run: the bare model is read once (:func:`_parsed_model`) and the plant is its
    copy with the tool body's inertia (:func:`_plant_model`).
    """
    if memo.active() is None:
        return _native.Plant(**native_plant_args(robot))
    return _native.Plant(model=_plant_model(robot), **native_plant_args(robot, model=False))


def _parsed_model(model):
    """``adaptarm_native.Model`` of a Pinocchio model, read once per model in a sweep worker."""
    return memo.memoized("native_model", (model,), (), lambda: _native.Model(model.saveToString()))


def _only_tool_body_differs(model, bare, j: int) -> bool:
    """Whether ``model`` is ``bare`` but for body ``j``'s inertia, as :meth:`Robot.with_payload` makes it."""
    if model.njoints != bare.njoints or model.gravity != bare.gravity:
        return False
    if not np.array_equal(model.armature, bare.armature):
        return False
    return all(model.inertias[i] == bare.inertias[i] for i in range(1, model.njoints) if i != j)


def _plant_model(robot: Robot):
    """The plant's model for its twin: the bare model's (read once) with the tool body's inertia of
    ``robot.model`` (mass, centre of mass and inertia about it, exactly), which is all a payload
    changes; the model's own text when it differs from the bare one elsewhere."""
    model, bare, j = robot.model, robot.bare_model, robot.tool_joint_id
    if model is bare:
        return _parsed_model(model)
    if not _only_tool_body_differs(model, bare, j):
        return model.saveToString()
    body = model.inertias[j]
    return _parsed_model(bare).with_inertia(j, body.mass, np.asarray(body.lever), np.asarray(body.inertia))


def controller_twin(controller: Controller):
    """The C++ twin of a built-in Python controller (the class of the same name), from its ``native_args()``.

    In a sweep worker the model's text (the same string run after run) is read once.
    """
    if type(controller) not in _TWINS:
        raise ConfigError("simulation.backend", f"controller {controller.name!r} has no native twin")
    args = controller.native_args()
    if memo.active() is not None:
        for key in ("model", "bare_model"):
            if isinstance(args.get(key), str):
                text = args[key]
                args[key] = memo.memoized(
                    "native_model_text", (), text, lambda text=text: _native.Model(text)
                )
    return getattr(_native, type(controller).__name__)(**args)


def _noise(plan) -> tuple[np.ndarray, np.ndarray]:
    """Measurement noise, drawn as simulate's measure() draws it: one call before reset, then one
    per sample; per call n position draws then n velocity draws (a block draw equals the sequence
    of calls). An empty (0, n) array: no noise."""
    meas, n = plan.meas_model, plan.plant.n
    sig_q, sig_v = meas.position_noise_std_rad, meas.velocity_noise_std_rad_s
    draw_q, draw_v = sig_q > 0, meas.has_velocity and sig_v > 0
    noise_q = noise_qd = np.zeros((0, n))
    if draw_q or draw_v:
        z = plan.rng.standard_normal((len(plan.k_all) + 1, int(draw_q) + int(draw_v), n))
        if draw_q:
            noise_q = np.ascontiguousarray(sig_q * z[:, 0])
        if draw_v:
            noise_qd = np.ascontiguousarray(sig_v * z[:, -1])
    return noise_q, noise_qd


_REF_FIELDS = ("ref_q", "ref_qd", "ref_qdd", "ref_r")


def loop_input(plan, *, adopt_refs: bool = False, check: bool = True):
    """The C++ loop's inputs (:class:`adaptarm_native.LoopInput`) for ``plan``, noise drawn; checked.

    With ``adopt_refs``, ``plan.refs`` become views of the LoopInput's own copies of the
    reference, each Python array let go as soon as it is copied: one copy of the reference in
    memory instead of two while the loop runs (the values are the same). ``check=False`` leaves
    the check (``LoopInput.validate``) to ``adaptarm_native.run``, which makes it anyway.
    """
    noise_q, noise_qd = _noise(plan)
    fields = {
        "times": plan.times,
        "noise_q": noise_q,
        "noise_qd": noise_qd,
        "q0": plan.q0,
        "qd0": plan.qd0,
        "tau_limits": plan.tau_lim,
        "switch_k": [int(k) for k in plan.switch_k],
        "n_pre": int(plan.n_pre),
        "sample_period_s": float(plan.T),
        "steps_per_sample": int(plan.sub),
        "plant_step_s": float(plan.h),
        "torque_limits": _LIMITS[plan.torque_limits],
        "max_speed_rad_s": float(plan.max_speed_rad_s),
        "has_velocity": bool(plan.meas_model.has_velocity),
        "position_resolution_rad": float(plan.meas_model.position_resolution_rad),
    }
    loop = _native.LoopInput()
    for name, value in fields.items():
        setattr(loop, name, np.asarray(value, dtype=float) if isinstance(value, np.ndarray) else value)
    refs = list(plan.refs)
    if adopt_refs:
        plan.refs = None  # the list holds the only references left to the arrays
    for i, name in enumerate(_REF_FIELDS):
        setattr(loop, name, np.asarray(refs[i], dtype=float))
        if adopt_refs:
            refs[i] = getattr(loop, name)  # a view of the copy; the Python array goes
    if adopt_refs:
        plan.refs = tuple(refs)
    if check:
        loop.validate()
    return loop


def run_plan(plan, *, export_dir=None, keep_controller_state: bool = True) -> SimResult:
    """Run a :class:`adaptarm.sim.loop.LoopPlan` on the C++ core; the same result as Python's loop.

    The checks and the set-up (timing plan, reference sampling, initial state) are the Python
    ones (:func:`adaptarm.sim.loop.plan_loop`); the loop (measurement, controller step,
    torque limits, divergence checks, RK4) is C++. ``export_dir`` also writes every input of
    the loop there (:func:`write_case`), for C++ programs that run it without Python
    (``cpp/examples/egeland_example.cpp``).
    """
    support = supports(plan)
    if not support:
        raise ConfigError("simulation.backend", f"native: {support.reason}")
    controller = plan.controller
    pv = type(controller) is EgelandAdaptiveCT and controller.mode == "position_velocity"
    if pv and not plan.meas_model.has_velocity:
        raise ConfigError("measurement.mode", "controller mode position_velocity needs velocity measurements")
    try:  # the core checks every argument again: a refusal there is one line, like Python's
        plants = [plant_twin(r) for r in plan.robots]
        twin = controller_twin(controller)
        # In a sweep worker the reference is the memo's (read-only, kept for the next run): the
        # result views it, and the loop's copy goes with the loop, instead of being adopted.
        loop = loop_input(plan, adopt_refs=memo.active() is None, check=export_dir is not None)
        if export_dir is not None:
            theta_true = np.zeros((0, 0)) if plan.theta_states is None else np.array(plan.theta_states)
            write_case(export_dir, plan.robots, controller, loop, theta_true=theta_true)
        wall0 = time.perf_counter()
        out = _native.run(plants, twin, loop)
        wall = time.perf_counter() - wall0
    except ConfigError:
        raise
    except ValueError as exc:  # ConfigError is a ValueError: the core's own refusals only
        raise ConfigError("simulation.backend", f"the native core refused {exc}") from None
    if keep_controller_state:
        _adopt_twin_state(controller, twin, loop)
    return _result(plan, out, wall)


def _first_measurement(loop) -> Measurement:
    """The measurement both loops reset the controller with: ``q0`` and ``qd0`` with the noise of
    row 0, the position quantised (the C++ loop's and :func:`adaptarm.sim.loop.simulate`'s)."""
    q = np.array(loop.q0, dtype=float)
    if loop.noise_q.shape[0]:
        q += loop.noise_q[0]
    res = loop.position_resolution_rad
    if res > 0:
        np.round(q / res, out=q)
        q *= res
    qd = None
    if loop.has_velocity:
        qd = np.array(loop.qd0, dtype=float)
        if loop.noise_qd.shape[0]:
            qd += loop.noise_qd[0]
    return Measurement(q=q, qd=qd)


def _adopt_twin_state(controller: Controller, twin, loop) -> None:
    """After a native run: ``controller`` reset as the loop reset it (:func:`_first_measurement`),
    then brought to its ``twin``'s final state (``twin.state()``, loaded by the controller's
    ``load_native_state``), so that it holds what a Python run of ``loop`` leaves."""
    controller.reset(float(loop.times[0]), _first_measurement(loop), float(loop.sample_period_s))
    controller.load_native_state(twin.state())


def _result(plan, out: dict, wall_time_s: float) -> SimResult:
    """The :class:`SimResult` of a native run: the status and the logs cut at ``k_end``."""
    status, message, k_end = "ok", "", int(out["k_end"])
    if out["diverged"]:
        status = "diverged"
        detail = {
            "max_speed": f"|qd| > {plan.max_speed_rad_s:g} rad/s",
            "absurd": "non-finite or larger than 1e12",
        }.get(out["bad_detail"], "")
        message = str(DivergenceError(float(out["bad_t_s"]), out["bad_signal"], plan.controller.name, detail))
    signals = {}
    for name, buf in zip(out["signal_names"], out["signals"], strict=True):
        if name == "information":  # (p, p), row-major
            p = int(round(np.sqrt(buf.shape[1])))
            buf = buf.reshape(plan.n_log, p, p)
        signals[name] = buf[:k_end]
    return plan.result(
        k_end=k_end,
        logs=(out["q"], out["qd"], out["tau"], out["step_ns"], out["plant_index"]),
        signals=signals,
        saturated=out["saturated"],
        status=status,
        message=message,
        wall_time_s=wall_time_s,
        backend="native",
        backend_reason=None,
    )


def write_case(folder, plants: list[Robot], controller: Controller, loop, *, theta_true=None) -> None:
    """Write a native loop's inputs as text: ``plant_I.txt`` and ``controller_model.txt``
    (Pinocchio text archives) and ``arrays.txt``, one ``NAME ROWS COLS VALUES...`` line per array
    with the values as exact hexadecimal floats (read back by ``std::strtod``). ``loop`` is the
    :class:`adaptarm_native.LoopInput` of the run (every field under its own name); the
    controller's and the plants' arrays are their ``native_args()``."""
    from adaptarm.control.estimators import RPEMEstimator

    kind = _EXPORTABLE.get(type(controller))
    if kind is None or (kind == 2 and type(controller.estimator) is not RPEMEstimator):
        raise ConfigError(
            "controller.type",
            "export_case writes computed torque, PD + gravity and Egeland with RPEM only "
            f"(the C++ example's inputs), not {type(controller).__name__}",
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    arrays = {name: getattr(loop, name) for name in type(loop).FIELDS}
    arrays["theta_true"] = np.zeros((0, 0)) if theta_true is None else theta_true
    for i, r in enumerate(plants):
        args = Plant(r).native_args()
        (folder / f"plant_{i}.txt").write_text(args.pop("model"))
        arrays[f"plant_{i}_friction_kind"] = args.pop("friction_kind")
        arrays[f"plant_{i}_friction"] = np.stack(
            [args[k] for k in ("viscous", "coulomb", "smoothing", "a", "b", "c")]
        )
    arrays["n_plants"] = len(plants)
    args = controller.native_args()
    args.pop("name")
    (folder / "controller_model.txt").write_text(args.pop("bare_model", None) or args.pop("model"))
    arrays |= args
    arrays["kp"], arrays["kd"] = controller.kp, controller.kd
    arrays["controller_kind"] = kind
    lines = []
    for name, value in arrays.items():
        a = np.atleast_2d(np.asarray(value, dtype=float))
        if a.size == 0:
            a = a.reshape(0, 0)
        vals = " ".join(float(x).hex() for x in a.ravel())
        lines.append(f"{name} {a.shape[0]} {a.shape[1]} {vals}".rstrip())
    (folder / "arrays.txt").write_text("\n".join(lines) + "\n")


def export_case(setup, folder) -> SimResult:
    """Run a built scenario (:class:`adaptarm.scenario.build.Setup`) natively and write its loop inputs to
    ``folder`` (:func:`write_case`); returns the run's result."""
    return setup.simulate(backend="native", export_dir=folder)
