"""The native (C++) backend: builds the C++ twins of a Python plant and controller and runs the loop.

The C++ core (``cpp/``, Python module ``adaptarm_native``) implements the plant and some of the
built-in controllers with the same order of floating-point operations as their Python twins in
:mod:`adaptarm.sim.loop` and :mod:`adaptarm.control.controllers`; Python stays the readable reference.
This module reads the already-built Python objects (gains, models, filters) and builds the twins,
so that the scenario machinery is unchanged. Measurement noise is drawn here, from the same seeded
generator and in the same order as :func:`adaptarm.sim.loop.simulate`, and handed to the C++
loop precomputed: both backends see identical inputs.

Backends: ``"python"``, ``"native"`` (an error if the scenario has no native twin) and ``"auto"``
(native when every part has a twin, else python; :func:`unsupported_reason` says why not).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from adaptarm.base.errors import ConfigError, DivergenceError
from adaptarm.control.controllers.base import Controller
from adaptarm.control.controllers.baselines import CraigHsuSastry, SlotineLi
from adaptarm.control.controllers.computed_torque import ComputedTorque
from adaptarm.control.controllers.egeland import EgelandAdaptiveCT
from adaptarm.control.controllers.kim_shin import KimShinAMFC
from adaptarm.control.controllers.pd_gravity import PDGravity
from adaptarm.model.robots import Robot
from adaptarm.sim.results import SimResult

__all__ = [
    "available",
    "BACKENDS",
    "controller_twin",
    "export_case",
    "floor_step_us",
    "plant_twin",
    "run_plan",
    "unsupported_reason",
    "write_case",
]

BACKENDS = ("auto", "python", "native")
_FRICTION_KIND = {"none": 0, "viscous_coulomb": 1, "sigmoid": 2}
_LIMITS = {"clip": 0, "flag": 1, "off": 2}
_TWINS = (ComputedTorque, PDGravity, EgelandAdaptiveCT, SlotineLi, CraigHsuSastry, KimShinAMFC)

try:  # the extension is optional: without it every scenario runs on python
    import adaptarm_native as _native

    IMPORT_ERROR = ""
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
    if robot.friction and robot.friction_model.model not in _FRICTION_KIND:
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
    """Why ``(plant, controller)`` cannot run natively, or ``None`` when it can."""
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


def floor_step_us(robot: Robot, number: int) -> float:
    """The C++-timed cost of one step at the dynamics floor (4 ``aba`` + 1 ``rnea``), in µs."""
    return _native.floor_step_us(robot.model.saveToString(), number)


def plant_twin(robot: Robot):
    """The C++ plant of ``robot`` (its model and, when enabled, its friction)."""
    fm = robot.friction_model
    kind = _FRICTION_KIND[fm.model] if robot.friction else 0
    return _native.Plant(
        robot.model.saveToString(),
        kind,
        fm.viscous_Nms_per_rad,
        fm.coulomb_Nm,
        fm.coulomb_smoothing_rad_s,
        fm.sigmoid_a_Nm,
        fm.sigmoid_b_s_per_rad,
        fm.sigmoid_c_rad_s,
    )


def _regressor_args(controller, *, minv_upper_only: bool = True) -> dict:
    """The C++ payload regressor's inputs: the bare model, the tool joint and the map's arrays."""
    from adaptarm.model.regressor import PayloadRegressor

    args = PayloadRegressor(controller.robot, controller.parameter_map).native_args()
    if not minv_upper_only:
        del args["minv_upper_only"]
    return args


def _egeland_twin(controller: EgelandAdaptiveCT, n: int):
    """Egeland's controller: the regressor, the estimator's state after ``reset(n)`` and the gains."""
    from adaptarm.control.estimators import RLSEstimator

    est = controller.estimator
    est.reset(n)  # what the controller's reset does: W sized to the measurement (RPEM: and Winv)
    if type(est) is RLSEstimator:
        estimator = {"theta0": est.theta0, "P0": est.P0, "W": est.W, "forgetting": float(est.forgetting)}
    else:
        estimator = _rpem_args(est)
    return _native.EgelandAdaptiveCT(
        **_regressor_args(controller), **estimator, **_egeland_gains(controller), name=controller.name
    )


def _rpem_args(est) -> dict:
    """RPEM's state after ``reset``: what the C++ estimator (and the exported case) needs."""
    empty = np.zeros(0)
    return {
        "theta0": est.theta0,
        "P0": est.P0,
        "V": est.V,
        "W": est.W,
        "Winv": est.Winv,
        "trace_limit": float(est.trace_limit),
        "theta_min": empty if est.theta_min is None else est.theta_min,
        "theta_max": empty if est.theta_max is None else est.theta_max,
        "dead_zone": float(est.dead_zone),
        "track_information": bool(est.track_information),
    }


