"""Preprocessing of a real joint log, all through SciPy.

Steps, in order (each is recorded with its settings in ``estimate.json``):

1. **Repeated rows**: a row whose positions, velocities and torques equal the previous row's
   exactly is a stale sample and is dropped.
2. **Ordering**: time stamps must then increase strictly; otherwise a one-line error names the
   line.
3. **Uniform clock**: if the host stamps stay within ``clock_tolerance_s`` of a straight line
   through the sample index (jittery stamps of a uniformly sampled controller), the clock is
   that line and the data are already uniform (``clock = "index"``). Otherwise samples are
   missing: every gap must be below ``max_gap_s`` (else an error names the line) and the
   signals are resampled linearly on the stamps onto a uniform grid
   (``scipy.interpolate.make_interp_spline``, ``clock = "stamps"``).
4. **Window**: keep ``window_s = (A, B)`` (log time, seconds from the first stamp).
5. **Zero-phase differentiation**: by default the positions (or the measured velocities) go
   through a zero-phase Butterworth filter (``scipy.signal.sosfiltfilt``) and are then
   differentiated by central differences (``np.gradient``); optionally Savitzky-Golay
   (``scipy.signal.savgol_filter``, window from the cut-off by Schafer 2011, eq. 11). The
   cut-off is chosen from the data: five times the frequency below which 99.9 % of the
   position signal's power lies (Welch), within [``min_cutoff_hz``, fs / 20], or set by the
   user.
6. **Identical filtering**: the residual torque and every regressor column go through the
   same zero-phase Butterworth filter (``scipy.signal.sosfiltfilt``) at the same cut-off, so
   the linear relation between them is kept exactly (:class:`ZeroPhaseFilter`).
7. **Edge trimming and decimation**: ``3 fs / cutoff`` samples (Savitzky-Golay:
   the half window plus one) are dropped at both ends; the filtered signals are then kept every
   ``decimate`` samples (``fs / (10 cutoff)``), which loses nothing below the cut-off.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy import signal
from scipy.interpolate import make_interp_spline

from adaptarm.base.errors import ConfigError
from adaptarm.identification.logs import JointLog

__all__ = [
    "check_order",
    "CLOCKS",
    "cutoff_from_data",
    "DIFFERENTIATORS",
    "MIN_MOTION_RAD",
    "drop_repeats",
    "options_record",
    "prepare",
    "Prepared",
    "PreprocessOptions",
    "savgol_window_for",
    "uniform_clock",
    "ZeroPhaseFilter",
]

CLOCKS = ("auto", "index", "stamps")
MIN_MOTION_RAD = 1e-3  # a log whose joints all move less than this has no motion
DIFFERENTIATORS = ("butter", "savgol")


@dataclass(frozen=True)
class PreprocessOptions:
    """Settings of :func:`prepare` (``None`` means: chosen from the data).

    Parameters
    ----------
    sample_period_s : float, optional
        Nominal sample period (default: median stamp interval after dropping repeats).
    clock : {"auto", "index", "stamps"}
        How the uniform clock is rebuilt (see the module notes).
    clock_tolerance_s : float, optional
        Largest stamp deviation from the index clock accepted by ``"auto"``
        (default ``max(10 T, 0.01 s)``).
    max_gap_s : float, optional
        Largest gap between stamps that may be interpolated over (default ``max(25 T, 0.025 s)``).
    window_s : (float, float), optional
        Keep this time window, seconds from the first stamp.
    cutoff_hz : float, optional
        Cut-off of the differentiator and of the torque/regressor filter.
    savgol_window : int, optional
        Savitzky-Golay window in samples (odd); overrides the one derived from ``cutoff_hz``.
    savgol_polyorder : int
        Savitzky-Golay polynomial order.
    filter_order : int
        Butterworth order of the torque/regressor filter (applied forwards and backwards).
    min_cutoff_hz : float
        Lower bound of the data-driven cut-off.
    decimate : int, optional
        Keep every ``decimate``-th filtered sample (default ``fs / (10 cutoff)``).
    differentiator : {"butter", "savgol"}
        ``"butter"``: zero-phase Butterworth (``sosfiltfilt``) then central differences;
        ``"savgol"``: Savitzky-Golay derivatives (refused where SciPy's coefficients are
        numerically wrong, e.g. 941 samples at order 5).
    """

    sample_period_s: float | None = None
    clock: str = "auto"
    clock_tolerance_s: float | None = None
    max_gap_s: float | None = None
    window_s: tuple[float, float] | None = None
    cutoff_hz: float | None = None
    savgol_window: int | None = None
    savgol_polyorder: int = 5
    filter_order: int = 4
    min_cutoff_hz: float = 2.0
    decimate: int | None = None
    differentiator: str = "butter"

    def __post_init__(self):
        if self.differentiator not in DIFFERENTIATORS:
            raise ConfigError(
                "--differentiator",
                f"must be one of {', '.join(DIFFERENTIATORS)}, got {self.differentiator!r}",
            )
        if self.clock not in CLOCKS:
            raise ConfigError("--clock", f"must be one of {', '.join(CLOCKS)}, got {self.clock!r}")
        for key in ("sample_period_s", "clock_tolerance_s", "max_gap_s", "cutoff_hz"):
            v = getattr(self, key)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ConfigError(f"--{key.replace('_', '-')}", f"must be > 0, got {v}")
        if self.sample_period_s is not None and self.sample_period_s < 1e-6:
            raise ConfigError(
                "--sample-period-s", f"must be >= 1e-06 s (a 1 MHz log), got {self.sample_period_s:.6g} s"
            )
        if self.savgol_window is not None and (self.savgol_window < 5 or self.savgol_window % 2 == 0):
            raise ConfigError("--savgol-window", f"must be an odd number >= 5, got {self.savgol_window}")
        if not 2 <= self.savgol_polyorder <= 6:
            raise ConfigError(
                "--savgol-polyorder", f"must be 2..6 (qdd is the 2nd derivative), got {self.savgol_polyorder}"
            )
        if self.window_s is not None:
            a, b = self.window_s
            if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b):
                raise ConfigError("--window-s", f"expected A:B with 0 <= A < B, got {a}:{b}")
        if self.decimate is not None and self.decimate < 1:
            raise ConfigError("--decimate", f"must be >= 1, got {self.decimate}")


@dataclass(frozen=True)
class ZeroPhaseFilter:
    """The filter applied identically to the residual torque and the regressor, then trimmed.

    ``apply(x)`` is ``sosfiltfilt(sos, x, axis=0)[edge : N - edge : decimate]``.
    """

    sos: np.ndarray
    edge: int
    decimate: int

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Filter along axis 0, trim ``edge`` samples at both ends, keep every ``decimate``-th."""
        y = signal.sosfiltfilt(self.sos, x, axis=0, padlen=min(self.edge, x.shape[0] - 1))
        n = y.shape[0]
        return y[self.edge : n - self.edge : self.decimate]

    def trim(self, x: np.ndarray) -> np.ndarray:
        """The same rows as :meth:`apply` keeps, unfiltered."""
        n = x.shape[0]
        return x[self.edge : n - self.edge : self.decimate]


