"""Joint-space references: steps, Kim & Shin's saturated ramp, reference models, quintic moves.

Every reference answers ``sample(t) -> (q, qd, qdd, r)`` with 1-D arrays of length n, and
``sample_many(t)`` for a vector of times (what the simulator uses, outside the hot path).
``r`` is the command input: for a reference model it is the model's input, otherwise it
equals ``q``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from adaptarm.base.errors import ConfigError, check_array

__all__ = [
    "Hold",
    "Quintic",
    "read_trajectory",
    "Reference",
    "ReferenceModel",
    "Sampled",
    "SaturatedRamp",
    "Step",
    "SumOfSines",
]


@runtime_checkable
class Reference(Protocol):
    """A joint-space reference trajectory."""

    n: int

    def sample_many(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Arrays ``q, qd, qdd, r`` of shape (len(t), n)."""
        ...


class _Base:
    n: int

    def sample(self, t_s: float):
        """``(q, qd, qdd, r)`` at one time, each shape (n,)."""
        q, qd, qdd, r = self.sample_many(np.array([float(t_s)]))
        return q[0], qd[0], qdd[0], r[0]


@dataclass(frozen=True)
class Hold(_Base):
    """Stay at ``q_rad``."""

    q_rad: np.ndarray

    @property
    def n(self) -> int:
        return len(self.q_rad)

    def sample_many(self, t_s):
        t = np.asarray(t_s, dtype=float)
        q = np.tile(np.asarray(self.q_rad, dtype=float), (len(t), 1))
        z = np.zeros_like(q)
        return q, z, z.copy(), q.copy()


@dataclass(frozen=True)
class Step(_Base):
    """Step from ``start_rad`` to ``target_rad`` at ``t_step_s``."""

    start_rad: np.ndarray
    target_rad: np.ndarray
    t_step_s: float = 0.0

    @property
    def n(self) -> int:
        return len(self.start_rad)

    def sample_many(self, t_s):
        t = np.asarray(t_s, dtype=float)[:, None]
        q = np.where(t >= self.t_step_s, np.asarray(self.target_rad), np.asarray(self.start_rad))
        z = np.zeros_like(q)
        return q, z, z.copy(), q.copy()


@dataclass(frozen=True)
class SaturatedRamp(_Base):
    """Kim & Shin's footnote 1: ``r = start + c t / T`` for ``0 <= t < T``, then ``start + c``."""

    start_rad: np.ndarray
    target_rad: np.ndarray
    ramp_time_s: float

    def __post_init__(self):
        if not self.ramp_time_s > 0:
            raise ConfigError("reference.ramp_time_s", f"must be > 0, got {self.ramp_time_s}")

    @property
    def n(self) -> int:
        return len(self.start_rad)

    def sample_many(self, t_s):
        t = np.asarray(t_s, dtype=float)[:, None]
        c = np.asarray(self.target_rad) - np.asarray(self.start_rad)
        frac = np.clip(t / self.ramp_time_s, 0.0, 1.0)
        q = np.asarray(self.start_rad) + c * frac
        qd = np.where((t >= 0) & (t < self.ramp_time_s), c / self.ramp_time_s, 0.0) * np.ones_like(q)
        return q, qd, np.zeros_like(q), q.copy()

    def breakpoints(self) -> tuple[float, ...]:
        return (0.0, self.ramp_time_s)


@dataclass(frozen=True)
class Quintic(_Base):
    """Smooth point-to-point move with zero velocity and acceleration at both ends."""

    start_rad: np.ndarray
    target_rad: np.ndarray
    t_start_s: float
    duration_s: float

    def __post_init__(self):
        if not self.duration_s > 0:
            raise ConfigError("reference.move_time_s", f"must be > 0, got {self.duration_s}")

    @property
    def n(self) -> int:
        return len(self.start_rad)

    def sample_many(self, t_s):
        t = np.asarray(t_s, dtype=float)[:, None]
        s = np.clip((t - self.t_start_s) / self.duration_s, 0.0, 1.0)
        c = np.asarray(self.target_rad) - np.asarray(self.start_rad)
        inside = ((t - self.t_start_s) > 0) & ((t - self.t_start_s) < self.duration_s)
        pos = 10 * s**3 - 15 * s**4 + 6 * s**5
        vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / self.duration_s * inside
        acc = (60 * s - 180 * s**2 + 120 * s**3) / self.duration_s**2 * inside
        q = np.asarray(self.start_rad) + c * pos
        return q, c * vel, c * acc, q.copy()