def _egeland_gains(controller: EgelandAdaptiveCT) -> dict:
    """The mode, the predictor's discretisation and the gains of Egeland's controller."""
    return {
        "position_velocity": controller.mode == "position_velocity",
        "exact_prediction": controller.prediction == "exact",
        "kp": controller.kp,
        "kd": controller.kd,
        "K1": controller.K1,
        "K2_times_T": controller.K2T,
    }


def _craig_twin(controller: CraigHsuSastry):
    """Craig-Hsu-Sastry: the regressor's parameters, the gains, the filters and the projection."""
    return _native.CraigHsuSastry(
        **_regressor_args(controller),
        theta0=np.asarray(controller.theta0, dtype=float),
        gamma=np.asarray(controller.gamma, dtype=float),
        lambda_per_s=controller.psi,
        kp_per_s2=controller.kp,
        kd_per_s=controller.kv,
        project=bool(controller.project),
        project_inertia=controller.parameter_map.kind == "full",
        acceleration_filter_cutoff_hz=0.0 if controller.acc_cutoff is None else float(controller.acc_cutoff),
        velocity_filter_cutoff_hz=float(controller.velocity_filter.cutoff_hz),
        name=controller.name,
    )


def _kim_shin_twin(controller: KimShinAMFC):
    """Kim-Shin AMFC: the Lyapunov design (H), the linear gains and the adaptation gains."""
    g = controller.gain_matrices
    f = np.asarray
    return _native.KimShinAMFC(
        decoupled=bool(controller.decoupled),
        H=f(controller.H, dtype=float),
        K_y=f(controller.K_y, dtype=float),
        K_r=f(controller.K_r, dtype=float),
        F=controller.F,
        F_prime=controller.F_prime,
        M=controller.M,
        M_prime=controller.M_prime,
        N=controller.N,
        G_position=controller.G_position,
        G_velocity=controller.G_velocity,
        F_mat=f(g["F"], dtype=float),
        F_prime_mat=f(g["F_prime"], dtype=float),
        M_mat=f(g["M"], dtype=float),
        M_prime_mat=f(g["M_prime"], dtype=float),
        N_mat=f(g["N"], dtype=float),
        G_mat=f(g["G"], dtype=float),
        velocity_filter_cutoff_hz=float(controller.velocity_filter.cutoff_hz),
        name=controller.name,
    )


def _slotine_twin(controller: SlotineLi):
    """Slotine-Li: the regressor's parameters, the gains and the projection."""
    return _native.SlotineLi(
        **_regressor_args(controller, minv_upper_only=False),
        theta0=np.asarray(controller.theta0, dtype=float),
        gamma=np.asarray(controller.gamma, dtype=float),
        lambda_per_s=controller.lam,
        kd_Nms_per_rad=controller.kd,
        project=bool(controller.project),
        project_inertia=controller.parameter_map.kind == "full",  # mass >= 0, and the full map's inertia
        velocity_filter_cutoff_hz=float(controller.velocity_filter.cutoff_hz),
        name=controller.name,
    )


def controller_twin(controller: Controller):
    """The C++ twin of a built-in Python controller, with the same gains and model."""
    if type(controller) is EgelandAdaptiveCT:
        return _egeland_twin(controller, controller.robot.n)
    if type(controller) is SlotineLi:
        return _slotine_twin(controller)
    if type(controller) is CraigHsuSastry:
        return _craig_twin(controller)
    if type(controller) is KimShinAMFC:
        return _kim_shin_twin(controller)
    model = controller.robot.model.saveToString()
    cutoff = controller.velocity_filter.cutoff_hz
    if type(controller) is ComputedTorque:
        return _native.ComputedTorque(model, controller.kp, controller.kd, cutoff, controller.name)
    if type(controller) is PDGravity:
        return _native.PDGravity(model, controller.kp, controller.kd, cutoff, controller.name)
    raise ConfigError("simulation.backend", f"controller {controller.name!r} has no native twin")


