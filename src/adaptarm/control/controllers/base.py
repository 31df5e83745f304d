"""The controller protocol and the small buffers it exchanges with the simulator.

Argument order is the same everywhere: ``(t, measurement, reference)``; joint vectors are 1-D
arrays of length n. A controller is a small object with explicit state:

* ``reset(t_s, measurement, sample_period_s)`` allocates its buffers and sets its state;
* ``step(t_s, measurement, reference) -> tau`` runs one sample and returns the torque (n,)
  that the simulator holds until the next sample (zero-order hold);
* ``signals`` maps names to arrays holding its current internal signals (adaptive gains,
  estimates, innovations). The simulator copies them every sample; the controller may
  overwrite them in place.

Estimating controllers also expose ``parameter_map`` (a :class:`~adaptarm.model.payload.ParameterMap`)
so that the simulator can log the true parameters beside ``signals["theta_hat"]``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.base.memo import memoized
from adaptarm.control.twin_state import TwinState
from adaptarm.model.payload import Payload

__all__ = [
    "bandwidth_gains",
    "Controller",
    "DEFAULT_BANDWIDTH_RAD_S",
    "DEFAULT_DAMPING_RATIO",
    "design_inertia",
    "FixedGainLaw",
    "gain_vector",
    "lightest_joint_inertias",
    "loop_gains",
    "model_text",
    "Measurement",
    "positive_gains",
    "ReferenceSample",
    "velocity_source",
    "VelocityFromPosition",
]


@dataclass
class Measurement:
    """What the controller sees at one sample.

    Attributes
    ----------
    q : ndarray, shape (n,)
        Measured joint positions [rad].
    qd : ndarray, shape (n,) or None
        Measured joint velocities [rad/s], or ``None`` when only positions are measured.
    torque_clipped : bool
        Whether the torque held since the previous sample was clipped at a limit
        (``simulation.torque_limits = "clip"``): the motion since then is not the one the
        controller commanded, so an estimator may skip this sample
        (``estimator.freeze_while_clipped``).
    """

    q: np.ndarray
    qd: np.ndarray | None = None
    torque_clipped: bool = False


@dataclass
class ReferenceSample:
    """The reference at one sample: position, velocity, acceleration and command ``r``."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    r: np.ndarray


@runtime_checkable
class Controller(Protocol):
    """What the simulator needs from a controller."""

    name: str
    signals: dict[str, np.ndarray]

    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None: ...

    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray: ...


class VelocityFromPosition(TwinState):
    """Velocity from sampled positions: backward difference through a first-order low-pass.

    Used by controllers that need ``qd`` when only positions are measured. The filter is
    ``v_k = a v_{k-1} + (1 - a) (q_k - q_{k-1}) / T`` with ``a = exp(-2 pi f_c T)``.

    Parameters
    ----------
    cutoff_hz : float
        Low-pass cut-off frequency.
    """

    NATIVE_STATE = ("q_prev", "v")  # the filter's state (TwinState)

    def __init__(self, cutoff_hz: float = 50.0) -> None:
        if not cutoff_hz > 0:
            raise ConfigError("controller.velocity_filter_cutoff_hz", f"must be > 0, got {cutoff_hz}")
        self.cutoff_hz = float(cutoff_hz)

    def reset(self, q: np.ndarray, sample_period_s: float) -> None:
        self.T = sample_period_s
        self.alpha = float(np.exp(-2 * np.pi * self.cutoff_hz * sample_period_s))
        self.q_prev = np.array(q, dtype=float)
        self.v = np.zeros_like(self.q_prev)

    def update(self, q: np.ndarray) -> np.ndarray:
        a = self.alpha
        self.v *= a
        self.v += (1.0 - a) / self.T * (q - self.q_prev)
        self.q_prev[:] = q
        return self.v


def velocity_source(measurement: Measurement, estimator: VelocityFromPosition) -> np.ndarray:
    """Measured velocity if present, else the filtered difference of positions."""
    if measurement.qd is not None:
        return measurement.qd
    return estimator.update(measurement.q)


