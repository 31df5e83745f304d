"""The immutable :class:`Robot`: a Pinocchio model plus what a controller needs to know.

A ``Robot`` never changes after construction. :meth:`Robot.with_payload` returns a new robot
whose tool body carries the payload; the original is untouched. The convenience methods
(:meth:`Robot.mass_matrix`, ...) allocate a fresh ``pinocchio.Data`` per call: they are for
scripts and tests. Hot paths (controllers, the simulator) keep their own ``Data``.
"""

from __future__ import annotations

import copy
import dataclasses
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.model.payload import Payload, inertia_problem, transform_matrix
from adaptarm.model.robots.friction import DEFAULT_COULOMB_SMOOTHING_RAD_S, FrictionModel

__all__ = ["check_link_inertias", "MAX_COORDINATES", "mimic_forward_dynamics", "Robot"]

MAX_COORDINATES = 64  # a pinocchio.Data holds four nv^3 tensors: 8 MiB at 64, 32 GiB at 1000


def _frozen(a, dtype=float) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Robot:
    """An immutable serial manipulator.

    Parameters
    ----------
    name : str
        Identifier, e.g. ``"puma600"``.
    model : pinocchio.Model
        Rigid-body model *including* the payload, if any. Treat it as read-only.
    tool_joint_id : int
        Pinocchio joint index of the body the tool (and payload) is attached to.
    tool_placement : pinocchio.SE3
        Tool frame relative to that joint's frame.
    position_limits_rad : ndarray, shape (n, 2)
        Lower and upper joint limits [rad].
    torque_limits_Nm : ndarray, shape (n,)
        Symmetric actuator torque limits [N m].
    poses : Mapping[str, ndarray]
        Named joint configurations [rad].
    viscous_friction_Nms : ndarray, shape (n,)
        Joint-side viscous friction [N m s/rad]; used by the plant only if ``friction``.
    coulomb_friction_Nm : ndarray, shape (n,)
        Joint-side Coulomb friction [N m]; used by the plant only if ``friction``.
    friction : bool
        Whether the plant applies the friction model.
    friction_model : FrictionModel, optional
        The friction law (default: viscous plus Coulomb from the two arrays above, smoothed
        as ``Fc tanh(qd / 1e-3)``). Given, it replaces the two arrays.
    rated_payload_kg : float
        The manufacturer's rated load, used by comparisons.
    payload : Payload or None
        The payload currently carried.
    description : str
        One line for ``adaptarm robots``.
    source : str
        Where the model comes from (file or publication), for ``adaptarm robots``/``inspect``.
    drive : mapping
        Sensor side of the drives, from the robot file: ``torque_scale`` (per joint, applied to
        logged torques) and ``torque_constant_Nm_per_A`` (logged motor currents to joint torque).
    """

    name: str
    model: pin.Model
    tool_joint_id: int
    tool_placement: pin.SE3
    position_limits_rad: np.ndarray
    torque_limits_Nm: np.ndarray
    poses: Mapping[str, np.ndarray] = field(default_factory=dict)
    viscous_friction_Nms: np.ndarray | None = None
    coulomb_friction_Nm: np.ndarray | None = None
    friction: bool = False
    rated_payload_kg: float = 0.0
    payload: Payload | None = None
    description: str = ""
    friction_model: FrictionModel | None = None
    source: str = ""
    _bare_model: pin.Model | None = field(default=None, repr=False)
    drive: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.model.nv
        if n > MAX_COORDINATES:
            gib = 4 * 8 * n**3 / 2**30
            raise ConfigError(
                "robot",
                f"{self.name or 'the model'} has {n} joint coordinates; adaptarm simulates arms of at most "
                f"{MAX_COORDINATES} (each pinocchio.Data would hold {gib:.3g} GiB of nv^3 tensors); "
                "`adaptarm inspect` reads any size",
            )
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nq != jm.nv or jm.nv > 1:
                raise ConfigError(
                    "robot.model",
                    f"joint {self.model.names[j]!r} ({jm.shortname()}) has {jm.nq} position and {jm.nv} "
                    "velocity coordinates; only revolute, continuous and prismatic joints are supported",
                )
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        lim = _frozen(self.position_limits_rad)
        if lim.shape != (n, 2) or np.any(lim[:, 0] > lim[:, 1]) or np.any(np.isnan(lim)):
            raise ConfigError("robot.position_limits_rad", f"expected {n}x2 with lower <= upper")
        set_("position_limits_rad", lim)
        tl = _frozen(self.torque_limits_Nm)
        if tl.shape != (n,) or np.any(tl <= 0):
            raise ConfigError("robot.torque_limits_Nm", f"expected {n} positive values")
        set_("torque_limits_Nm", tl)
        fm = self.friction_model
        if fm is None:
            visc = np.zeros(n) if self.viscous_friction_Nms is None else self.viscous_friction_Nms
            coul = np.zeros(n) if self.coulomb_friction_Nm is None else self.coulomb_friction_Nm
            if np.any(np.asarray(visc) != 0) or np.any(np.asarray(coul) != 0):
                fm = FrictionModel.create(
                    "viscous_coulomb",
                    n,
                    viscous_Nms_per_rad=visc,
                    coulomb_Nm=coul,
                    coulomb_smoothing_rad_s=DEFAULT_COULOMB_SMOOTHING_RAD_S,
                )
            else:
                fm = FrictionModel.none(n)
        if fm.n != n:
            raise ConfigError("robot.friction", f"the friction model has {fm.n} joints, the robot {n}")
        set_("friction_model", fm)
        set_("viscous_friction_Nms", _frozen(fm.viscous_Nms_per_rad))
        set_("coulomb_friction_Nm", _frozen(fm.coulomb_Nm))
        set_("poses", MappingProxyType({k: _frozen(v) for k, v in self.poses.items()}))
        if self._bare_model is None:
            set_("_bare_model", self.model)

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of joints."""
        return self.model.nv

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the independent joints (one per velocity coordinate), base to tip."""
        m = self.model
        return tuple(m.names[j] for j in range(1, m.njoints) if m.joints[j].nv > 0)

    @property
    def joint_kinds(self) -> tuple[str, ...]:
        """``"revolute"`` or ``"prismatic"`` per independent joint."""
        m = self.model
        return tuple(
            "prismatic" if "JointModelP" in m.joints[j].shortname() else "revolute"
            for j in range(1, m.njoints)
            if m.joints[j].nv > 0
        )

    @property
    def prismatic(self) -> np.ndarray:
        """Boolean mask of the prismatic joints, shape (n,)."""
        return np.array([k == "prismatic" for k in self.joint_kinds], dtype=bool)

    @property
    def has_mimic(self) -> bool:
        """Whether the model has mimic joints (Pinocchio's ABA and regressor do not support them)."""
        m = self.model
        return any(m.joints[j].nv == 0 for j in range(1, m.njoints))

    @property
    def gravity_m_s2(self) -> float:
        """Magnitude of the model's gravity vector [m/s^2]."""
        return float(np.linalg.norm(self.model.gravity.linear))

    @property
    def home_pose(self) -> np.ndarray:
        """The first named pose (``home``, ``start`` or ``zero`` when present)."""
        for key in ("home", "start", "zero"):
            if key in self.poses:
                return np.array(self.poses[key])
        return np.array(next(iter(self.poses.values()))) if self.poses else np.zeros(self.n)

    @property
    def bare_model(self) -> pin.Model:
        """The model without any payload."""
        return self._bare_model

    @property
    def payload_transform(self) -> np.ndarray:
        """10x10 map from tool-frame payload parameters to tool-joint-frame parameters."""
        return transform_matrix(self.tool_placement)

    # ------------------------------------------------------------------ payloads
    def with_payload(self, payload: Payload | None) -> Robot:
        """A new robot carrying ``payload`` at the tool (``None`` removes it).

        Only the model's tool body and ``payload`` change: the other fields, checked when this
        robot was made, are shared (they are immutable), not checked again.
        """
        model = pin.Model(self._bare_model)
        if payload is not None and payload.mass_kg > 0.0:
            j = self.tool_joint_id
            model.inertias[j] = model.inertias[j] + self.tool_placement.act(payload.inertia)
        out = copy.copy(self)
        object.__setattr__(out, "model", model)
        object.__setattr__(out, "payload", payload)
        return out

    def __deepcopy__(self, memo: dict) -> Robot:
        """A Robot is immutable (``with_payload`` and ``with_gravity`` return new ones): shared, not copied."""
        return self

    def with_gravity(self, gravity_m_s2: float) -> Robot:
        """A new robot under gravity ``gravity_m_s2`` along ``-z`` of the world (payload kept)."""
        g = float(gravity_m_s2)
        if not (np.isfinite(g) and g >= 0):
            raise ConfigError("robot.gravity_m_s2", f"must be a finite number >= 0, got {gravity_m_s2}")
        bare = pin.Model(self._bare_model)
        bare.gravity = pin.Motion(np.array([0.0, 0.0, -g]), np.zeros(3))
        return dataclasses.replace(self, model=bare, _bare_model=bare).with_payload(self.payload)

    # ------------------------------------------------------------------ dynamics
    def _data(self) -> pin.Data:
        return self.model.createData()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix M(q), shape (n, n), including rotor inertia."""
        m = pin.crba(self.model, self._data(), np.asarray(q, dtype=float))
        return np.triu(m) + np.triu(m, 1).T

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Torque that holds the arm still at ``q`` against gravity, shape (n,) [N m]."""
        return pin.computeGeneralizedGravity(self.model, self._data(), np.asarray(q, dtype=float)).copy()

    def inverse_dynamics(self, q, qd, qdd, *, friction: bool = False) -> np.ndarray:
        """Torque giving acceleration ``qdd`` at ``(q, qd)`` (RNEA).

        With ``friction=True`` the friction model's ``tau_f(qd)`` is added (whatever
        ``self.friction`` says): the motor torque of a real arm.
        """
        f = lambda a: np.asarray(a, dtype=float)  # noqa: E731
        tau = pin.rnea(self.model, self._data(), f(q), f(qd), f(qdd)).copy()
        if friction:
            tau += self.friction_model.torque(f(qd))
        return tau

    def friction_torque(self, qd: np.ndarray) -> np.ndarray:
        """Friction torque acting on the joints at velocity ``qd`` (zero unless ``friction``).

        This is ``-tau_f(qd)`` of :class:`~adaptarm.model.robots.friction.FrictionModel`: it opposes
        the motion.
        """
        if not self.friction:
            return np.zeros(self.n)
        return -self.friction_model.torque(np.asarray(qd, dtype=float))

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """Acceleration under torque ``tau`` (ABA), friction included if enabled."""
        f = lambda a: np.asarray(a, dtype=float)  # noqa: E731
        tau = f(tau) + self.friction_torque(qd)
        if self.has_mimic:
            return mimic_forward_dynamics(self.model, self._data(), f(q), f(qd), tau)
        return pin.aba(self.model, self._data(), f(q), f(qd), tau).copy()

    def energy(self, q, qd) -> float:
        """Kinetic plus potential energy [J]."""
        data = self._data()
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        kin = pin.computeKineticEnergy(self.model, data, q, qd)
        pot = pin.computePotentialEnergy(self.model, data, q)
        return float(kin + pot)

    def tool_pose(self, q: np.ndarray) -> pin.SE3:
        """Pose of the tool frame in the world frame."""
        data = self._data()
        pin.forwardKinematics(self.model, data, np.asarray(q, dtype=float))
        return data.oMi[self.tool_joint_id] * self.tool_placement

    def tool_position(self, q: np.ndarray) -> np.ndarray:
        """Position of the tool point in the world frame, shape (3,) [m]."""
        return np.array(self.tool_pose(q).translation)

    def tool_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian of the tool point's world position, shape (3, n)."""
        data = self._data()
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, data, q)
        j = self.tool_joint_id
        jac = pin.getJointJacobian(self.model, data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        offset = data.oMi[j].rotation @ self.tool_placement.translation  # joint origin -> tool, world axes
        return jac[:3] - _skew(offset) @ jac[3:]

    def check_configuration(self, field_name: str, q: np.ndarray) -> np.ndarray:
        """Validate a joint vector's shape, finiteness and limits; return it as an array."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ConfigError(field_name, f"expected {self.n} joint values, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ConfigError(field_name, "contains a non-finite value")
        lo, hi = self.position_limits_rad[:, 0], self.position_limits_rad[:, 1]
        bad = np.flatnonzero((q < lo - 1e-9) | (q > hi + 1e-9))
        if bad.size:
            i = int(bad[0])
            name = self.joint_names[i]
            if self.joint_kinds[i] == "prismatic":
                where = f"{q[i]:.4g} m is outside its limits [{lo[i]:.4g}, {hi[i]:.4g}] m"
            else:
                deg = float(q[i]) * (180.0 / np.pi) if abs(q[i]) < 3e306 else float(q[i])
                unit = "deg" if abs(q[i]) < 3e306 else "rad"
                where = (
                    f"{deg:.2f} {unit} is outside its limits "
                    f"[{np.degrees(lo[i]):.1f}, {np.degrees(hi[i]):.1f}] deg"
                )
            raise ConfigError(field_name, f"joint {i + 1} ({name}) at {where}")
        return q


def mimic_forward_dynamics(model: pin.Model, data: pin.Data, q, v, tau) -> np.ndarray:
    """``M(q)^-1 (tau - h(q, v))`` from CRBA and RNEA, for models with mimic joints.

    Pinocchio 4.1's ABA and Cholesky refuse mimic joints; CRBA and the nonlinear effects
    support them (the mimic joint's motion is folded into its primary's coordinate).
    """
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    return np.linalg.solve(m, tau - pin.nonLinearEffects(model, data, q, v))


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def check_link_inertias(model: pin.Model, name: str) -> None:
    """Warn (not fail) for robot links whose published inertia is not physical."""
    for j in range(1, model.njoints):
        problem = inertia_problem(np.asarray(model.inertias[j].inertia), tol=1e-9)
        if problem:
            warnings.warn(f"{name}: link {j} {problem} (published value kept)", stacklevel=3)
