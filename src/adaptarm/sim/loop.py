"""Sampled-data simulation: a continuous-time plant under a discrete-time controller.

The plant is integrated by fixed-step RK4 on Pinocchio's forward dynamics (ABA). The
controller runs once per sample period on the (noisy, quantised) measurement; its torque is
held constant in between (zero-order hold). The plant step must divide the sample period.
Payload events change the plant at sample instants; the controller is not told.

The plant integrator lives in :mod:`adaptarm.sim.plant` and what the controller sees in
:mod:`adaptarm.sim.measurement`; this module is the loop that ties them together.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from adaptarm.base.errors import ConfigError, DivergenceError
from adaptarm.control.controllers.base import Controller, Measurement, ReferenceSample
from adaptarm.model.robots import Robot
from adaptarm.model.trajectories import Reference
from adaptarm.sim.arguments import check_simulate_arguments
from adaptarm.sim.measurement import MeasurementModel, PayloadEvent
from adaptarm.sim.plant import Plant, check_friction_step
from adaptarm.sim.results import SimResult
from adaptarm.sim.timing import plan as plan_timing

__all__ = [
    "ABSURD_SIGNAL_SQ",
    "build_result",
    "estimate_runaway",
    "ESTIMATE_RUNAWAY_FLOOR_KG",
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
    backend: str = "python",
    export_dir=None,
) -> SimResult:
    """Simulate ``plant`` under ``controller`` tracking ``reference``.

    Parameters
    ----------
    plant : Robot
        The true arm, with its initial payload.
    controller : Controller
        Reset at the first sample, stepped every ``sample_period_s``.
    reference : Reference
        Joint reference; sampled at every control instant.
    duration_s : float
        Logged duration; samples at ``t = 0, T, ..., duration_s``.
    sample_period_s : float
        Controller period ``T``.
    plant_step_s : float, optional
        RK4 step; must divide ``T`` (default ``T``).
    measurement : MeasurementModel, optional
        Default: positions and velocities, noise-free.
    q0_rad, qd0_rad_s : array_like (n,), optional
        Initial state (default: at rest where the reference is just before the first instant,
        so a step at ``t = 0`` is a real step).
    torque_limits : {"flag", "clip", "off"}
        What to do with a commanded torque beyond ``plant.torque_limits_Nm``: ``"clip"``
        saturates the applied torque at the limit; ``"flag"`` applies it unclipped and counts
        the sample; ``"off"`` neither clips nor counts. Counts cover the logged samples
        (``t >= 0``), per joint, in ``meta["saturated_samples"]``.
    events : sequence of PayloadEvent
        Payload changes, applied at the first sample at or after their time.
    rng : numpy.random.Generator, optional
        Source of measurement noise (default ``default_rng(0)``).
    pre_roll_s : float
        Run the loop for this long before ``t = 0`` on the reference's value there (not
        logged). Lets adaptive gains reach equilibrium (Kim & Shin's ``Delta K(0)``).
    max_speed_rad_s : float
        A joint faster than this counts as divergence.
    backend : {"python", "native", "auto"}
        ``"native"`` runs the loop on the C++ core (:mod:`adaptarm.sim.native`; an error when the
        plant or controller has no native twin); ``"auto"`` does so when they all have one and
        runs python otherwise, with the reason in ``meta["backend_reason"]``.
    export_dir : path, optional
        Native loop only: also write every input of the loop there
        (:func:`adaptarm.sim.native.write_case`), for C++ programs that run it without Python.

    Returns
    -------
    SimResult
        ``status`` is ``"ok"``, ``"diverged"`` (the logs then stop at the offending sample) or
        ``"estimate_diverged"`` (:func:`estimate_runaway`).
    """
    if torque_limits not in TORQUE_LIMIT_MODES:
        raise ConfigError(
            "simulation.torque_limits",
            f"must be one of {', '.join(TORQUE_LIMIT_MODES)}, got {torque_limits!r}",
        )
    check_simulate_arguments(  # types and values, before any work (adaptarm.sim.arguments)
        plant, controller, reference, duration_s=duration_s, sample_period_s=sample_period_s,
        plant_step_s=plant_step_s, measurement=measurement, q0_rad=q0_rad, qd0_rad_s=qd0_rad_s,
        events=events, rng=rng, pre_roll_s=pre_roll_s, max_speed_rad_s=max_speed_rad_s,
    )  # fmt: skip
    if backend != "python":
        from adaptarm.sim import native

        if backend not in native.BACKENDS:
            raise ConfigError(
                "simulation.backend", f"must be one of {', '.join(native.BACKENDS)}, got {backend!r}"
            )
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
    )
    backend_reason = None if backend == "python" else native.supports(plan).reason
    if backend == "native" and backend_reason is not None:
        raise ConfigError("simulation.backend", f"native: {backend_reason}")
    if backend != "python" and backend_reason is None:
        return native.run_plan(plan, export_dir=export_dir)
    if export_dir is not None:
        why = f": {backend_reason}" if backend_reason else ""
        raise ConfigError("simulation.backend", f"export_dir needs the native loop{why}")
    return _run_python(plan, backend_reason)


def _run_python(plan: LoopPlan, backend_reason: str | None) -> SimResult:
    """The Python reference loop over a :class:`LoopPlan`."""
    controller, rng, meas_model = plan.controller, plan.rng, plan.meas_model
    n, T, sub, h = plan.plant.n, plan.T, plan.sub, plan.h
    n_log, k_all, times, switch_k = plan.n_log, plan.k_all, plan.times, plan.switch_k
    ref_q, ref_qd, ref_qdd, ref_r = plan.refs
    q, v = plan.q0.copy(), plan.qd0.copy()
    plants = [Plant(r) for r in plan.robots]
    torque_limits, max_speed_rad_s = plan.torque_limits, plan.max_speed_rad_s

    meas = Measurement(q=np.zeros(n), qd=np.zeros(n) if meas_model.has_velocity else None)
    refs = ReferenceSample(q=np.zeros(n), qd=np.zeros(n), qdd=np.zeros(n), r=np.zeros(n))
    tau_hold = np.zeros(n)
    tau_lim = plan.tau_lim
    check_limits = torque_limits != "off"
    clip_torque = torque_limits == "clip"
    neg_tau_lim = -tau_lim
    abs_tau = np.zeros(n)
    over = np.zeros(n, dtype=bool)
    saturated = np.zeros(n, dtype=np.int64)  # logged samples over a limit, per joint
    clipped = False  # whether the torque now held was clipped

    sig_q = meas_model.position_noise_std_rad
    sig_v = meas_model.velocity_noise_std_rad_s
    res = meas_model.position_resolution_rad

    def measure() -> None:
        meas.q[:] = q
        if sig_q > 0:
            meas.q += sig_q * rng.standard_normal(n)
        if res > 0:
            np.round(meas.q / res, out=meas.q)
            meas.q *= res
        if meas.qd is not None:
            meas.qd[:] = v
            if sig_v > 0:
                meas.qd += sig_v * rng.standard_normal(n)

    log_q = np.zeros((n_log, n))
    log_qd = np.zeros((n_log, n))
    log_tau = np.zeros((n_log, n))
    log_step_ns = np.zeros(n_log, dtype=np.int64)
    log_sig: dict[str, np.ndarray] = {}
    log_plant = np.zeros(n_log, dtype=np.int64)

    status, message = "ok", ""
    wall0 = time.perf_counter()
    measure()
    controller.reset(float(times[0]), meas, T)
    active = 0
    k_end = n_log
    perf = time.perf_counter_ns
    # Overflow to inf/NaN is detected by _first_bad; silence NumPy's warnings once, not per step.
    with np.errstate(over="ignore", invalid="ignore"):
        for idx in range(len(k_all)):
            k = int(k_all[idx])
            t = float(times[idx])
            while active < len(switch_k) and k >= switch_k[active]:
                active += 1
            p = plants[active]
            measure()
            meas.torque_clipped = clipped  # over the interval that ends now
            refs.q, refs.qd, refs.qdd, refs.r = ref_q[idx], ref_qd[idx], ref_qdd[idx], ref_r[idx]
            c0 = perf()
            tau = controller.step(t, meas, refs)
            c1 = perf()
            tau_hold[:] = tau
            if check_limits:
                np.abs(tau_hold, out=abs_tau)
                np.greater(abs_tau, tau_lim, out=over)
                if k >= 0:
                    saturated += over
                if clip_torque:
                    np.clip(tau_hold, neg_tau_lim, tau_lim, out=tau_hold)
                    clipped = bool(over.any())
            bad = _first_bad(t, controller, tau_hold, q, v, max_speed_rad_s)
            if k >= 0:
                log_q[k], log_qd[k], log_tau[k] = q, v, tau_hold
                log_step_ns[k] = c1 - c0
                log_plant[k] = active
                for name, val in controller.signals.items():
                    buf = log_sig.get(name)
                    if buf is None:
                        buf = log_sig[name] = np.full((n_log, *np.shape(val)), np.nan)
                    buf[k] = val
            if bad is not None:
                status, message = "diverged", str(bad)
                k_end = max(k + 1, 0)
                break
            if k < n_log - 1:
                for _ in range(sub):
                    p.rk4(q, v, tau_hold, h)
    wall = time.perf_counter() - wall0

    sl = slice(0, k_end)
    return plan.result(
        k_end=k_end,
        logs=(log_q, log_qd, log_tau, log_step_ns, log_plant),
        signals={name: buf[sl] for name, buf in log_sig.items()},
        saturated=saturated,
        status=status,
        message=message,
        wall_time_s=wall,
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
    plant_step_s: float | None,
    measurement: MeasurementModel | None,
    q0_rad,
    qd0_rad_s,
    torque_limits: str,
    events: Sequence[PayloadEvent],
    rng: np.random.Generator | None,
    pre_roll_s: float,
    max_speed_rad_s: float,
    scenario: str,
) -> LoopPlan:
    """Check the timing, sample the reference, fix the initial state and the payload states."""
    evs = sorted(events, key=lambda e: e.t_s)
    n = plant.n
    timing = plan_timing(
        duration_s=duration_s,
        sample_period_s=sample_period_s,
        plant_step_s=plant_step_s,
        pre_roll_s=pre_roll_s,
        n_joints=n,
        event_times_s=[("payload event", e.t_s) for e in evs],
    )
    T, h = timing.sample_period_s, timing.plant_step_s
    if reference.n != n:
        raise ConfigError("reference", f"has {reference.n} joints, the robot {n}")
    if plant.friction:
        check_friction_step(plant, h)
    k_all = np.arange(-timing.n_pre, timing.n_log)
    times = k_all * T
    with np.errstate(all="ignore"):  # a bad reference is refused just below, with its keys named
        refs = reference.sample_many(times)
    _check_reference(times, *refs[:3], max_speed_rad_s, plant.position_limits_rad)
    if q0_rad is None:  # at rest where the reference is just before the first instant
        q0_rad = reference.sample_many(np.array([times[0] - 1e-9]))[0][0]
    q0 = plant.check_configuration("simulation.q0_deg", q0_rad).copy()
    qd0 = np.zeros(n) if qd0_rad_s is None else np.array(qd0_rad_s, dtype=float)
    if qd0.shape != (n,):
        raise ConfigError("simulation.qd0_deg_s", f"expected {n} values")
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
    )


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
    """
    ref_q, ref_qd, ref_qdd, ref_r = refs
    log_q, log_qd, log_tau, log_step_ns, log_plant = logs
    sl = slice(0, k_end)
    pmap = getattr(controller, "parameter_map", None)
    if theta_states is not None:
        signals["theta_true"] = np.array([theta_states[i] for i in log_plant[sl]])
    li = n_pre  # index of t = 0 in the reference arrays
    if status == "ok" and pmap is not None and "theta_hat" in signals and k_end > 0:
        runaway = estimate_runaway(
            times[li : li + k_end], signals["theta_hat"], signals["theta_true"], pmap.names, meta
        )
        if runaway:
            status, message = "estimate_diverged", runaway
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
        status=status,
        message=message,
        wall_time_s=wall_time_s,
    )


