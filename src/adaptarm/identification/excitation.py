"""Exciting trajectories for payload identification: optimised finite Fourier series.

Each joint follows a finite Fourier series with base frequency ``w_f = 2 pi / duration``
(Swevers, Ganseman, Tukel, De Schutter & Van Brussel 1997, eq. 9):

    q_j(t) = q0_j + c_j + sum_{l=1}^{L} a_jl / (l w_f) sin(l w_f t) - b_jl / (l w_f) cos(l w_f t)

The trajectory is periodic over the duration. It starts and ends at rest at ``q0``:
``qd(0) = sum_l a_jl = 0`` and ``qdd(0) = w_f sum_l l b_jl = 0`` fix ``a_j1`` and ``b_j1``,
and ``c_j = sum_l b_jl / (l w_f)`` makes ``q(0) = q0``.

The free coefficients minimise the condition number of the payload regressor stacked over
the trajectory (columns scaled to unit norm; with the offset columns when offsets are
estimated), by ``scipy.optimize.minimize`` (L-BFGS-B) from a seeded random start. Limits
hold by construction: every candidate is scaled down (about ``q0``) until its positions,
velocities and accelerations are inside the limits on a dense time grid.

The CSV written by :func:`write_trajectory` has ``time_s, q*_rad, qd*_rad_s, qdd*_rad_s2``;
the scenario reference ``type = "file"`` plays it.
"""

from __future__ import annotations

import functools
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from adaptarm.base.errors import ConfigError
from adaptarm.model.payload import ParameterMap
from adaptarm.model.regressor import PayloadRegressor
from adaptarm.model.robots import Robot

__all__ = [
    "check_design_options",
    "default_start",
    "design",
    "ExcitationResult",
    "feasible_scale",
    "FourierTrajectory",
    "limits_of",
    "MAX_DURATION_S",
    "MAX_EVALUATIONS",
    "MAX_HARMONICS",
    "MAX_ITERATIONS",
    "MAX_TRAJECTORY_ROWS",
    "PARAM_KINDS",
    "scaled_condition",
    "stacked_regressor",
    "trajectory_rows",
    "write_trajectory",
]

PARAM_KINDS = {"mass": "mass", "mass_com": "mass_first_moment", "full": "full"}


