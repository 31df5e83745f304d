"""Sampled-data simulation: a continuous-time plant under a discrete-time controller.

The plant is integrated by fixed-step RK4 on Pinocchio's forward dynamics (ABA). The
controller runs once per sample period on the (noisy, quantised) measurement; its torque is
held constant in between (zero-order hold). The plant step must divide the sample period.
Payload events change the plant at sample instants; the controller is not told.

The plant integrator lives in :mod:`adaptarm.sim.plant`, what the controller sees in
:mod:`adaptarm.sim.measurement` and the run's status in :mod:`adaptarm.sim.verdict`; this
module is the loop that ties them together.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from adaptarm.base import memo
from adaptarm.base.errors import ConfigError, DivergenceError
from adaptarm.base.memo import memoized, unchanging
from adaptarm.control.controllers.base import Controller, Measurement, ReferenceSample
from adaptarm.model.robots import Robot
from adaptarm.model.trajectories import Reference
from adaptarm.sim.arguments import check_simulate_arguments
from adaptarm.sim.measurement import MeasurementModel, PayloadEvent
from adaptarm.sim.plant import Plant, check_friction_step
from adaptarm.sim.results import SimResult
from adaptarm.sim.samples import sample_reference
from adaptarm.sim.timing import plan as plan_timing
from adaptarm.sim.verdict import (
    DEFAULT_SETTLING_WINDOW_S,
    DEFAULT_TRACKING_TOLERANCE_DEG,
    judge,
    settling_mask,
)

__all__ = [
    "ABSURD_SIGNAL_SQ",
    "build_result",
    "DEFAULT_TRACKING_TOLERANCE_RAD",
    "LoopPlan",
    "MeasurementModel",
    "PayloadEvent",
    "MAX_REFERENCE_ACCELERATION_RAD_S2",
    "plan_loop",
    "simulate",
    "TORQUE_LIMIT_MODES",
]

TORQUE_LIMIT_MODES = ("clip", "flag", "off")
ABSURD_SIGNAL_SQ = 1e24  # a controller signal (estimate, gain, covariance) beyond 1e12 is divergence
DEFAULT_TRACKING_TOLERANCE_RAD = math.radians(DEFAULT_TRACKING_TOLERANCE_DEG)


def simulate(
    plant: Robot,
    controller: Controller,
    reference: Reference,
    *,
    duration_s: float,
    sample_period_s: float,
    plant_step_s: float | None = None,
    measurement: MeasurementModel | None = None,
    q0_rad: np.ndarray | None = None,
    qd0_rad_s: np.ndarray | None = None,
    torque_limits: str = "flag",
    events: Sequence[PayloadEvent] = (),
    rng: np.random.Generator | None = None,
    pre_roll_s: float = 0.0,
    max_speed_rad_s: float = 1e3,
    scenario: str = "",
    tracking_tolerance_rad: float = DEFAULT_TRACKING_TOLERANCE_RAD,
    settling_window_s: float = DEFAULT_SETTLING_WINDOW_S,
    backend: str = "python",
    export_dir=None,
    keep_controller_state: bool = True,
) -> SimResult:
    """Simulate ``plant`` under ``controller`` tracking ``reference``.

    Parameters
    ----------
    plant, controller, reference, duration_s, ..., settling_window_s
        The loop's set-up, each as in :func:`plan_loop` (checked there before the first sample).
    backend : {"python", "native", "auto"}
        ``"native"`` runs the loop on the C++ core (:mod:`adaptarm.sim.native`; an error when the
        plant or controller has no native twin); ``"auto"`` does so when they all have one and
        runs python otherwise, with the reason in ``meta["backend_reason"]``.
    export_dir : path, optional
        Native loop only: also write every input of the loop there
        (:func:`adaptarm.sim.native.write_case`), for C++ programs that run it without Python.
    keep_controller_state : bool
        After a native run, bring ``controller`` to its twin's final state, as a python run
        leaves it (default); ``False`` skips that, for a caller that discards it (a sweep).

    Returns
    -------
    SimResult
        ``status`` and ``flags`` are judged over the whole run (:func:`adaptarm.sim.verdict.judge`);
        a ``"diverged"`` run's logs stop at the offending sample.
    """
    _check_choices(torque_limits, backend)
    check_simulate_arguments(  # types and values, before any work (adaptarm.sim.arguments)
        plant, controller, reference, duration_s=duration_s, sample_period_s=sample_period_s,
        plant_step_s=plant_step_s, measurement=measurement, q0_rad=q0_rad, qd0_rad_s=qd0_rad_s,
        events=events, rng=rng, pre_roll_s=pre_roll_s, max_speed_rad_s=max_speed_rad_s,
        keep_controller_state=keep_controller_state,
    )  # fmt: skip
    plan = plan_loop(
        plant,
        controller,
        reference,
        duration_s=duration_s,
        sample_period_s=sample_period_s,
        plant_step_s=plant_step_s,
        measurement=measurement,
        q0_rad=q0_rad,
        qd0_rad_s=qd0_rad_s,
        torque_limits=torque_limits,
        events=events,
        rng=rng,
        pre_roll_s=pre_roll_s,
        max_speed_rad_s=max_speed_rad_s,
        scenario=scenario,
        tracking_tolerance_rad=tracking_tolerance_rad,
        settling_window_s=settling_window_s,
    )
    return _run_on_backend(plan, backend, export_dir, keep_controller_state)


def _run_on_backend(plan, backend: str, export_dir, keep_controller_state: bool) -> SimResult:
    """The plan on the backend :func:`simulate` was asked for (``"auto"``: native when supported)."""
    from adaptarm.sim import native

    backend_reason = None if backend == "python" else native.supports(plan).reason
    if backend == "native" and backend_reason is not None:
        raise ConfigError("simulation.backend", f"native: {backend_reason}")
    if backend != "python" and backend_reason is None:
        return native.run_plan(plan, export_dir=export_dir, keep_controller_state=keep_controller_state)
    if export_dir is not None:
        why = f": {backend_reason}" if backend_reason else ""
        raise ConfigError("simulation.backend", f"export_dir needs the native loop{why}")
    return _PythonLoop(plan).run(backend_reason)


def _check_choices(torque_limits: str, backend: str) -> None:
    """The two keyword choices of :func:`simulate`, each a one-line error naming its key."""
    from adaptarm.sim.native import BACKENDS

    if torque_limits not in TORQUE_LIMIT_MODES:
        raise ConfigError(
            "simulation.torque_limits",
            f"must be one of {', '.join(TORQUE_LIMIT_MODES)}, got {torque_limits!r}",
        )
    if backend not in BACKENDS:
        raise ConfigError("simulation.backend", f"must be one of {', '.join(BACKENDS)}, got {backend!r}")


class _PythonLoop:
    """The Python reference loop over a :class:`LoopPlan`: buffers, one sample, the run."""

    def __init__(self, plan: LoopPlan):
        self.plan = plan
        n, n_log = plan.plant.n, plan.n_log
        self.q, self.v = plan.q0.copy(), plan.qd0.copy()
        self.plants = [Plant(r) for r in plan.robots]
        mm = plan.meas_model
        self.meas = Measurement(q=np.zeros(n), qd=np.zeros(n) if mm.has_velocity else None)
        self.refs = ReferenceSample(q=np.zeros(n), qd=np.zeros(n), qdd=np.zeros(n), r=np.zeros(n))
        self.tau_hold = np.zeros(n)
        self.abs_tau = np.zeros(n)
        self.over = np.zeros(n, dtype=bool)
        self.saturated = np.zeros(n, dtype=np.int64)  # logged samples over a limit, per joint
        self.clipped = False  # whether the torque now held was clipped
        self.log_q = np.zeros((n_log, n))
        self.log_qd = np.zeros((n_log, n))
        self.log_tau = np.zeros((n_log, n))
        self.log_step_ns = np.zeros(n_log, dtype=np.int64)
        self.log_sig: dict[str, np.ndarray] = {}
        self.log_plant = np.zeros(n_log, dtype=np.int64)

    def measure(self) -> None:
        """The controller's measurement of the true state: noise (plan's generator), quantisation."""
        mm, meas, n, rng = self.plan.meas_model, self.meas, self.plan.plant.n, self.plan.rng
        meas.q[:] = self.q
        if mm.position_noise_std_rad > 0:
            meas.q += mm.position_noise_std_rad * rng.standard_normal(n)
        if mm.position_resolution_rad > 0:
            np.round(meas.q / mm.position_resolution_rad, out=meas.q)
            meas.q *= mm.position_resolution_rad
        if meas.qd is not None:
            meas.qd[:] = self.v
            if mm.velocity_noise_std_rad_s > 0:
                meas.qd += mm.velocity_noise_std_rad_s * rng.standard_normal(n)

    def limit(self, k: int) -> None:
        """Count (logged samples) and, under ``"clip"``, saturate the torque to hold."""
        plan, tau = self.plan, self.tau_hold
        if plan.torque_limits == "off":
            return
        np.abs(tau, out=self.abs_tau)
        np.greater(self.abs_tau, plan.tau_lim, out=self.over)
        if k >= 0:
            self.saturated += self.over
        if plan.torque_limits == "clip":
            np.clip(tau, -plan.tau_lim, plan.tau_lim, out=tau)
            self.clipped = bool(self.over.any())

    def log(self, k: int, step_ns: int, active: int) -> None:
        """Store logged sample ``k``: state, held torque, step time, plant state, signals."""
        self.log_q[k], self.log_qd[k], self.log_tau[k] = self.q, self.v, self.tau_hold
        self.log_step_ns[k] = step_ns
        self.log_plant[k] = active
        for name, val in self.plan.controller.signals.items():
            buf = self.log_sig.get(name)
            if buf is None:
                buf = self.log_sig[name] = np.full((self.plan.n_log, *np.shape(val)), np.nan)
            buf[k] = val

    def run(self, backend_reason: str | None) -> SimResult:
        """Every sample from the pre-roll's first to the last logged one; the run's result."""
        plan, controller, meas, refs = self.plan, self.plan.controller, self.meas, self.refs
        ref_q, ref_qd, ref_qdd, ref_r = plan.refs
        message, k_end, active, perf = "", plan.n_log, 0, time.perf_counter_ns
        wall0 = time.perf_counter()
        self.measure()
        controller.reset(float(plan.times[0]), meas, plan.T)
        # Overflow to inf/NaN is detected by _first_bad; silence NumPy's warnings once, not per step.
        with np.errstate(over="ignore", invalid="ignore"):
            for idx, k in enumerate(plan.k_all.tolist()):
                t = float(plan.times[idx])
                while active < len(plan.switch_k) and k >= plan.switch_k[active]:
                    active += 1
                self.measure()
                meas.torque_clipped = self.clipped  # over the interval that ends now
                refs.q, refs.qd, refs.qdd, refs.r = ref_q[idx], ref_qd[idx], ref_qdd[idx], ref_r[idx]
                c0 = perf()
                tau = controller.step(t, meas, refs)
                c1 = perf()
                self.tau_hold[:] = tau
                self.limit(k)
                bad = _first_bad(t, controller, self.tau_hold, self.q, self.v, plan.max_speed_rad_s)
                if k >= 0:
                    self.log(k, c1 - c0, active)
                if bad is not None:
                    message, k_end = str(bad), max(k + 1, 0)
                    break
                if k < plan.n_log - 1:
                    for _ in range(plan.sub):
                        self.plants[active].rk4(self.q, self.v, self.tau_hold, plan.h)
        return plan.result(
            k_end=k_end,
            logs=(self.log_q, self.log_qd, self.log_tau, self.log_step_ns, self.log_plant),
            signals={name: buf[:k_end] for name, buf in self.log_sig.items()},
            saturated=self.saturated,
            status="diverged" if message else "ok",
            message=message,
            wall_time_s=time.perf_counter() - wall0,
            backend="python",
            backend_reason=backend_reason,
        )


@dataclass
class LoopPlan:
    """The set-up both loops (Python and native) share, checked before the first sample.

    Attributes
    ----------
    T, sub, h : float, int, float
        Sample period, plant steps per sample, plant step (:mod:`adaptarm.sim.timing`).
    n_pre, n_log : int
        Pre-roll and logged samples; ``k_all = -n_pre .. n_log - 1`` at ``times = k T``.
    refs : tuple of ndarray
        The reference (q, qd, qdd, r) at every instant, pre-roll included.
    q0, qd0 : ndarray
        The initial state.
    robots : list of Robot
        The plant in each payload state, entered at samples ``switch_k``.
    theta_states : list or None
        The true parameters of each state (estimating controllers).
    """

    plant: Robot
    controller: Controller
    evs: list
    T: float
    sub: int
    h: float
    n_pre: int
    n_log: int
    k_all: np.ndarray
    times: np.ndarray
    refs: tuple
    q0: np.ndarray
    qd0: np.ndarray
    robots: list
    switch_k: list
    theta_states: list | None
    meas_model: MeasurementModel
    rng: np.random.Generator
    torque_limits: str
    tau_lim: np.ndarray
    max_speed_rad_s: float
    duration_s: float
    scenario: str
    tracking_tolerance_rad: float = DEFAULT_TRACKING_TOLERANCE_RAD
    settling_window_s: float = DEFAULT_SETTLING_WINDOW_S

    def result(
        self, *, k_end, logs, signals, saturated, status, message, wall_time_s, backend, backend_reason
    ) -> SimResult:
        """The run's :class:`SimResult` from the loop's logs (:func:`build_result`)."""
        check_limits = self.torque_limits != "off"
        meta = {
            "scenario": self.scenario,
            "sample_period_s": self.T,
            "plant_step_s": self.h,
            "duration_s": float(self.duration_s),
            "pre_roll_s": self.n_pre * self.T,
            "measurement": self.meas_model.mode,
            "torque_limits": self.torque_limits,
            "torque_limits_Nm": self.tau_lim.tolist(),
            "saturated_samples": saturated.tolist() if check_limits else None,
            "torque_limit_exceeded": bool(saturated.any()) if check_limits else None,
            "payload_events": [(e.t_s, None if e.payload is None else e.payload.mass_kg) for e in self.evs],
            "backend": backend,
            "backend_reason": backend_reason,
            "tracking_tolerance_deg": math.degrees(self.tracking_tolerance_rad),
            "settling_window_s": self.settling_window_s,
        }
        return build_result(
            self.plant,
            self.controller,
            times=self.times,
            n_pre=self.n_pre,
            k_end=k_end,
            refs=self.refs,
            logs=logs,
            signals=signals,
            theta_states=self.theta_states,
            meta=meta,
            status=status,
            message=message,
            wall_time_s=wall_time_s,
        )


def plan_loop(
    plant: Robot,
    controller: Controller,
    reference: Reference,
    *,
    duration_s: float,
    sample_period_s: float,
    plant_step_s: float | None = None,
    measurement: MeasurementModel | None = None,
    q0_rad=None,
    qd0_rad_s=None,
    torque_limits: str = "flag",
    events: Sequence[PayloadEvent] = (),
    rng: np.random.Generator | None = None,
    pre_roll_s: float = 0.0,
    max_speed_rad_s: float = 1e3,
    scenario: str = "",
    tracking_tolerance_rad: float = DEFAULT_TRACKING_TOLERANCE_RAD,
    settling_window_s: float = DEFAULT_SETTLING_WINDOW_S,
) -> LoopPlan:
    """Check the timing, sample the reference, fix the initial state and the payload states.

    Parameters
    ----------
    plant, controller, reference : Robot, Controller, Reference
        The true arm with its initial payload, the controller, the joint reference.
    duration_s, sample_period_s, plant_step_s : float
        Logged duration (samples at ``t = 0, T, ..., duration_s``), period ``T``, RK4 step (divides ``T``).
    measurement, rng, q0_rad, qd0_rad_s : optional
        What the controller sees (default: q and qd, noise-free), the noise source (default
        ``default_rng(0)``), the initial state (default: at rest on the reference at ``t = 0-``).
    torque_limits : {"flag", "clip", "off"}
        Beyond ``plant.torque_limits_Nm``: clip, apply and count (``meta["saturated_samples"]``), or neither.
    events, pre_roll_s, max_speed_rad_s, scenario
        Payload changes (at the first sample at or after their time); the unlogged run before
        ``t = 0`` (Kim & Shin's ``Delta K(0)``); the speed that is divergence; the name for ``meta``.
    tracking_tolerance_rad, settling_window_s : float
        The ``tracking_failed`` tolerance and settling window (:mod:`adaptarm.sim.verdict`).
    """
    evs = sorted(events, key=lambda e: e.t_s)
    timing = plan_timing(
        duration_s=duration_s,
        sample_period_s=sample_period_s,
        plant_step_s=plant_step_s,
        pre_roll_s=pre_roll_s,
        n_joints=plant.n,
        event_times_s=[("payload event", e.t_s) for e in evs],
    )
    T, h = timing.sample_period_s, timing.plant_step_s
    k_all, times, refs = _sampled_reference(plant, reference, timing, max_speed_rad_s)
    q0, qd0 = _initial_state(plant, reference, times[0], q0_rad, qd0_rad_s)
    robots = [plant] + [plant.with_payload(e.payload) for e in evs]
    pmap = getattr(controller, "parameter_map", None)
    return LoopPlan(
        plant=plant,
        controller=controller,
        evs=evs,
        T=T,
        sub=timing.steps_per_sample,
        h=h,
        n_pre=timing.n_pre,
        n_log=timing.n_log,
        k_all=k_all,
        times=times,
        refs=refs,
        q0=q0,
        qd0=qd0,
        robots=robots,
        switch_k=[int(np.ceil(e.t_s / T - 1e-9)) for e in evs],
        theta_states=[pmap.theta_of(r.payload) for r in robots] if pmap is not None else None,
        meas_model=measurement or MeasurementModel(),
        rng=rng if rng is not None else np.random.default_rng(0),
        torque_limits=torque_limits,
        tau_lim=np.asarray(plant.torque_limits_Nm, dtype=float),
        max_speed_rad_s=float(max_speed_rad_s),
        duration_s=float(duration_s),
        scenario=scenario,
        tracking_tolerance_rad=_positive("simulation.tracking_tolerance_deg", tracking_tolerance_rad),
        settling_window_s=_positive("simulation.settling_window_s", settling_window_s, zero=True),
    )


def _sampled_reference(plant: Robot, reference: Reference, timing, max_speed_rad_s: float):
    """Sample indices, instants and the checked reference (q, qd, qdd, r) at every instant."""
    if reference.n != plant.n:
        raise ConfigError("reference", f"has {reference.n} joints, the robot {plant.n}")
    if plant.friction:
        check_friction_step(plant, timing.plant_step_s)
    k_all, times = memoized(  # in a sweep worker, one read-only pair per timing
        "sample_instants",
        (),
        (timing.n_pre, timing.n_log, timing.sample_period_s),
        lambda: _instants(timing.n_pre, timing.n_log, timing.sample_period_s, memo.active() is not None),
    )
    with np.errstate(all="ignore"):  # a bad reference is refused just below, with its keys named
        refs = sample_reference(reference, times)  # a sweep worker's memo (adaptarm.sim.samples)
    limits = plant.position_limits_rad
    if not all(map(unchanging, refs[:3])):
        _check_reference(times, *refs[:3], max_speed_rad_s, limits)
    else:  # a sweep worker's read-only samples: checked once per speed bound and limits
        memoized(
            "reference_checked",
            refs[:3],
            (float(max_speed_rad_s), limits.tobytes()),
            lambda: _check_reference(times, *refs[:3], max_speed_rad_s, limits) or True,
        )
    return k_all, times, refs


def _instants(n_pre: int, n_log: int, sample_period_s: float, shared: bool):
    """Sample indices ``-n_pre .. n_log - 1`` and instants ``k T``; read-only when ``shared``."""
    k_all = np.arange(-n_pre, n_log)
    times = k_all * sample_period_s
    if shared:
        k_all.setflags(write=False)
        times.setflags(write=False)
    return k_all, times


def _initial_state(plant: Robot, reference: Reference, t0: float, q0_rad, qd0_rad_s):
    """The checked initial state; by default at rest where the reference is just before ``t0``."""
    if q0_rad is None:
        q0_rad = sample_reference(reference, np.array([t0 - 1e-9]))[0][0]
    q0 = plant.check_configuration("simulation.q0_deg", q0_rad).copy()
    qd0 = np.zeros(plant.n) if qd0_rad_s is None else np.array(qd0_rad_s, dtype=float)
    if qd0.shape != (plant.n,):
        raise ConfigError("simulation.qd0_deg_s", f"expected {plant.n} values")
    return q0, qd0


def _positive(key: str, value: float, zero: bool = False) -> float:
    """``value`` as a float, refused unless finite and positive (or zero, if allowed)."""
    x = float(value)
    if not math.isfinite(x) or x < 0 or (x == 0 and not zero):
        raise ConfigError(
            key, f"must be a finite {'non-negative' if zero else 'positive'} number, got {value!r}"
        )
    return x


def build_result(
    plant: Robot,
    controller: Controller,
    *,
    times: np.ndarray,
    n_pre: int,
    k_end: int,
    refs: tuple,
    logs: tuple,
    signals: dict[str, np.ndarray],
    theta_states,
    meta: dict,
    status: str,
    message: str,
    wall_time_s: float,
) -> SimResult:
    """The :class:`SimResult` of a loop (Python or native) from its logged arrays.

    ``refs`` = (q, qd, qdd, r) over every instant including the pre-roll; ``logs`` = (q, qd,
    tau, step_ns, plant index) over the logged instants; the first ``k_end`` logged rows are kept.
    ``status`` is the loop's (``"ok"`` or ``"diverged"`` with ``message``); the result's status
    and flags are judged over the whole run by :func:`adaptarm.sim.verdict.judge`, with the
    tolerance and window in ``meta``.
    """
    ref_q, ref_qd, ref_qdd, ref_r = refs
    log_q, log_qd, log_tau, log_step_ns, log_plant = logs
    sl = slice(0, k_end)
    pmap = getattr(controller, "parameter_map", None)
    if theta_states is not None:
        # one fancy index, not a list of k_end rows: the same values, 1-2 ms less per 5 s run
        signals["theta_true"] = np.asarray(theta_states, dtype=float)[
            np.asarray(log_plant[sl], dtype=np.intp)
        ]
    li = n_pre  # index of t = 0 in the reference arrays
    t, q_ref = times[li : li + k_end], ref_q[li : li + k_end]
    mass_index = pmap.names.index("m_kg") if pmap is not None and "m_kg" in pmap.names else None
    tolerance_rad = math.radians(meta.get("tracking_tolerance_deg", DEFAULT_TRACKING_TOLERANCE_DEG))
    window_s = meta.get("settling_window_s", DEFAULT_SETTLING_WINDOW_S)
    event_times_s = [e[0] for e in meta.get("payload_events", ())]
    verdict = judge(
        t_s=t,
        error_rad=q_ref - log_q[sl],
        q_ref=q_ref,
        qd_ref=ref_qd[li : li + k_end],
        diverged=message if status == "diverged" else None,
        saturated_samples=meta.get("saturated_samples"),
        torque_limits=meta.get("torque_limits", "off"),
        event_times_s=event_times_s,
        theta_hat=signals.get("theta_hat"),
        theta_true=signals.get("theta_true"),
        mass_index=mass_index,
        tracking_tolerance_rad=tolerance_rad,
        settling_window_s=window_s,
        judged=_settling_mask(times, refs, li, k_end, event_times_s, window_s, tolerance_rad),
    )
    return SimResult(
        t=times[li : li + k_end],
        q=log_q[sl],
        qd=log_qd[sl],
        q_ref=ref_q[li : li + k_end],
        qd_ref=ref_qd[li : li + k_end],
        qdd_ref=ref_qdd[li : li + k_end],
        r=ref_r[li : li + k_end],
        tau=log_tau[sl],
        signals=signals,
        step_time_ns=log_step_ns[sl],
        robot=plant,
        controller_name=controller.name,
        parameter_names=tuple(pmap.names) if pmap is not None else (),
        meta={"robot": plant.name, "controller": controller.name, **meta},
        status=verdict.status,
        flags=verdict.flags,
        reasons=dict(verdict.reasons),
        message=verdict.message,
        wall_time_s=wall_time_s,
    )


def _settling_mask(times, refs, li: int, k_end: int, event_times_s, window_s: float, jump_rad: float):
    """In a sweep worker, the verdict's settling mask (:func:`adaptarm.sim.verdict.settling_mask`)
    of the logged part of a memoized reference at memoized instants, once per reference, instants,
    events, window and tolerance (read-only); ``None`` elsewhere (the verdict computes it)."""
    shared = (times, refs[0], refs[1])
    if memo.active() is None or k_end == 0 or not all(map(unchanging, shared)):
        return None  # only the memo's read-only arrays are known not to change

    def make():
        sl = slice(li, li + k_end)
        mask = settling_mask(times[sl], refs[0][sl], event_times_s, window_s, jump_rad, refs[1][sl])
        mask.setflags(write=False)
        return mask

    return memo.memoized("settling_mask", shared, (li, k_end, tuple(event_times_s), window_s, jump_rad), make)


MAX_REFERENCE_ACCELERATION_RAD_S2 = 1e6


def _check_reference(times, ref_q, ref_qd, ref_qdd, max_speed_rad_s: float, limits_rad) -> None:
    """Refuse a reference that is non-finite, asks for absurd motion or leaves the joint limits.

    Checked once, on every sample, before the loop runs. Such a reference is a mistake in its
    keys (a move time of 1e-300 s, an amplitude of 1e200 deg); running it would end in a
    divergence wrongly blamed on the controller.
    """
    for name, arr, bound, unit in (
        ("a position", ref_q, math.inf, "rad"),
        ("a velocity", ref_qd, max_speed_rad_s, "rad/s"),
        ("an acceleration", ref_qdd, MAX_REFERENCE_ACCELERATION_RAD_S2, "rad/s^2"),
    ):
        bad = ~np.isfinite(arr) | (np.abs(arr) > bound)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            raise ConfigError(
                "reference",
                f"asks for {name} of {arr[k, j]:.3g} {unit} on joint {j + 1} at t = {times[k]:.4g} s "
                f"(at most {bound:g} {unit}): check its timing and amplitude keys",
            )
    lo, hi = limits_rad[:, 0], limits_rad[:, 1]
    outside = (ref_q < lo - 1e-9) | (ref_q > hi + 1e-9)
    if outside.any():
        k, j = np.argwhere(outside)[0]
        raise ConfigError(
            "reference",
            f"leaves the joint limits: joint {j + 1} at {np.degrees(ref_q[k, j]):.2f} deg "
            f"at t = {times[k]:.3f} s (limits {np.degrees(lo[j]):.1f}, {np.degrees(hi[j]):.1f} deg)",
        )


def _first_bad(t, controller, tau, q, v, max_speed) -> DivergenceError | None:
    """The first non-finite or absurd signal, or None. Cheap: one reduction per signal."""
    name = controller.name
    if not math.isfinite(tau.dot(tau)):
        return DivergenceError(t, "tau", name)
    if not math.isfinite(q.dot(q)):
        return DivergenceError(t, "q", name)
    vv = v.dot(v)
    if not math.isfinite(vv) or vv > max_speed * max_speed:
        return DivergenceError(t, "qd", name, f"|qd| > {max_speed:g} rad/s")
    for sname, val in controller.signals.items():
        x = float(np.vdot(val, val))
        if not math.isfinite(x) or x > ABSURD_SIGNAL_SQ:
            return DivergenceError(t, sname, name, "non-finite or larger than 1e12")
    return None