ESTIMATE_RUNAWAY_FLOOR_KG = 1.0


def estimate_runaway(t_s, theta_hat, theta_true, names, meta: dict) -> str | None:
    """Why the mass estimate ran away, or ``None``: status ``"estimate_diverged"``.

    The estimate ran away when its final mass is off the true one by more than the true mass
    itself (or :data:`ESTIMATE_RUNAWAY_FLOOR_KG`, whichever is larger): at least twice the
    load, or a negative one. Slow convergence stays ``ok``; only such a gross error, which no
    tuning of a converging estimator produces, is flagged. It is typical of an estimator that
    learns while the torque is clipped (``estimator.freeze_while_clipped = false``).
    """
    if not names or names[0] != "m_kg" or not np.isfinite(theta_hat[-1, 0]):
        return None
    m_hat, m_true = float(theta_hat[-1, 0]), float(theta_true[-1, 0])
    bound = max(abs(m_true), ESTIMATE_RUNAWAY_FLOOR_KG)
    off = np.abs(theta_hat[:, 0] - theta_true[:, 0]) > bound
    if not off[-1]:
        return None
    since = float(t_s[len(off) - int(np.argmin(off[::-1]))]) if not off.all() else float(t_s[0])
    clipped = meta.get("torque_limits") == "clip" and meta.get("torque_limit_exceeded")
    why = (
        f"; the torque was clipped on {max(meta['saturated_samples'])} samples (worst joint)"
        if clipped
        else ""
    )
    return (
        f"estimate_diverged: the mass estimate ended at {m_hat:.4g} kg against {m_true:.4g} kg true, "
        f"off by more than {bound:.4g} kg since t = {since:.4g} s{why}"
    )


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