@dataclass(frozen=True)
class FourierTrajectory:
    """A finite Fourier series per joint, at rest at ``q0`` at ``t = 0`` and ``t = duration``.

    Parameters
    ----------
    q0 : ndarray (n,)
    a, b : ndarray (n, L)
        Coefficients (``a[:, 0]`` and ``b[:, 0]`` must satisfy the rest conditions; use
        :meth:`from_free`).
    duration_s : float
    """

    q0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    duration_s: float

    @property
    def n(self) -> int:
        return len(self.q0)

    @property
    def wf(self) -> float:
        return 2 * np.pi / self.duration_s

    @classmethod
    def from_free(cls, q0, free: np.ndarray, harmonics: int, duration_s: float) -> FourierTrajectory:
        """Build from the free coefficients (``a_jl, b_jl`` for ``l >= 2``), shape (n * 2 (L-1),)."""
        q0 = np.asarray(q0, dtype=float)
        n, L = len(q0), harmonics
        fr = np.asarray(free, dtype=float).reshape(n, 2, L - 1)
        a = np.zeros((n, L))
        b = np.zeros((n, L))
        a[:, 1:], b[:, 1:] = fr[:, 0], fr[:, 1]
        ls = np.arange(2, L + 1)
        a[:, 0] = -a[:, 1:].sum(axis=1)  # qd(0) = 0
        b[:, 0] = -(b[:, 1:] * ls).sum(axis=1)  # qdd(0) = 0
        return cls(q0, a, b, float(duration_s))

    def scaled(self, s: float) -> FourierTrajectory:
        """The same shape with every deviation from ``q0`` scaled by ``s``."""
        return FourierTrajectory(self.q0, self.a * s, self.b * s, self.duration_s)

    def sample_many(self, t_s):
        """``q, qd, qdd, r`` at times ``t_s`` (outside [0, duration] the arm rests at ``q0``)."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)[:, None, None]
        L = self.a.shape[1]
        lw = self.wf * np.arange(1, L + 1)  # (L,)
        s, c = np.sin(lw * t), np.cos(lw * t)  # (N, 1, L)
        a, b = self.a[None], self.b[None]
        off = (self.b / lw).sum(axis=1)
        q = self.q0 + off + np.sum(a / lw * s - b / lw * c, axis=2)
        qd = np.sum(a * c + b * s, axis=2)
        qdd = np.sum(-a * lw * s + b * lw * c, axis=2)
        return q, qd, qdd, q.copy()


def limits_of(robot: Robot, max_velocity_rad_s: float | None, max_acceleration_rad_s2: float):
    """Position (n, 2), velocity (n,) and acceleration (n,) limits used by the design."""
    vel = np.array(robot.model.velocityLimit, dtype=float)
    if max_velocity_rad_s is not None:
        vel = np.minimum(np.where(vel > 0, vel, np.inf), max_velocity_rad_s)
    vel = np.where(np.isfinite(vel) & (vel > 0), vel, 2.0)
    return np.asarray(robot.position_limits_rad), vel, np.full(robot.n, float(max_acceleration_rad_s2))


def feasible_scale(traj: FourierTrajectory, t: np.ndarray, pos, vel, acc, margin: float = 0.98) -> float:
    """Largest ``s <= 1`` that keeps ``traj.scaled(s)`` within the limits on the grid ``t``."""
    q, qd, qdd, _ = traj.sample_many(t)
    dev = q - traj.q0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        up = np.where(dev > 0, (pos[:, 1] - traj.q0) / dev, np.inf)
        dn = np.where(dev < 0, (pos[:, 0] - traj.q0) / dev, np.inf)
        sv = vel / np.abs(qd)
        sa = acc / np.abs(qdd)
    s = min(1.0, float(np.min(up)), float(np.min(dn)), float(np.min(sv)), float(np.min(sa)))
    return margin * max(s, 0.0)


@dataclass
class ExcitationResult:
    trajectory: FourierTrajectory
    condition_number: float
    condition_number_initial: float
    iterations: int


def stacked_regressor(reg: PayloadRegressor, q, qd, qdd, offsets: bool) -> np.ndarray:
    """Payload regressor stacked over samples (rows), offset columns appended; columns not scaled."""
    rows = [reg.Y_theta(a, b, c) for a, b, c in zip(q, qd, qdd, strict=True)]
    Y = np.vstack(rows)
    if offsets:
        Y = np.hstack([Y, np.tile(np.eye(q.shape[1]), (len(q), 1))])
    return Y


def scaled_condition(Y: np.ndarray) -> float:
    norms = np.linalg.norm(Y, axis=0)
    if np.any(norms < 1e-12):
        return 1e12
    return float(np.linalg.cond(Y / norms))


def _one_thread(fn):
    """Run ``fn`` with BLAS limited to one thread (many small solves; sweeps run in parallel)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            return fn(*args, **kwargs)

    return wrapper