@dataclass(frozen=True)
class SumOfSines(_Base):
    """A persistently exciting reference ``q0 + sum_k A_k sin(w_k t)`` per joint."""

    center_rad: np.ndarray
    amplitude_rad: np.ndarray
    frequencies_hz: Sequence[float]

    @property
    def n(self) -> int:
        return len(self.center_rad)

    def sample_many(self, t_s):
        t = np.asarray(t_s, dtype=float)[:, None]
        n = self.n
        q = np.tile(np.asarray(self.center_rad, float), (len(t), 1))
        qd, qdd = np.zeros_like(q), np.zeros_like(q)
        amp = np.asarray(self.amplitude_rad, float)
        for k, f in enumerate(self.frequencies_hz):
            w = 2 * np.pi * f * (1.0 + 0.37 * np.arange(n))  # distinct per joint
            phase = 0.7 * k + 1.3 * np.arange(n)
            a = amp / len(self.frequencies_hz)
            q += a * np.sin(w * t + phase) - a * np.sin(phase)
            qd += a * w * np.cos(w * t + phase)
            qdd -= a * w**2 * np.sin(w * t + phase)
        return q, qd, qdd, q.copy()


_SETTLED_EXPONENT = 50.0  # exp(-50) = 2e-22: a transient below the rounding of the state itself


class ReferenceModel(_Base):
    """Kim & Shin's reference model, eqs. (3)-(4): ``x'' + 2 zeta w x' + w^2 x = w^2 r``.

    Driven by a piecewise-linear command (a :class:`Step` or :class:`SaturatedRamp`). The
    model starts at rest at ``r(0-)``. States are computed exactly: between breakpoints of
    the command, ``[x, x', r, r']`` obeys a linear ODE whose transition matrix is an
    exponential (first-order hold is exact for piecewise-linear input).

    Parameters
    ----------
    command : Step or SaturatedRamp
    natural_frequency_rad_s : float or array_like (n,)
    damping_ratio : float or array_like (n,)
    """

    def __init__(self, command, natural_frequency_rad_s, damping_ratio=1.0) -> None:
        self.command = command
        self.n = command.n
        self.omega = check_array("reference.natural_frequency_rad_s", natural_frequency_rad_s, (self.n,))
        self.zeta = check_array("reference.damping_ratio", damping_ratio, (self.n,))
        if np.any(self.omega <= 0) or np.any(self.omega > 1e4):
            raise ConfigError("reference.natural_frequency_rad_s", "must be > 0 and <= 1e4")
        if np.any(self.zeta <= 0) or np.any(self.zeta > 1e3):
            raise ConfigError("reference.damping_ratio", "must be > 0 and <= 1e3")
        if isinstance(command, Step):
            self._breaks = (command.t_step_s,)
        elif isinstance(command, SaturatedRamp):
            self._breaks = command.breakpoints()
        else:
            raise ConfigError("reference.command", "must be a step or a saturated ramp")
        self._cache: dict[float, np.ndarray] = {}

    @property
    def a_matrix(self) -> np.ndarray:
        """A_m of eq. (4), shape (2n, 2n)."""
        n = self.n
        return np.block(
            [
                [np.zeros((n, n)), np.eye(n)],
                [-np.diag(self.omega**2), -np.diag(2 * self.zeta * self.omega)],
            ]
        )

    @property
    def b_matrix(self) -> np.ndarray:
        """B_m of eq. (4), shape (2n, n)."""
        return np.vstack([np.zeros((self.n, self.n)), np.diag(self.omega**2)])

    def _phi(self, dt: float) -> np.ndarray:
        """The transition matrices over ``dt`` of ``[x, x', r, r']``, one 4 x 4 per joint (cached).

        In closed form (:func:`_transition`), not ``scipy.linalg.expm``: expm's products run on
        the BLAS kernel the CPU selects, whose rounding differs in the last bit from one CPU to
        the next, and a sensitive closed loop (Kim & Shin's at 1 ms) turned that into a
        different tracking error on another machine.
        """
        key = round(dt, 12)
        phi = self._cache.get(key)
        if phi is None:
            phi = np.stack([_transition(w, z, dt) for w, z in zip(self.omega, self.zeta, strict=True)])
            if len(self._cache) < 4096:
                self._cache[key] = phi
        return phi

    def _propagate(self, z: np.ndarray, dt: float) -> np.ndarray:
        if dt <= 0.0:
            return z
        settled = self._settled(dt)
        out = z.copy() if settled.all() else np.einsum("nij,nj->ni", self._phi(dt), z)
        if settled.any():
            # The transient is below 1e-21 of the state: the solution is the forced one,
            # x = r(t) - 2 zeta r' / w (the ramp's lag), x' = r', written directly (no matrix
            # is cached for a one-off interval such as the design pose's t = 1e9 s, which
            # expm(A dt) used to get 7e-8 rad wrong through dozens of squarings).
            r = z[settled, 2] + z[settled, 3] * dt
            rd = z[settled, 3]
            out[settled, 0] = r - 2.0 * self.zeta[settled] * rd / self.omega[settled]
            out[settled, 1] = rd
            out[settled, 2] = r
            out[settled, 3] = rd
        return out

    def _settled(self, dt: float) -> np.ndarray:
        """Per joint: whether a transient has decayed below ``exp(-_SETTLED_EXPONENT)`` within ``dt``.

        The slowest mode decays as ``exp(-sigma t)``, ``sigma = zeta w`` when underdamped and
        ``w / (zeta + sqrt(zeta^2 - 1))`` otherwise, times at most ``1 + w t`` (the critically
        damped ``t exp(-w t)`` term).
        """
        z, w = self.zeta, self.omega
        sigma = np.where(z < 1.0, z * w, w / (z + np.sqrt(np.maximum(z * z - 1.0, 0.0))))
        return sigma * dt - np.log1p(w * dt) > _SETTLED_EXPONENT

    def sample_many(self, t_s):
        t = np.asarray(t_s, dtype=float)
        if np.any(np.diff(t) < 0):
            raise ValueError("sample_many needs non-decreasing times")
        n = self.n
        _, _, _, r_all = self.command.sample_many(t)
        r0 = np.asarray(self.command.start_rad, dtype=float)
        # z = [x, x', r, r'] per joint; start at rest at r(0-).
        z = np.stack([r0, np.zeros(n), r0, np.zeros(n)], axis=1)
        events = sorted(self._breaks)
        t_now = min(float(t[0]), events[0]) if len(t) else 0.0
        out = np.zeros((len(t), n, 2))
        ei = 0
        for k, tk in enumerate(t):
            while ei < len(events) and events[ei] <= tk:
                z = self._propagate(z, events[ei] - t_now)
                t_now = events[ei]
                # At a breakpoint, re-read the command (a step jumps r, a ramp changes r').
                _, rd, _, r = self.command.sample_many(np.array([t_now + 1e-12]))
                z[:, 2], z[:, 3] = r[0], rd[0]
                ei += 1
            z = self._propagate(z, tk - t_now)
            t_now = tk
            out[k] = z[:, :2]
        x, xd = out[:, :, 0], out[:, :, 1]
        xdd = self.omega**2 * (r_all - x) - 2 * self.zeta * self.omega * xd
        return x, xd, xdd, r_all