@dataclass
class Prepared:
    """A log on a uniform clock with zero-phase derivatives.

    Attributes
    ----------
    t : ndarray (N,)
        Uniform time, seconds from the first stamp.
    q, qd, qdd, tau : ndarray (N, n)
    sample_period_s : float
    filter : ZeroPhaseFilter
        To be applied to the residual torque and to the regressor.
    steps : list of dict
        Every step taken, with its settings and what it found.
    cutoff_hz : float
        The differentiator's and filter's cut-off.
    start_stamp_s : float
        The log's time stamp at ``t = 0`` (its own clock).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    sample_period_s: float
    filter: ZeroPhaseFilter
    steps: list[dict[str, Any]] = field(default_factory=list)
    cutoff_hz: float | None = None
    start_stamp_s: float = 0.0


def drop_repeats(log: JointLog) -> tuple[JointLog, int]:
    """Drop rows whose q, qd and tau equal the previous row's exactly; return the log and the count."""
    parts = [log.q, log.tau] + ([log.qd] if log.qd is not None else [])
    data = np.hstack(parts)
    same = np.zeros(len(data), dtype=bool)
    same[1:] = np.all(data[1:] == data[:-1], axis=1)
    if len(data) - same.sum() < 10:
        raise ConfigError(
            "log",
            f"{len(data)} rows but only {len(data) - int(same.sum())} differ from the row before (q, qd and "
            "tau repeat): the arm did not move and no sensor changed, so there is nothing to identify",
            log.source,
        )
    return log.rows(~same), int(same.sum())