@_one_thread
def design(
    robot: Robot,
    *,
    duration_s: float = 20.0,
    params: str = "mass_com",
    offsets: bool = True,
    q0: np.ndarray | None = None,
    harmonics: int = 5,
    max_amplitude_rad: float = np.pi / 2,
    max_velocity_rad_s: float | None = None,
    max_acceleration_rad_s2: float = 5.0,
    samples: int = 60,
    iterations: int = 30,
    rng: np.random.Generator | None = None,
    progress=None,
) -> ExcitationResult:
    """Optimise a Fourier excitation for the payload parameters ``params`` (see the module notes).

    ``progress(done, total)``, if given, is called after each optimiser iteration.
    """
    if params not in PARAM_KINDS:
        raise ConfigError("--params", f"must be one of {', '.join(PARAM_KINDS)}, got {params!r}")
    check_design_options(
        duration_s, harmonics, max_amplitude_rad, max_velocity_rad_s, max_acceleration_rad_s2, iterations
    )
    rng = rng if rng is not None else np.random.default_rng(0)
    q0 = robot.check_configuration("--start", default_start(robot) if q0 is None else q0)
    pos, vel, acc = limits_of(robot, max_velocity_rad_s, max_acceleration_rad_s2)
    pos = np.column_stack(
        [np.maximum(pos[:, 0], q0 - max_amplitude_rad), np.minimum(pos[:, 1], q0 + max_amplitude_rad)]
    )
    reg = PayloadRegressor(robot, ParameterMap.for_kind(PARAM_KINDS[params]))
    t_dense = np.linspace(0.0, duration_s, 2000)
    t_opt = np.linspace(0.0, duration_s, samples, endpoint=False)
    n_free = robot.n * 2 * (harmonics - 1)
    if iterations * (n_free + 1) > MAX_EVALUATIONS:
        raise ConfigError(
            "--iterations",
            f"{iterations} iterations x {n_free + 1} cost evaluations each ({robot.n} joints, {harmonics} "
            f"harmonics) exceed {MAX_EVALUATIONS}: lower --iterations or --harmonics",
        )

    def feasible(z):
        tr = FourierTrajectory.from_free(q0, z, harmonics, duration_s)
        return tr.scaled(feasible_scale(tr, t_dense, pos, vel, acc))

    def cost(z):
        tr = feasible(z)
        q, qd, qdd, _ = tr.sample_many(t_opt)
        return np.log(scaled_condition(stacked_regressor(reg, q, qd, qdd, offsets)))

    z0 = rng.standard_normal(n_free)
    c0 = float(np.exp(cost(z0)))
    done = [0]

    def step(_z):
        done[0] += 1
        if progress is not None:
            progress(min(done[0], iterations), iterations)

    sol = minimize(cost, z0, method="L-BFGS-B", options={"maxiter": iterations, "eps": 1e-4}, callback=step)
    best = feasible(sol.x)
    q, qd, qdd, _ = best.sample_many(t_opt)
    cond = scaled_condition(stacked_regressor(reg, q, qd, qdd, offsets))
    if not np.any(np.abs(q - q0) > 1e-9) or cond >= 1e12:
        raise ConfigError(
            "--start",
            f"no exciting trajectory from {_pose_text(q0)} within the limits (condition number "
            f"{cond:.3g}): start inside the joint limits, away from them (--pose or --start-deg)",
        )
    return ExcitationResult(best, cond, c0, int(sol.nit))


MAX_HARMONICS = 20  # Swevers et al. use 5; the 2000-point limit check resolves 100 points per period
MAX_ITERATIONS = 1000
MAX_EVALUATIONS = 5_000  # iterations x (free coefficients + 1) cost evaluations: about a minute
MAX_DURATION_S = 1e5
MAX_TRAJECTORY_ROWS = 1_000_000  # 1000 s at 1 kHz


def _real(v) -> bool:
    return isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)


