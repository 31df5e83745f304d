"""The status of a run, judged over the whole run: one ``status`` and every ``flag`` that applies.

Each flag is a test on the logged trajectory (``docs/concepts.md``, "Run status"):

``diverged``
    The loop stopped at a non-finite or absurd signal (:func:`adaptarm.sim.loop.simulate`).
``estimate_diverged``
    The mass estimate moved away from the truth: on some sample of a segment of constant true
    payload its error exceeds the error it entered the segment with plus the load scale
    ``s = max(|m_true|, 1 kg)``, or it is non-finite, or it is a negative mass beyond ``-s``.
``tracking_failed``
    The joint error exceeds ``tracking_tolerance`` on some sample outside the settling windows
    (``settling_window_s`` after ``t = 0``, after each payload event and after each reference
    jump larger than the tolerance).
``estimate_stalled``
    The estimate was held (bit-for-bit unchanged from the previous sample) while the tracking
    error was beyond the tolerance, on more than half of the logged samples.
``torque_limited``
    The controller asked for more torque than the robot has on some logged sample.
``estimate_unsettled``
    The run ended with the mass estimate outside ``2 % * s`` of the truth (neither diverged
    nor stalled: typically still converging, after a late payload event or slow gains).

``estimate_diverged`` (except its negative-mass test) and ``estimate_unsettled`` need the true
payload: they are simulator-only verdicts. The status is the most severe flag, in the order of
:data:`STATUSES`; only :data:`FAILURES` exit non-zero (:data:`EXIT_CODES`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adaptarm.base.arrays import as_rows
from adaptarm.sim.metrics import any_per_row

__all__ = [
    "DEFAULT_SETTLING_WINDOW_S",
    "DEFAULT_TRACKING_TOLERANCE_DEG",
    "ESTIMATE_SCALE_FLOOR_KG",
    "ESTIMATE_SETTLED_REL",
    "EXIT_CODES",
    "exit_code",
    "FAILURES",
    "is_failure",
    "judge",
    "judge_estimate",
    "judge_stall",
    "judge_tracking",
    "settling_mask",
    "STALL_FRACTION",
    "STATUSES",
    "Verdict",
]

STATUSES = (
    "diverged",
    "estimate_diverged",
    "tracking_failed",
    "estimate_stalled",
    "torque_limited",
    "estimate_unsettled",
    "ok",
)  # most severe first
FAILURES = frozenset({"diverged", "estimate_diverged", "tracking_failed", "estimate_stalled"})
EXIT_CODES = {s: (1 if s in FAILURES else 0) for s in STATUSES}

DEFAULT_TRACKING_TOLERANCE_DEG = 20.0  # a gross failure of the task, not a performance target
DEFAULT_SETTLING_WINDOW_S = 0.5  # transients allowed after t = 0, payload events and reference jumps
ESTIMATE_SCALE_FLOOR_KG = 1.0  # the load scale s = max(|m_true|, 1 kg)
ESTIMATE_SETTLED_REL = 0.02  # settled: within 2 % of s at the end
STALL_FRACTION = 0.5  # stalled: held with a large error on more than half of the samples


@dataclass(frozen=True)
class Verdict:
    """A run's status (the most severe flag, or ``"ok"``), its flags and one reason per flag."""

    flags: tuple[str, ...] = ()
    reasons: dict[str, str] = field(default_factory=dict)

    @property
    def status(self) -> str:
        """The most severe flag, or ``"ok"``."""
        return next((s for s in STATUSES if s in self.flags), "ok")

    @property
    def message(self) -> str:
        """Every flag's reason, most severe first, joined by ``"; "``."""
        return "; ".join(self.reasons[f] for f in self.flags if self.reasons.get(f))


def is_failure(status: str) -> bool:
    """Whether a status is a real failure: one of :data:`FAILURES`, or ``"failed"`` (a sweep run that raised)."""
    return status in FAILURES or status == "failed"


def exit_code(status: str) -> int:
    """The CLI exit code of a run with this status (0 for ``ok``, ``torque_limited``, ``estimate_unsettled``)."""
    return EXIT_CODES.get(status, 1)


def settling_mask(t_s, q_ref, restarts_s, window_s: float, jump_rad: float, qd_ref=None) -> np.ndarray:
    """Samples outside every settling window (``True`` where the tracking error is judged).

    A window of ``window_s`` opens at ``t[0]``, at every time in ``restarts_s`` (payload events)
    and at every sample where the reference jumps: some joint moves by more than ``jump_rad``
    beyond what its velocity ``qd_ref`` explains (trapezoidal rule; ``qd_ref = None``: zero).
    """
    t_s = np.asarray(t_s, float)
    starts = [float(t_s[0])] if len(t_s) else []
    starts += [float(x) for x in restarts_s]
    if len(t_s) > 1:
        jumps = _jumps(
            t_s, np.asarray(q_ref, float), None if qd_ref is None else np.asarray(qd_ref, float), jump_rad
        )
        starts += t_s[1:][jumps].tolist()
    judged = np.ones(len(t_s), dtype=bool)
    for s in starts:
        judged &= ~((t_s >= s - 1e-12) & (t_s < s + window_s - 1e-12))
    return judged