def run_plan(plan, *, export_dir=None) -> SimResult:
    """Run a :class:`adaptarm.sim.loop.LoopPlan` on the C++ core; the same result as Python's loop.

    The checks and the set-up (timing plan, reference sampling, initial state) are the Python
    ones (:func:`adaptarm.sim.loop.plan_loop`); the loop (measurement, controller step,
    torque limits, divergence checks, RK4) is C++. ``export_dir`` also writes every input of
    the loop there (:func:`write_case`), for C++ programs that run it without Python
    (``cpp/examples/egeland_example.cpp``).
    """
    plant, controller, meas_model, rng = plan.plant, plan.controller, plan.meas_model, plan.rng
    reason = unsupported_reason(plant, controller)
    if reason is None and plan.torque_limits == "clip" and getattr(controller, "freeze_while_clipped", False):
        reason = "the native loop does not freeze the estimate while the torque is clipped"
    if reason is not None:
        raise ConfigError("simulation.backend", f"native: {reason}")
    n, T, sub, h = plant.n, plan.T, plan.sub, plan.h
    n_pre, n_log, k_all, times, switch_k = plan.n_pre, plan.n_log, plan.k_all, plan.times, plan.switch_k
    ref_q, ref_qd, ref_qdd, ref_r = plan.refs
    q0, v0, theta_states = plan.q0.copy(), plan.qd0, plan.theta_states
    torque_limits, max_speed_rad_s, tau_lim = plan.torque_limits, plan.max_speed_rad_s, plan.tau_lim
    plants = [plant_twin(r) for r in plan.robots]
    if (
        type(controller) is EgelandAdaptiveCT
        and controller.mode == "position_velocity"
        and not meas_model.has_velocity
    ):
        raise ConfigError("measurement.mode", "controller mode position_velocity needs velocity measurements")
    twin = controller_twin(controller)

    # Noise, drawn as simulate's measure() draws it: one call before reset, then one per sample;
    # per call n position draws then n velocity draws (a block draw equals the sequence of calls).
    calls = len(k_all) + 1
    sig_q, sig_v, res = (
        meas_model.position_noise_std_rad,
        meas_model.velocity_noise_std_rad_s,
        meas_model.position_resolution_rad,
    )
    draw_q, draw_v = sig_q > 0, meas_model.has_velocity and sig_v > 0
    noise_q = noise_qd = np.zeros((0, n))  # empty: no noise
    if draw_q or draw_v:
        z = rng.standard_normal((calls, int(draw_q) + int(draw_v), n))
        if draw_q:
            noise_q = np.ascontiguousarray(sig_q * z[:, 0])
        if draw_v:
            noise_qd = np.ascontiguousarray(sig_v * z[:, -1])

    log_q = np.zeros((n_log, n))
    log_qd = np.zeros((n_log, n))
    log_tau = np.zeros((n_log, n))
    log_step_ns = np.zeros(n_log, dtype=np.int64)
    log_plant = np.zeros(n_log, dtype=np.int64)
    saturated = np.zeros(n, dtype=np.int64)
    c = np.ascontiguousarray
    if export_dir is not None:
        write_case(
            export_dir,
            plan.robots,
            controller,
            {
                "times": times,
                "ref_q": ref_q,
                "ref_qd": ref_qd,
                "ref_qdd": ref_qdd,
                "ref_r": ref_r,
                "noise_q": noise_q,
                "noise_qd": noise_qd,
                "q0": q0,
                "qd0": v0,
                "tau_limits": tau_lim,
                "switch_k": np.array(switch_k, dtype=float),
                "n_pre": n_pre,
                "sample_period_s": T,
                "steps_per_sample": sub,
                "plant_step_s": h,
                "torque_limits": _LIMITS[torque_limits],
                "max_speed_rad_s": max_speed_rad_s,
                "has_velocity": int(meas_model.has_velocity),
                "position_resolution_rad": res,
                "theta_true": np.array(theta_states) if theta_states is not None else np.zeros((0, 0)),
            },
        )
    wall0 = time.perf_counter()
    # Signal buffers are sized after reset inside run; the twin names them up front.
    sig_names, sig_sizes = _signal_layout(twin, n, T)
    log_sig = [np.full((n_log, size), np.nan) for size in sig_sizes]
    out = _native.run(
        plants,
        switch_k,
        twin,
        c(times, dtype=float),
        c(ref_q),
        c(ref_qd),
        c(ref_qdd),
        c(ref_r),
        noise_q,
        noise_qd,
        meas_model.has_velocity,
        float(res),
        q0,
        c(v0),
        n_pre,
        float(T),
        int(sub),
        float(h),
        _LIMITS[torque_limits],
        tau_lim.copy(),
        float(max_speed_rad_s),
        log_q,
        log_qd,
        log_tau,
        log_sig,
        log_step_ns,
        log_plant,
        saturated,
    )
    wall = time.perf_counter() - wall0
    status, message = "ok", ""
    k_end = int(out["k_end"])
    if out["diverged"]:
        status = "diverged"
        name, sig = controller.name, out["bad_signal"]
        detail = {
            "max_speed": f"|qd| > {max_speed_rad_s:g} rad/s",
            "absurd": "non-finite or larger than 1e12",
        }.get(out["bad_detail"], "")
        message = str(DivergenceError(float(out["bad_t_s"]), sig, name, detail))
    sl = slice(0, k_end)
    signals = {}
    for name, buf in zip(sig_names, log_sig, strict=True):
        if name == "information":  # (p, p), row-major
            p = int(round(np.sqrt(buf.shape[1])))
            buf = buf.reshape(n_log, p, p)
        signals[name] = buf[sl]
    return plan.result(
        k_end=k_end,
        logs=(log_q, log_qd, log_tau, log_step_ns, log_plant),
        signals=signals,
        saturated=saturated,
        status=status,
        message=message,
        wall_time_s=wall,
        backend="native",
        backend_reason=None,
    )