def gain_vector(
    field: str, value, n: int, *, strict: bool = True, max_value: float = float("inf")
) -> np.ndarray:
    """Gains as a length-n array: > 0 (``strict``) or >= 0, finite, at most ``max_value``; else a clear error."""
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(field, f"expected a number or {n} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, "contains a non-finite value")
    if strict and np.any(arr <= 0):
        raise ConfigError(
            field, f"must be > 0 (a non-positive gain makes the loop unstable), got {arr.tolist()}"
        )
    if not strict and np.any(arr < 0):
        raise ConfigError(field, f"must be >= 0, got {arr.tolist()}")
    if np.any(arr > max_value):
        raise ConfigError(field, f"must be <= {max_value:g}, got {arr.tolist()}")
    return arr


def positive_gains(field: str, value, n: int) -> np.ndarray:
    """Gains as a length-n array of positive numbers, or a clear error."""
    return gain_vector(field, value, n)


# ---------------------------------------------------------------------------- loop-bandwidth gains
DEFAULT_BANDWIDTH_RAD_S = 20.0
DEFAULT_DAMPING_RATIO = 1.0


# The sampled loop's derivative term keeps ``kd h / m_eff <= 1/2`` at no load: a quarter of the
# stability limit 2 of a damper held over one sample (``v_k+1 = (1 - kd h / m) v_k``).
SAMPLED_DAMPING_LIMIT = 0.5


def _design_pose(robot, q_design_rad=None) -> np.ndarray:
    if q_design_rad is None:
        q_design_rad = robot.poses.get("design", robot.home_pose)
    return robot.check_configuration("controller.q_design_deg", q_design_rad)


def design_inertia(robot, q_design_rad=None, load_kg: float = 0.0) -> np.ndarray:
    """``diag M(q_design)`` of the bare robot (rotor inertia included), shape (n,) [kg m^2 or kg].

    ``load_kg`` puts a point load at the tool frame's origin (the design load of a fixed model).
    Default design pose: ``robot.poses["design"]`` if present, else the robot's home pose.
    """
    q = _design_pose(robot, q_design_rad)
    bare = robot.with_payload(None)
    if load_kg > 0.0:
        bare = bare.with_payload(Payload.point_mass(load_kg))
    return np.diag(bare.mass_matrix(q)).copy()


_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79, 83, 89)
_SPREAD_POSES = 64


@functools.cache
def _halton(count: int, dims: int) -> np.ndarray:
    """The first ``count`` points of the Halton sequence in ``[0, 1)^dims`` (no random draw)."""
    out = np.empty((count, dims))
    for d in range(dims):
        base = _PRIMES[d % len(_PRIMES)]
        for i in range(count):
            f, r, k = 1.0, 0.0, i + 1
            while k:
                f /= base
                r += f * (k % base)
                k //= base
            out[i, d] = r
    out.setflags(write=False)
    return out


def lightest_joint_inertias(robot, q_design_rad: np.ndarray) -> np.ndarray:
    """``min_q 1 / (M^-1(q))_ii`` over ``q_design`` and 64 Halton poses in the joint range [kg m^2].

    The inertia joint ``i`` feels with every other joint free, at its lightest over the
    workspace: what a sampled derivative gain must be stable against (no random draw: the poses
    are a fixed low-discrepancy set, the joint range clipped to +-pi). ``M`` is Pinocchio's CRBA
    with one ``Data`` (rotor inertia included, as in :meth:`Robot.mass_matrix`).
    """
    lim = np.clip(np.asarray(robot.position_limits_rad, float), -np.pi, np.pi)
    poses = lim[:, 0] + _halton(_SPREAD_POSES, robot.n) * (lim[:, 1] - lim[:, 0])
    model = robot.model
    data = model.createData()
    m_eff = np.full(robot.n, np.inf)
    for q in (np.asarray(q_design_rad, float), *poses):
        m = pin.crba(model, data, q)  # upper triangle (computeMinverse refuses mimic joints)
        np.minimum(m_eff, 1.0 / np.diag(np.linalg.inv(np.triu(m) + np.triu(m, 1).T)), out=m_eff)
    return m_eff


def model_text(model: pin.Model) -> str:
    """``model.saveToString()``, once per model in a sweep worker (:mod:`adaptarm.base.memo`)."""
    return memoized("model_text", (model,), (), model.saveToString)


def _design_inertias(robot, q: np.ndarray, load_kg: float, sampled: bool) -> tuple[np.ndarray, ...]:
    """What :func:`bandwidth_gains` takes from the robot at the design pose ``q`` (read-only arrays):
    ``diag M`` of the bare robot with the design load (:func:`design_inertia`), ``diag M_hat``
    of the controller's model, and (``sampled``) :func:`lightest_joint_inertias` (else ``None``)."""
    out = (
        design_inertia(robot, q, load_kg),
        np.diag(robot.mass_matrix(q)).copy(),
        lightest_joint_inertias(robot, q) if sampled else None,
    )
    for a in out:
        if a is not None:
            a.setflags(write=False)
    return out