_CHUNK = 8192  # rows per block of _jumps: its temporaries stay small for a run of any length


def _jumps(t_s: np.ndarray, q_ref: np.ndarray, qd: np.ndarray | None, jump_rad: float) -> np.ndarray:
    """Per sample after the first: whether some joint's reference jumps (:func:`settling_mask`).

    ``|q[k+1] - q[k] - (t[k+1] - t[k]) / 2 (qd[k+1] + qd[k])| > jump_rad`` on some joint, the
    same operations as ``np.diff`` over the whole run, computed in blocks of rows so that the
    temporaries of a long run are a few blocks, not a few copies of the reference.
    """
    m = len(t_s) - 1
    out = np.empty(m, dtype=bool)
    for a in range(0, m, _CHUNK):
        b = min(a + _CHUNK, m)
        step = q_ref[a + 1 : b + 1] - q_ref[a:b]
        if qd is not None:
            half = qd[a + 1 : b + 1] + qd[a:b]
            half *= (0.5 * (t_s[a + 1 : b + 1] - t_s[a:b]))[:, None]
            step -= half
        np.abs(step, out=step)
        out[a:b] = any_per_row(step > jump_rad)
    return out


def _worst_judged(error: np.ndarray, judged: np.ndarray, tolerance: float) -> tuple[float, int, int] | None:
    """The largest judged ``|error|`` and its (sample, joint), or ``None`` when none is beyond ``tolerance``.

    The result of ``np.argmax`` over the whole masked magnitude (the first maximum; a NaN
    counts as the maximum, the first one wins), computed in blocks of :data:`_CHUNK` rows.
    """
    err = as_rows(error)
    over, best = False, None
    for a in range(0, len(err), _CHUNK):
        w = np.abs(err[a : a + _CHUNK])
        np.copyto(w, 0.0, where=~judged[a : a + _CHUNK, None])  # w[~judged] = 0, without the fancy index
        over = over or bool(np.any(w > tolerance))
        i = int(np.argmax(w))
        v = float(w.flat[i])
        if best is None or (not np.isnan(best[0]) and (np.isnan(v) or v > best[0])):
            best = (v, a + i // w.shape[1], i % w.shape[1])
    return best if over else None


def judge_tracking(
    t_s, error_rad, q_ref, restarts_s, tolerance_rad: float, window_s: float, qd_ref=None, judged=None
) -> str | None:
    """Why the run is ``tracking_failed``, or ``None`` (:func:`settling_mask`; ``judged``: that mask
    of these arguments, already computed)."""
    if len(t_s) == 0:
        return None
    if judged is None:
        judged = settling_mask(t_s, q_ref, restarts_s, window_s, tolerance_rad, qd_ref)
    found = _worst_judged(np.asarray(error_rad, float), judged, tolerance_rad)
    if found is None:
        return None
    value, k, j = found
    return (
        f"tracking_failed: joint {j + 1} is {np.degrees(value):.4g} deg off the reference at "
        f"t = {t_s[k]:.4g} s (tolerance {np.degrees(tolerance_rad):.4g} deg after a "
        f"{window_s:g} s settling window)"
    )


def _segments(m_true: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of constant true mass."""
    cuts = np.flatnonzero(np.diff(m_true) != 0) + 1
    edges = [0, *cuts.tolist(), len(m_true)]
    return list(zip(edges[:-1], edges[1:], strict=True))


def judge_estimate(t_s, m_hat, m_true) -> tuple[str, str] | None:
    """``("estimate_diverged" | "estimate_unsettled", reason)`` for a mass estimate, or ``None``.

    Per segment of constant true mass ``m`` with load scale ``s = max(|m|, 1 kg)`` and entry
    error ``e0``, the estimate diverged if on some sample it is non-finite, or
    ``|m_hat - m| > e0 + s`` (it moved away from the truth by more than the load itself), or
    ``m_hat < -s`` (a negative mass no noise explains). It is unsettled if it ends outside
    ``2 % * s`` of the final truth.
    """
    m_hat, m_true = np.asarray(m_hat, float), np.asarray(m_true, float)
    segments = _segments(m_true)
    for a, b in segments:
        m, h = float(m_true[a]), m_hat[a:b]
        s = max(abs(m), ESTIMATE_SCALE_FLOOR_KG)
        bad = ~np.isfinite(h)
        if bad.any():
            k = a + int(np.argmax(bad))
            return (
                "estimate_diverged",
                f"estimate_diverged: the mass estimate is {m_hat[k]} at t = {t_s[k]:.4g} s",
            )
        e = np.abs(h - m)
        e0 = float(e[0]) if a == 0 else float(abs(m_hat[a - 1] - m))
        away = (e > e0 + s) | (h < -s)
        if away.any():
            k = a + int(np.argmax(away))
            return "estimate_diverged", (
                f"estimate_diverged: the mass estimate reached {m_hat[k]:.4g} kg at t = {t_s[k]:.4g} s "
                f"against {m:.4g} kg true (error {abs(m_hat[k] - m):.4g} kg; it entered at {e0:.4g} kg, "
                f"the load scale is {s:.4g} kg)"
            )
    m, s = float(m_true[-1]), max(abs(float(m_true[-1])), ESTIMATE_SCALE_FLOOR_KG)
    off = abs(float(m_hat[-1]) - m)
    if off > ESTIMATE_SETTLED_REL * s:
        a = segments[-1][0]
        e_in = abs(float(m_hat[a - 1] if a else m_hat[0]) - m)
        trend = "falling" if off < e_in else "not falling"
        return "estimate_unsettled", (
            f"estimate_unsettled: the mass estimate ended at {m_hat[-1]:.4g} kg against {m:.4g} kg true "
            f"(off by {off:.4g} kg, band {ESTIMATE_SETTLED_REL * s:.4g} kg; the error is {trend} from "
            f"{e_in:.4g} kg at t = {t_s[a]:.4g} s)"
        )
    return None


def judge_stall(theta_hat, error_rad, tolerance_rad: float) -> str | None:
    """Why the run is ``estimate_stalled``, or ``None``.

    Stalled: on more than :data:`STALL_FRACTION` of the logged samples the estimate was held
    (equal to the previous sample's) while some joint's error was beyond the tolerance.
    """
    th = as_rows(np.asarray(theta_hat, float))
    if len(th) < 2:
        return None
    held = np.zeros(len(th), dtype=bool)
    held[1:] = ~any_per_row(th[1:] != th[:-1])
    large = any_per_row(np.abs(error_rad) > tolerance_rad)
    n_stall = int(np.count_nonzero(held & large))
    if n_stall <= STALL_FRACTION * len(th):
        return None
    return (
        f"estimate_stalled: the estimate was held while the error was beyond "
        f"{np.degrees(tolerance_rad):.4g} deg on {n_stall} of {len(th)} samples"
    )


def judge(
    *,
    t_s: np.ndarray,
    error_rad: np.ndarray,
    q_ref: np.ndarray,
    diverged: str | None,
    qd_ref: np.ndarray | None = None,
    saturated_samples,
    torque_limits: str,
    event_times_s=(),
    theta_hat: np.ndarray | None = None,
    theta_true: np.ndarray | None = None,
    mass_index: int | None = None,
    tracking_tolerance_rad: float = np.radians(DEFAULT_TRACKING_TOLERANCE_DEG),
    settling_window_s: float = DEFAULT_SETTLING_WINDOW_S,
    judged: np.ndarray | None = None,
) -> Verdict:
    """Every flag of a run (the module docstring defines each).

    ``diverged`` is the loop's divergence message (or ``None``); ``mass_index`` is the column of
    the mass in ``theta_hat`` (``None``: no mass is estimated, no estimate verdict); ``judged``
    is the :func:`settling_mask` of these arguments when the caller has it (a sweep worker's).
    """
    reasons: dict[str, str] = {}
    if diverged:
        reasons["diverged"] = diverged
    finished = not diverged and len(t_s) > 0
    if finished and theta_hat is not None and mass_index is not None and theta_true is not None:
        est = judge_estimate(t_s, theta_hat[:, mass_index], theta_true[:, mass_index])
        if est is not None:
            reasons[est[0]] = est[1]
    if finished:
        why = judge_tracking(
            t_s, error_rad, q_ref, event_times_s, tracking_tolerance_rad, settling_window_s, qd_ref, judged
        )
        if why:
            reasons["tracking_failed"] = why
        if theta_hat is not None:
            why = judge_stall(theta_hat, error_rad, tracking_tolerance_rad)
            if why:
                reasons["estimate_stalled"] = why
                reasons.pop("estimate_unsettled", None)
    if torque_limits != "off" and saturated_samples is not None and any(saturated_samples):
        verb = "clipped" if torque_limits == "clip" else "over the limit, applied unclipped"
        counts = ", ".join(str(int(c)) for c in saturated_samples)
        reasons["torque_limited"] = f"torque_limited: torque {verb} on {counts} samples per joint"
    flags = tuple(s for s in STATUSES if s in reasons)
    return Verdict(flags, reasons)