def _signal_layout(twin, n: int, T: float) -> tuple[list[str], list[int]]:
    """The twin's signal names and sizes (known after a reset; the loop resets it again)."""
    twin.reset(0.0, np.zeros(n), np.zeros(n), T)
    return list(twin.signal_names), list(twin.signal_sizes)


def write_case(folder, plants: list[Robot], controller: Controller, loop: dict) -> None:
    """Write a native loop's inputs as text: ``plant_I.txt`` and ``controller_model.txt``
    (Pinocchio text archives) and ``arrays.txt``, one ``NAME ROWS COLS VALUES...`` line per array
    with the values as exact hexadecimal floats (read back by ``std::strtod``)."""
    from pathlib import Path

    from adaptarm.control.estimators import RPEMEstimator

    kind = {ComputedTorque: 0, PDGravity: 1, EgelandAdaptiveCT: 2}.get(type(controller))
    if kind is None or (kind == 2 and type(controller.estimator) is not RPEMEstimator):
        raise ConfigError(
            "controller.type",
            "export_case writes computed torque, PD + gravity and Egeland with RPEM only "
            f"(the C++ example's inputs), not {type(controller).__name__}",
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    arrays = dict(loop)
    for i, r in enumerate(plants):
        (folder / f"plant_{i}.txt").write_text(r.model.saveToString())
        fm = r.friction_model
        arrays[f"plant_{i}_friction"] = np.stack(
            [
                fm.viscous_Nms_per_rad,
                fm.coulomb_Nm,
                fm.coulomb_smoothing_rad_s,
                fm.sigmoid_a_Nm,
                fm.sigmoid_b_s_per_rad,
                fm.sigmoid_c_rad_s,
            ]
        )
        arrays[f"plant_{i}_friction_kind"] = _FRICTION_KIND[fm.model] if r.friction else 0
    arrays["n_plants"] = len(plants)
    arrays["velocity_filter_cutoff_hz"] = getattr(getattr(controller, "_vel", None), "cutoff_hz", 50.0)
    arrays["kp"], arrays["kd"] = controller.kp, controller.kd
    arrays["controller_kind"] = kind
    if kind == 2:
        controller.estimator.reset(controller.robot.n)
        reg = _regressor_args(controller, minv_upper_only=False)
        (folder / "controller_model.txt").write_text(reg.pop("bare_model"))
        arrays |= reg | _rpem_args(controller.estimator) | _egeland_gains(controller)
    else:
        (folder / "controller_model.txt").write_text(controller.robot.model.saveToString())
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