def _sampled_cap(kd: np.ndarray, kp: np.ndarray, kd_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``kd`` capped at ``kd_max``, and ``kp`` scaled by the square of the cut (same damping ratio)."""
    scale = np.minimum(1.0, kd_max / kd)
    return kd * scale, kp * scale * scale


def bandwidth_gains(
    robot,
    bandwidth_rad_s=None,
    damping_ratio=None,
    q_design_rad=None,
    *,
    design_load_kg: float = 0.0,
    sample_period_s: float | None = None,
) -> dict[str, np.ndarray]:
    """Physical gains of every controller from a loop bandwidth ``w`` and damping ratio ``zeta``.

    Per joint ``i``, with ``m_i = M_ii(q_design)`` of the bare robot carrying ``design_load_kg``
    at the tool frame (0 for the laws whose model adapts to the payload) and
    ``r_i = max(m_i / M_hat_ii(q_design), 1)`` against the controller's own model ``M_hat``:

    * normalised loops (computed torque, Egeland, Craig-Hsu-Sastry, whose ``u`` is an
      acceleration): ``kp = w^2 r`` [1/s^2], ``kd = 2 zeta w r`` [1/s], so that the torque
      stiffness ``M_hat_ii kp`` is ``w^2 m_i`` (``r = 1`` when the model is the design);
    * PD + gravity (a torque): ``Kp_i = w^2 m_i`` [N m/rad], ``Kd_i = 2 zeta w m_i`` [N m s/rad];
    * Slotine-Li, whose ideal error dynamics ``(m_i s + K_D,i)(s + Lambda_i) e = 0`` have two real
      poles: ``Lambda_i = w (zeta - sqrt(zeta^2 - 1))``, ``K_D,i = w (zeta + sqrt(zeta^2 - 1)) m_i``,
      so that the product of the poles is ``w^2`` and their sum ``2 zeta w`` (needs ``zeta >= 1``;
      ``zeta = 1`` gives ``Lambda = w`` and ``K_D = w m_i``);
    * Craig-Hsu-Sastry's filtered-error weight ``psi = w``.

    A design load makes the loop's bandwidth ``w`` at that load and higher when lighter. With
    ``sample_period_s = h`` given, every derivative gain is capped so that the unloaded sampled
    loop keeps ``kd h / m_eff <= 1/2`` (:data:`SAMPLED_DAMPING_LIMIT`; ``m_eff,i = 1 / (M_hat^-1)_ii``,
    the inertia joint ``i`` feels with the others free, at its lightest over the workspace
    (:func:`lightest_joint_inertias`), and 1 for a normalised loop), and the
    position gain is cut by the square of the same factor (the damping ratio is kept).

    Returns
    -------
    dict
        ``kp_per_s2``, ``kd_per_s``, ``kp_Nm_per_rad``, ``kd_Nms_per_rad``, ``lambda_per_s``,
        ``slotine_kd_Nms_per_rad``, ``slotine_lambda_per_s`` and ``inertia`` (all shape (n,)).
    """
    n = robot.n
    w = gain_vector(
        "controller.bandwidth_rad_s",
        DEFAULT_BANDWIDTH_RAD_S if bandwidth_rad_s is None else bandwidth_rad_s,
        n,
        max_value=1e4,
    )
    z = gain_vector(
        "controller.damping_ratio",
        DEFAULT_DAMPING_RATIO if damping_ratio is None else damping_ratio,
        n,
        max_value=1e3,
    )
    q = _design_pose(robot, q_design_rad)
    sampled = sample_period_s is not None
    m, model_diag, m_eff = memoized(  # a sweep worker's runs share the robot (adaptarm.base.memo)
        "design_inertias",
        (robot,),
        (q.tobytes(), float(design_load_kg), sampled),
        lambda: _design_inertias(robot, q, design_load_kg, sampled),
    )
    r = np.maximum(m / model_diag, 1.0)
    root = np.sqrt(np.maximum(z * z - 1.0, 0.0))
    kp, kd = w * w * r, 2.0 * z * w * r
    kp_t, kd_t = w * w * m, 2.0 * z * w * m
    slotine_kd = w * (z + root) * m
    if sampled:
        kd, kp = _sampled_cap(kd, kp, np.full(n, SAMPLED_DAMPING_LIMIT / sample_period_s))
        kd_t, kp_t = _sampled_cap(kd_t, kp_t, SAMPLED_DAMPING_LIMIT * m_eff / sample_period_s)
        slotine_kd = np.minimum(slotine_kd, SAMPLED_DAMPING_LIMIT * m_eff / sample_period_s)
    return {
        "kp_per_s2": kp,
        "kd_per_s": kd,
        "kp_Nm_per_rad": kp_t,
        "kd_Nms_per_rad": kd_t,
        "lambda_per_s": w.copy(),
        "slotine_lambda_per_s": w * (z - root),
        "slotine_kd_Nms_per_rad": slotine_kd,
        "inertia": m.copy(),
        "damping_ratio": z,
    }


def loop_gains(
    robot, given: dict, bandwidth_rad_s, damping_ratio, q_design_rad, **design
) -> dict[str, np.ndarray]:
    """Each gain of ``given`` (name -> value or ``None``) as a positive length-n vector.

    Gains left ``None`` follow from the loop bandwidth (:func:`bandwidth_gains`, which takes
    ``design``: ``design_load_kg`` and ``sample_period_s``).
    """
    if any(v is None for v in given.values()):
        g = bandwidth_gains(robot, bandwidth_rad_s, damping_ratio, q_design_rad, **design)
        given = {k: g[k] if v is None else v for k, v in given.items()}
    return {k: positive_gains(f"controller.{k}", v, robot.n) for k, v in given.items()}


class FixedGainLaw(TwinState):
    """The construction shared by the fixed-gain joint-space laws (computed torque, PD + gravity).

    A subclass names its position and velocity gains in ``GAIN_KEYS`` and its default ``name``
    in ``DEFAULT_NAME``; the constructor takes those two gains as keywords. Its state
    (:class:`~adaptarm.control.twin_state.TwinState`) is the velocity filter's and the buffer
    named in ``NATIVE_STATE``.

    Parameters
    ----------
    model_robot : Robot
        The controller's model of the arm.
    name : str, optional
        Label in results and leaderboards (default ``DEFAULT_NAME``).
    velocity_filter_cutoff_hz : float
        Velocity from positions when velocities are not measured (:class:`VelocityFromPosition`).
    bandwidth_rad_s, damping_ratio : float or (n,), optional
        Loop-bandwidth form: a gain left as ``None`` follows from them
        (:func:`bandwidth_gains`; defaults 20 rad/s and 1).
    q_design_rad : (n,), optional
        Pose whose inertia ``M_ii`` scales torque gains (default: the robot's home pose).
    design_load_kg : float
        Point load at the tool frame the loop is designed to carry at ``bandwidth_rad_s``
        (default 0: the model's own inertia).
    sample_period_s : float, optional
        Caps the derivative gain of the unloaded sampled loop (:func:`bandwidth_gains`).
    **gains : float or (n,)
        The two gains of ``GAIN_KEYS``, each > 0 (``None`` or absent: from the bandwidth).
    """

    GAIN_KEYS: ClassVar[tuple[str, str]]
    DEFAULT_NAME: ClassVar[str]

    def __init__(
        self,
        model_robot,
        *,
        name: str | None = None,
        velocity_filter_cutoff_hz: float = 50.0,
        bandwidth_rad_s=None,
        damping_ratio=None,
        q_design_rad=None,
        design_load_kg: float = 0.0,
        sample_period_s: float | None = None,
        **gains,
    ) -> None:
        unknown = sorted(set(gains) - set(self.GAIN_KEYS))
        if unknown:
            raise TypeError(f"{type(self).__name__}: unknown gains {unknown}; its gains are {self.GAIN_KEYS}")
        self.robot = model_robot
        self.name = name or self.DEFAULT_NAME
        given = {k: gains.get(k) for k in self.GAIN_KEYS}
        g = loop_gains(
            model_robot,
            given,
            bandwidth_rad_s,
            damping_ratio,
            q_design_rad,
            design_load_kg=design_load_kg,
            sample_period_s=sample_period_s,
        )
        self.kp, self.kd = (g[k] for k in self.GAIN_KEYS)
        self.velocity_filter = VelocityFromPosition(velocity_filter_cutoff_hz)
        self.signals: dict[str, np.ndarray] = {}

    def native_state_names(self) -> tuple[str, ...]:
        """The velocity filter's state and the law's own (``NATIVE_STATE``)."""
        return self.nested_state_names("velocity_filter") + self.NATIVE_STATE

    def native_args(self) -> dict:
        """The keyword arguments of the C++ twin (``adaptarm_native.<class name>``, a ``FixedGainLaw``
        of ``cpp/include/adaptarm/core.hpp``): the model as a text archive, the two gains, the filter."""
        kp_key, kd_key = self.GAIN_KEYS
        return {
            "model": model_text(self.robot.model),
            kp_key: self.kp,
            kd_key: self.kd,
            "velocity_filter_cutoff_hz": float(self.velocity_filter.cutoff_hz),
            "name": self.name,
        }

    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float) -> None:
        """Pinocchio data for the model, the velocity filter, and the output buffer ``tau``."""
        self.model = self.robot.model
        self.data = self.model.createData()
        self.tau = np.zeros(self.robot.n)
        self.velocity_filter.reset(measurement.q, sample_period_s)
