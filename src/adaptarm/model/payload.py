"""Payloads and the maps from unknown parameters to Pinocchio inertia parameters.

A payload is a rigid body fixed to the robot's tool frame. Pinocchio describes a body by the
10-vector of dynamic parameters

    pi = [m, m*c_x, m*c_y, m*c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]

with the inertia taken about the frame origin. The joint torques are linear in ``pi``, so an
unknown part of a payload is described by an affine map ``pi = pi0 + S @ theta``
(:class:`ParameterMap`). Three maps are provided:

* ``"mass"`` (p = 1): a point load of unknown mass at a known point of the tool frame;
* ``"mass_first_moment"`` (p = 4): unknown mass and first moment ``m*c``; the rotational
  inertia about the tool origin is held at its nominal value;
* ``"full"`` (p = 10): all ten parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError, check_array

__all__ = ["inertia_problem", "PARAMETERIZATIONS", "ParameterMap", "Payload", "transform_matrix"]

_TRIANGLE_TOL = 1e-9


def inertia_problem(inertia: np.ndarray, *, tol: float = _TRIANGLE_TOL) -> str | None:
    """Return why a 3x3 rotational inertia is not physical, or ``None`` if it is.

    Physical means symmetric, positive semidefinite and satisfying the triangle inequality on
    its principal moments (``I1 + I2 >= I3`` for every ordering).
    """
    inertia = np.asarray(inertia, dtype=float)
    scale = max(1.0, float(np.abs(inertia).max()))
    if not np.allclose(inertia, inertia.T, atol=tol * scale):
        return "inertia is not symmetric"
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] < -tol * scale:
        return f"inertia is not positive semidefinite (eigenvalue {eig[0]:.3g})"
    if eig[0] + eig[1] < eig[2] - tol * scale:
        return f"principal moments {eig[0]:.4g}, {eig[1]:.4g}, {eig[2]:.4g} violate the triangle inequality"
    return None


@dataclass(frozen=True)
class Payload:
    """A rigid payload fixed in the robot's tool frame.

    Parameters
    ----------
    mass_kg : float
        Mass, >= 0.
    com_m : array_like, shape (3,)
        Centre of mass in the tool frame [m].
    inertia_about_com_kgm2 : array_like, shape (3, 3)
        Rotational inertia about the centre of mass, tool-frame axes [kg m^2]. Must be
        physically consistent.
    """

    mass_kg: float
    com_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia_about_com_kgm2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))

    def __post_init__(self) -> None:
        mass = float(self.mass_kg)
        if not np.isfinite(mass) or mass < 0.0:
            raise ConfigError("payload.mass_kg", f"must be a finite number >= 0, got {mass}")
        com = check_array("payload.com_m", self.com_m, (3,))
        inertia = check_array("payload.inertia_about_com_kgm2", self.inertia_about_com_kgm2, (3, 3))
        problem = inertia_problem(inertia)
        if problem:
            raise ConfigError("payload.inertia_about_com_kgm2", problem)
        com.setflags(write=False)
        inertia.setflags(write=False)
        object.__setattr__(self, "mass_kg", mass)
        object.__setattr__(self, "com_m", com)
        object.__setattr__(self, "inertia_about_com_kgm2", inertia)

    @classmethod
    def point_mass(cls, mass_kg: float, com_m=(0.0, 0.0, 0.0)) -> Payload:
        """A point mass at ``com_m`` in the tool frame."""
        return cls(mass_kg, np.asarray(com_m, dtype=float), np.zeros((3, 3)))

    @classmethod
    def from_dynamic_parameters(cls, pi: np.ndarray) -> Payload:
        """Inverse of :meth:`dynamic_parameters`; validates the result."""
        pi = check_array("payload.dynamic_parameters", pi, (10,))
        mass = pi[0]
        if mass <= 0.0:
            if np.allclose(pi, 0.0):
                return cls(0.0)
            raise ConfigError("payload.mass_kg", f"must be > 0 for a non-zero body, got {mass}")
        com = pi[1:4] / mass
        i_origin = _sym_from_pin(pi[4:])
        i_com = i_origin - mass * (float(com @ com) * np.eye(3) - np.outer(com, com))
        return cls(mass, com, i_com)

    @property
    def inertia(self) -> pin.Inertia:
        """The payload as a :class:`pinocchio.Inertia` in the tool frame."""
        return pin.Inertia(self.mass_kg, np.array(self.com_m), np.array(self.inertia_about_com_kgm2))

    def dynamic_parameters(self) -> np.ndarray:
        """The 10-vector ``[m, m c, I_origin]`` in the tool frame (Pinocchio's order)."""
        return np.asarray(self.inertia.toDynamicParameters(), dtype=float)


def _sym_from_pin(v6: np.ndarray) -> np.ndarray:
    """3x3 symmetric matrix from Pinocchio's (xx, xy, yy, xz, yz, zz) order."""
    xx, xy, yy, xz, yz, zz = v6
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def _pin_from_sym(m: np.ndarray) -> np.ndarray:
    return np.array([m[0, 0], m[0, 1], m[1, 1], m[0, 2], m[1, 2], m[2, 2]])


def transform_matrix(placement: pin.SE3) -> np.ndarray:
    """10x10 matrix ``T`` with ``pi_parent = T @ pi_child`` for a body moved by ``placement``.

    The map ``X.act(inertia)`` is linear in the dynamic parameters. ``T`` is assembled from
    the closed form: ``m' = m``, ``h' = R h + m p`` and
    ``I' = R I R^T - S(p) S(R h) - S(R h + m p) S(p)``, where ``S`` is the skew matrix.
    """
    rot = np.asarray(placement.rotation)
    p = np.asarray(placement.translation)
    cols = []
    for i in range(10):
        e = np.zeros(10)
        e[i] = 1.0
        m, h, i_o = e[0], e[1:4], _sym_from_pin(e[4:])
        rh = rot @ h
        h_new = rh + m * p
        i_new = rot @ i_o @ rot.T - _skew(p) @ _skew(rh) - _skew(h_new) @ _skew(p)
        cols.append(np.concatenate([[m], h_new, _pin_from_sym(i_new)]))
    return np.column_stack(cols)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


PARAMETERIZATIONS = ("mass", "mass_first_moment", "full")
_FULL_NAMES = ("m_kg", "mcx_kgm", "mcy_kgm", "mcz_kgm", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


@dataclass(frozen=True)
class ParameterMap:
    """Affine map from unknown parameters ``theta`` (p,) to payload parameters ``pi`` (10,).

    ``pi = pi0 + S @ theta``, all in the tool frame.

    Use :meth:`for_kind` to build one of the standard maps.
    """

    kind: str
    names: tuple[str, ...]
    S: np.ndarray
    pi0: np.ndarray

    @property
    def p(self) -> int:
        """Number of unknown parameters."""
        return len(self.names)

    @classmethod
    def for_kind(
        cls,
        kind: str,
        *,
        point_m=(0.0, 0.0, 0.0),
        inertia_about_origin_kgm2=None,
    ) -> ParameterMap:
        """Build a standard map.

        Parameters
        ----------
        kind : {"mass", "mass_first_moment", "full"}
        point_m : array_like, shape (3,)
            For ``"mass"``: where the point load sits in the tool frame.
        inertia_about_origin_kgm2 : array_like (3, 3), optional
            For ``"mass_first_moment"``: the rotational inertia about the tool origin, held
            fixed (default: zero).
        """
        if kind == "mass":
            c = check_array("estimator.point_m", point_m, (3,))
            col = np.concatenate([[1.0], c, _pin_from_sym(float(c @ c) * np.eye(3) - np.outer(c, c))])
            return cls(kind, ("m_kg",), col[:, None], np.zeros(10))
        if kind == "mass_first_moment":
            s = np.zeros((10, 4))
            s[:4, :4] = np.eye(4)
            pi0 = np.zeros(10)
            if inertia_about_origin_kgm2 is not None:
                i_o = check_array("estimator.nominal_inertia_kgm2", inertia_about_origin_kgm2, (3, 3))
                pi0[4:] = _pin_from_sym(i_o)
            return cls(kind, _FULL_NAMES[:4], s, pi0)
        if kind == "full":
            return cls(kind, _FULL_NAMES, np.eye(10), np.zeros(10))
        raise ConfigError(
            "estimator.parameters",
            f"unknown parameterization {kind!r}; use one of {PARAMETERIZATIONS}",
        )

    def dynamic_parameters(self, theta: np.ndarray) -> np.ndarray:
        """``pi = pi0 + S theta``."""
        return self.pi0 + self.S @ np.asarray(theta, dtype=float)

    def theta_of(self, payload: Payload | None) -> np.ndarray:
        """The ``theta`` that best represents ``payload`` (exact when it lies in the map's range)."""
        pi = np.zeros(10) if payload is None else payload.dynamic_parameters()
        theta, *_ = np.linalg.lstsq(self.S, pi - self.pi0, rcond=None)
        return theta

    def payload(self, theta: np.ndarray) -> Payload:
        """The payload for ``theta``; raises :class:`ConfigError` if it is not physical."""
        return Payload.from_dynamic_parameters(self.dynamic_parameters(theta))