def _transition(w: float, zeta: float, dt: float) -> np.ndarray:
    """``exp(A dt)`` of ``[x, x', r, r']`` under ``x'' + 2 zeta w x' + w^2 x = w^2 r`` with ``r'' = 0``.

    The forced solution of a ramp ``r + r' t`` is ``x_p = r + r' t - k r'`` (``k = 2 zeta / w``,
    the ramp's lag); the rest, ``e = x - x_p``, is free: with ``E = exp(-zeta w t)``,
    ``b^2 = w^2 (zeta^2 - 1)``, ``c = cosh(b t)`` and ``s = sinh(b t) / b`` (``cos`` and ``sin``
    when ``b^2 < 0``; ``s = t`` when ``b = 0``),

        e(t)  = E [(c + zeta w s) e(0) + s e'(0)]
        e'(t) = E [(c - zeta w s) e'(0) - w^2 s e(0)].

    Scalar ``math`` functions throughout (the C library's, not a SIMD variant chosen per CPU),
    so the matrix is the same on every machine. Checked against ``scipy.linalg.expm`` in
    tests/test_kim_shin.py.
    """
    import math

    b2 = w * w * (zeta * zeta - 1.0)
    b = math.sqrt(abs(b2))
    decay = math.exp(-zeta * w * dt)
    if b2 > 0 and b * dt >= 1.0:  # the two real modes apart: E c and E s from them (no overflow)
        slow = math.exp(-w / (zeta + math.sqrt(zeta * zeta - 1.0)) * dt)
        fast = math.exp(-(zeta * w + b) * dt)
        ec, es = 0.5 * (slow + fast), 0.5 * (slow - fast) / b
    elif b2 > 0:
        ec, es = decay * math.cosh(b * dt), decay * math.sinh(b * dt) / b
    elif b2 < 0:
        ec, es = decay * math.cos(b * dt), decay * math.sin(b * dt) / b
    else:
        ec, es = decay, decay * dt
    a, bb = ec + zeta * w * es, es  # e(t) = a e0 + bb e0'
    cc, dd = ec - zeta * w * es, -w * w * es  # e'(t) = cc e0' + dd e0
    k = 2.0 * zeta / w
    # e0 = x - r + k r', e0' = x' - r'; x(t) = r + r' t - k r' + e(t), x'(t) = r' + e'(t)
    return np.array(
        [
            [a, bb, 1.0 - a, dt - k + a * k - bb],
            [dd, cc, -dd, 1.0 - cc + dd * k],
            [0.0, 0.0, 1.0, dt],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


class Sampled(_Base):
    """A reference given as samples (e.g. a CSV from ``adaptarm excite``), interpolated.

    With velocities, positions are cubic Hermite (``scipy.interpolate.CubicHermiteSpline``);
    with accelerations too, velocities are as well and accelerations linear. Without them, a
    quintic spline (``make_interp_spline``, k = 5) gives all three. Before the first and after
    the last sample the arm rests at the end values.
    """

    def __init__(self, t_s, q_rad, qd_rad_s=None, qdd_rad_s2=None) -> None:
        from scipy.interpolate import CubicHermiteSpline, make_interp_spline

        self.t = np.asarray(t_s, dtype=float)
        q = np.asarray(q_rad, dtype=float)
        self.n = q.shape[1]
        self._q0, self._q1 = q[0].copy(), q[-1].copy()
        if qd_rad_s is not None:
            qd = np.asarray(qd_rad_s, dtype=float)
            self._q = CubicHermiteSpline(self.t, q, qd, axis=0)
            if qdd_rad_s2 is not None:
                self._qd = CubicHermiteSpline(self.t, qd, np.asarray(qdd_rad_s2, float), axis=0)
                qdd = np.asarray(qdd_rad_s2, dtype=float)
                self._qdd = lambda x: np.column_stack(
                    [np.interp(x, self.t, qdd[:, j]) for j in range(self.n)]
                )
            else:
                self._qd = self._q.derivative()
                self._qdd = self._q.derivative(2)
        else:
            spl = make_interp_spline(self.t, q, k=5, axis=0)
            self._q, self._qd, self._qdd = spl, spl.derivative(), spl.derivative(2)

    def sample_many(self, t_s):
        t = np.asarray(t_s, dtype=float)
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        tc = np.clip(t, self.t[0], self.t[-1])
        q = np.asarray(self._q(tc))
        qd = np.asarray(self._qd(tc)) * inside[:, None]
        qdd = np.asarray(self._qdd(tc)) * inside[:, None]
        return q, qd, qdd, q.copy()


def read_trajectory(path: str | Path, n: int, source: str | None = None):
    """Read a trajectory CSV (``time_s, q*_rad`` and optionally ``qd*_rad_s, qdd*_rad_s2``)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("reference.file", f"file not found: {path}", source)
    with open(path, encoding="utf-8") as f:
        header = [h.strip() for h in f.readline().split(",")]
    want_q = [f"q{i + 1}_rad" for i in range(n)]
    for c in ["time_s"] + want_q:
        if c not in header:
            raise ConfigError("reference.file", f"{path.name}: column {c} missing", source)
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ConfigError("reference.file", f"{path.name}: {str(exc).splitlines()[0]}", source) from None
    if not np.all(np.isfinite(data)):
        row = int(np.argwhere(~np.isfinite(data))[0][0]) + 2
        raise ConfigError("reference.file", f"{path.name}: line {row} has a non-finite value", source)
    col = {c: data[:, header.index(c)] for c in header if c}
    t = col["time_s"]
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ConfigError("reference.file", f"{path.name}: time_s must increase strictly", source)
    q = np.column_stack([col[c] for c in want_q])
    qd = qdd = None
    if all(f"qd{i + 1}_rad_s" in col for i in range(n)):
        qd = np.column_stack([col[f"qd{i + 1}_rad_s"] for i in range(n)])
    if all(f"qdd{i + 1}_rad_s2" in col for i in range(n)):
        qdd = np.column_stack([col[f"qdd{i + 1}_rad_s2"] for i in range(n)])
    return Sampled(t, q, qd, qdd)