def check_design_options(
    duration_s, harmonics, max_amplitude_rad, max_velocity_rad_s, max_acceleration_rad_s2, iterations
) -> None:
    """Refuse, before any work, options that give no trajectory or unbounded work (one-line errors)."""
    if not (_real(duration_s) and np.isfinite(duration_s) and 0 < duration_s <= MAX_DURATION_S):
        raise ConfigError("--duration-s", f"must be in (0, {MAX_DURATION_S:g}] s, got {duration_s:.6g}")
    if not isinstance(harmonics, (int, np.integer)) or not 2 <= harmonics <= MAX_HARMONICS:
        raise ConfigError("--harmonics", f"must be an integer in [2, {MAX_HARMONICS}], got {harmonics}")
    if not isinstance(iterations, (int, np.integer)) or not 1 <= iterations <= MAX_ITERATIONS:
        raise ConfigError("--iterations", f"must be an integer in [1, {MAX_ITERATIONS}], got {iterations}")
    amp = max_amplitude_rad
    if not (_real(amp) and np.isfinite(amp) and 0 < amp <= 2 * np.pi):
        raise ConfigError("--max-amplitude-deg", f"must be in (0, 360] deg, got {np.degrees(float(amp)):.6g}")
    vmax = max_velocity_rad_s
    if vmax is not None and not (_real(vmax) and np.isfinite(vmax) and vmax > 0):
        raise ConfigError("--max-velocity-rad-s", f"must be a finite number > 0 rad/s, got {vmax:.6g}")
    amax = max_acceleration_rad_s2
    if not (_real(amax) and np.isfinite(amax) and amax > 0):
        raise ConfigError("--max-acceleration-rad-s2", f"must be a finite number > 0 rad/s^2, got {amax:.6g}")


def default_start(robot: Robot) -> np.ndarray:
    """Zero when every joint's zero lies strictly inside its limits, else the robot's home pose."""
    lo, hi = robot.position_limits_rad[:, 0], robot.position_limits_rad[:, 1]
    return np.zeros(robot.n) if np.all((lo < -1e-6) & (hi > 1e-6)) else robot.home_pose


def _pose_text(q: np.ndarray) -> str:
    return "(" + ", ".join(f"{np.degrees(x):.4g}" for x in q) + ") deg"


def trajectory_rows(duration_s: float, sample_period_s: float) -> int:
    """Rows of the trajectory CSV, refused before allocating beyond :data:`MAX_TRAJECTORY_ROWS`."""
    T = sample_period_s
    if not (_real(T) and np.isfinite(T) and T > 0):
        raise ConfigError("--sample-period-s", f"must be a finite number > 0 s, got {T!r}")
    if not (_real(duration_s) and np.isfinite(duration_s) and duration_s > 0):
        raise ConfigError("--duration-s", f"must be a finite number > 0 s, got {duration_s!r}")
    if T > duration_s:
        raise ConfigError("--sample-period-s", f"{T:.6g} s is longer than --duration-s {duration_s:.6g} s")
    rows = duration_s / T + 1
    if rows > MAX_TRAJECTORY_ROWS:
        raise ConfigError(
            "--duration-s",
            f"{duration_s:.4g} s at --sample-period-s {T:.4g} s is {rows:.3g} rows, more than "
            f"{MAX_TRAJECTORY_ROWS} (lengthen the sample period or shorten the duration)",
        )
    return math.ceil((duration_s + 0.5 * T) / T)  # the length of arange(0, duration + T / 2, T)


def write_trajectory(path: str | Path | None, traj, sample_period_s: float = 1e-3) -> str:
    """Write ``time_s, q*_rad, qd*_rad_s, qdd*_rad_s2`` from 0 to the duration; return the text."""
    rows = trajectory_rows(traj.duration_s, sample_period_s)
    t = np.arange(rows) * sample_period_s
    chunks = [traj.sample_many(c)[:3] for c in np.array_split(t, rows // 20_000 + 1)]
    q, qd, qdd = (np.vstack([c[k] for c in chunks]) for k in range(3))
    n = q.shape[1]
    cols = (
        ["time_s"]
        + [f"q{i + 1}_rad" for i in range(n)]
        + [f"qd{i + 1}_rad_s" for i in range(n)]
        + [f"qdd{i + 1}_rad_s2" for i in range(n)]
    )
    buf = io.StringIO()
    buf.write(",".join(cols) + "\n")
    np.savetxt(buf, np.hstack([t[:, None], q, qd, qdd]), fmt="%.12g", delimiter=",")
    text = buf.getvalue()
    if path is not None:
        from adaptarm.output.io import atomic_write_text

        atomic_write_text(Path(path), text)
    return text