def check_order(log: JointLog) -> None:
    """Time stamps must increase strictly (after repeats are dropped)."""
    dt = np.diff(log.t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        what = "goes backwards" if dt[k - 1] < 0 else "repeats the previous row's time with other values"
        raise ConfigError(
            f"line {int(log.lines[k])}, column time_s",
            f"time {log.t[k]:.6g} s {what} (previous line {int(log.lines[k - 1])}: {log.t[k - 1]:.6g} s)",
            log.source,
        )


def _interp(t_src: np.ndarray, y: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    return make_interp_spline(t_src, y, k=1, axis=0)(t_new)


def uniform_clock(log: JointLog, opts: PreprocessOptions) -> tuple[dict[str, Any], dict[str, Any]]:
    """Rebuild a uniform clock; returns the uniform signals and the step record."""
    t = log.t - log.t[0]
    dt = np.diff(t)
    T = float(opts.sample_period_s or np.median(dt))
    if T > 0.05:
        raise ConfigError(
            "column time_s",
            f"median interval {T:.4g} s is too slow to identify dynamics: is the time in milliseconds?",
            log.source,
        )
    tol = opts.clock_tolerance_s or max(10 * T, 0.01)
    max_gap = opts.max_gap_s or max(25 * T, 0.025)
    k = np.arange(len(t))
    slope, icpt = np.polyfit(k, t, 1)
    dev = np.abs(t - (icpt + slope * k))
    rec: dict[str, Any] = {
        "step": "uniform_clock",
        "median_interval_s": float(np.median(dt)),
        "min_interval_s": float(dt.min()),
        "max_interval_s": float(dt.max()),
        "clock_tolerance_s": tol,
        "max_gap_s": max_gap,
        "max_stamp_deviation_from_index_clock_s": float(dev.max()),
    }
    use_index = opts.clock == "index" or (opts.clock == "auto" and dev.max() <= tol)
    if use_index and opts.sample_period_s is None:
        T = float(slope)
    sig = {"q": log.q, "tau": log.tau, "qd": log.qd}
    if use_index:
        t_u = k * T
        rec.update(clock="index", sample_period_s=T, resampled=False)
    else:
        big = np.flatnonzero(dt > max_gap)
        if big.size:
            i = int(big[0]) + 1
            raise ConfigError(
                f"line {int(log.lines[i])}, column time_s",
                f"gap of {dt[i - 1]:.4g} s after t = {t[i - 1]:.4g} s is longer than max_gap_s = "
                f"{max_gap:.4g} s: the log cannot be resampled across it (cut it with --window-s)",
                log.source,
            )
        t_u = np.arange(0.0, t[-1] + 1e-12, T)
        sig = {key: None if v is None else _interp(t, v, t_u) for key, v in sig.items()}
        rec.update(clock="stamps", sample_period_s=T, resampled=True, interpolation="linear")
    rec["samples"] = len(t_u)
    return {"t": t_u, **sig}, rec


def cutoff_from_data(q: np.ndarray, fs: float, min_cutoff_hz: float) -> tuple[float, float]:
    """Cut-off ``5 f99.9`` (clipped to [min_cutoff_hz, fs/20]) and ``f99.9`` of the positions' power."""
    nper = int(min(len(q), max(256, 2 ** math.ceil(math.log2(20 * fs)))))
    f, p = signal.welch(q, fs=fs, nperseg=nper, axis=0, detrend="linear")
    total = p.sum(axis=1)
    cum = np.cumsum(total) / max(total.sum(), 1e-300)
    f_sig = float(f[min(np.searchsorted(cum, 0.999), len(f) - 1)])
    return float(np.clip(5 * f_sig, min_cutoff_hz, fs / 20)), f_sig


def savgol_window_for(cutoff_hz: float, fs: float, polyorder: int) -> int:
    """Odd Savitzky-Golay window with -3 dB frequency ``cutoff_hz``.

    Schafer (2011), "What is a Savitzky-Golay filter?", eq. (11):
    ``f_c / (fs/2) ~ (N + 1) / (3.2 M - 4.6)`` for window ``2M + 1`` and order ``N``.
    """
    m = ((polyorder + 1) * (fs / 2) / cutoff_hz + 4.6) / 3.2
    return 2 * max(int(round(m)), polyorder) + 1


def prepare(log: JointLog, opts: PreprocessOptions | None = None) -> Prepared:
    """Run preprocessing steps 1-5 and build the step-6/7 filter (see the module notes)."""
    opts = opts or PreprocessOptions()
    steps: list[dict[str, Any]] = []
    n_rows = len(log.t)
    if n_rows < 10 or not np.any(np.ptp(log.q, axis=0) > 0):
        raise ConfigError(
            "log", "no joint moves: a payload cannot be identified from a log without motion", log.source
        )
    log, n_rep = drop_repeats(log)
    steps.append({"step": "drop_repeated_rows", "rows_in": n_rows, "dropped": n_rep})
    check_order(log)
    steps.append({"step": "check_time_order", "strictly_increasing": True})
    u, rec = uniform_clock(log, opts)
    steps.append(rec)
    T = rec["sample_period_s"]
    fs = 1.0 / T
    t, q, qd_log, tau = _window(u, opts, steps)
    cutoff, f_sig, how = _cutoff(q, fs, opts)
    sos = signal.butter(opts.filter_order, cutoff, fs=fs, output="sos")
    win, edge = _edge(cutoff, fs, opts)
    if len(t) < 2 * edge + 10 or (win or 0) > len(t):
        raise ConfigError(
            "log",
            f"{len(t) * T:.3g} s is too short for a differentiator with cut-off {cutoff:.3g} Hz "
            f"({2 * edge} samples are trimmed): record longer or raise --cutoff-hz",
            log.source,
        )
    qf, qd, qdd, diff_rec = _differentiate(q, qd_log, T, sos, edge, win, opts)
    steps.append(
        {
            "step": "differentiate",
            "from": "measured velocities" if qd_log is not None else "positions",
            **diff_rec,
            "cutoff_hz": cutoff,
            "cutoff_chosen_by": how,
            "position_power_f99_9_hz": f_sig,
        }
    )
    dec = opts.decimate or max(1, int(fs // (10 * cutoff)))
    steps.append(
        {
            "step": "filter_torque_and_regressor",
            "method": "scipy.signal.butter + sosfiltfilt (zero phase), same filter on both",
            "order": opts.filter_order,
            "cutoff_hz": cutoff,
        }
    )
    steps.append({"step": "trim_edges", "samples_each_end": edge, "seconds_each_end": edge * T})
    steps.append({"step": "decimate", "keep_every": dec, "rate_hz": fs / dec})
    return Prepared(t, qf, qd, qdd, tau, T, ZeroPhaseFilter(sos, edge, dec), steps, cutoff, float(log.t[0]))


def _window(u: dict, opts: PreprocessOptions, steps: list) -> tuple:
    t, q, qd_log, tau = u["t"], u["q"], u["qd"], u["tau"]
    if opts.window_s is None:
        return t, q, qd_log, tau
    a, b = opts.window_s
    sel = (t >= a - 1e-12) & (t <= b + 1e-12)
    if sel.sum() < 10:
        raise ConfigError("--window-s", f"{a}:{b} s keeps {int(sel.sum())} samples of a {t[-1]:.3g} s log")
    steps.append({"step": "window", "window_s": [a, b], "samples": int(sel.sum())})
    return t[sel], q[sel], None if qd_log is None else qd_log[sel], tau[sel]


def _cutoff(q: np.ndarray, fs: float, opts: PreprocessOptions) -> tuple[float, float | None, str]:
    if opts.cutoff_hz is not None:
        cutoff, f_sig, how = float(opts.cutoff_hz), None, "user"
        if cutoff > 0.45 * fs:  # never silently replaced: the record would say "user" for another value
            raise ConfigError(
                "--cutoff-hz",
                f"{cutoff:.6g} Hz is above 0.45 x the sample rate {fs:.6g} Hz (Nyquist {fs / 2:.6g} Hz): "
                f"give at most {0.45 * fs:.6g} Hz",
            )
    else:
        cutoff, f_sig = cutoff_from_data(q, fs, opts.min_cutoff_hz)
        how = "data: 5 x f99.9 of the position power (Welch)"
    return min(cutoff, 0.45 * fs), f_sig, how


def _edge(cutoff: float, fs: float, opts: PreprocessOptions) -> tuple[int | None, int]:
    """Savitzky-Golay window (or ``None``) and the samples trimmed at each end."""
    if opts.differentiator != "savgol":
        return None, int(math.ceil(3 * fs / cutoff))
    order = opts.savgol_polyorder
    win = opts.savgol_window or savgol_window_for(cutoff, fs, order)
    if abs(signal.savgol_coeffs(win, order).sum() - 1.0) > 1e-6:
        raise ConfigError(
            "--savgol-window",
            f"{win} samples at order {order} is numerically ill-conditioned in SciPy; "
            "use a shorter window, a lower order or --differentiator butter",
        )
    return win, win // 2 + int(math.ceil(fs / cutoff))


def _differentiate(q, qd_log, T, sos, edge, win, opts) -> tuple:
    """Smoothed positions, velocities and accelerations, and the step record (module notes, step 5)."""
    if win is not None:
        order = opts.savgol_polyorder
        sg = {"window_length": win, "polyorder": order, "delta": T, "mode": "interp", "axis": 0}
        qf = signal.savgol_filter(q, deriv=0, **sg)
        if qd_log is None:
            qd = signal.savgol_filter(q, deriv=1, **sg)
            qdd = signal.savgol_filter(q, deriv=2, **sg)
        else:
            qd = signal.savgol_filter(qd_log, deriv=0, **sg)
            qdd = signal.savgol_filter(qd_log, deriv=1, **sg)
        rec = {
            "method": "scipy.signal.savgol_filter",
            "window_samples": win,
            "window_s": win * T,
            "polyorder": order,
        }
        return qf, qd, qdd, rec
    pad = min(edge, len(q) - 1)  # odd extension over the part that is trimmed anyway
    qf = signal.sosfiltfilt(sos, q, axis=0, padlen=pad)
    if qd_log is None:
        qd = np.gradient(qf, T, axis=0)
    else:
        qd = signal.sosfiltfilt(sos, qd_log, axis=0, padlen=pad)
    qdd = np.gradient(qd, T, axis=0)
    rec = {
        "method": "scipy.signal.butter + sosfiltfilt (zero phase), then central differences (np.gradient)",
        "order": opts.filter_order,
    }
    return qf, qd, qdd, rec


def options_record(opts: PreprocessOptions) -> dict[str, Any]:
    """The options as plain data (for ``estimate.json``)."""
    d = asdict(opts)
    if d["window_s"] is not None:
        d["window_s"] = list(d["window_s"])
    return d
