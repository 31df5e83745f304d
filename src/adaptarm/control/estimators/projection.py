"""The one physical-consistency projection that every estimator can apply to its ``theta``.

The payload parameters are physical when the mass is >= 0 and the rotational inertia about
the centre of mass is positive semidefinite and obeys the triangle inequality
(:func:`adaptarm.model.payload.inertia_problem`). The projection is the smallest change that
restores this for the parameterisation at hand:

* ``mass`` (p = 1) and ``mass_first_moment`` (p = 4): the mass is clipped at 0 (the first
  moment is free: the rotational inertia about the tool origin is a known constant);
* ``full`` (p = 10): the mass is clipped at 0 and, when the inertia about the centre of mass
  is not physical, its eigenvalues are clipped at 0 and the largest lowered to the sum of the
  other two (a projection in the eigenbasis), and the first moment is kept.
"""

from __future__ import annotations

import numpy as np

from adaptarm.model.payload import ParameterMap, inertia_problem

__all__ = ["DEFAULT_GAIN_LENGTH_M", "PhysicalProjection", "unit_scaled_gain"]

DEFAULT_GAIN_LENGTH_M = 0.1  # the payload size that makes one scalar gain consistent across units


def unit_scaled_gain(gamma, parameter_map: ParameterMap, length_m: float | None = DEFAULT_GAIN_LENGTH_M):
    """A scalar adaptation gain in consistent units: ``gamma * diag(1, l^2 1_3, l^4 1_6)``.

    The parameters are in kg, kg m and kg m^2. One number for all of them makes a first moment
    in kg m and an inertia in kg m^2 adapt as fast as the mass in kg: by the inertia of a
    kilogram a metre away per kilogram learned, a hundred times the last link's own inertia on
    a light wrist (iiwa14: 0.001 kg m^2). In a sampled loop the model's ``M_hat Lambda`` then
    exceeds ``2 M / T`` within milliseconds and the arm diverges (issue 23). With the length
    ``l`` (a payload of that size: ``m c ~ m l``, ``I ~ m l^2``) every parameter moves at the rate
    its own scale implies: the gain of ``theta / scale`` is ``gamma``. A vector or matrix gain,
    the mass-only map, or ``length_m = None`` leave ``gamma`` as it is.
    """
    if length_m is None or np.ndim(gamma) != 0 or parameter_map.kind == "mass":
        return gamma
    out = [
        1.0 if n == "m_kg" else length_m**2 if n.startswith("mc") else length_m**4
        for n in parameter_map.names
    ]
    return float(gamma) * np.array(out)


class PhysicalProjection:
    """Project ``theta`` (in place) onto the physically consistent set of ``parameter_map``."""

    def __init__(self, parameter_map: ParameterMap) -> None:
        self.parameter_map = parameter_map
        self.kind = parameter_map.kind

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        if theta[0] < 0.0:
            theta[0] = 0.0
        if self.kind == "full":
            self._project_inertia(theta)
        return theta

    @staticmethod
    def _project_inertia(theta: np.ndarray) -> None:
        # pi = [m, mc, Ixx, Ixy, Iyy, Ixz, Iyz, Izz] about the tool origin (Pinocchio's order).
        m = theta[0]
        c = theta[1:4] / m if m > 1e-12 else np.zeros(3)
        ixx, ixy, iyy, ixz, iyz, izz = theta[4:10]
        i_o = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        skew = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
        i_c = i_o + m * skew @ skew  # parallel axis: I_o = I_c - m [c]x [c]x
        if inertia_problem(i_c) is None:
            return
        w, v = np.linalg.eigh(0.5 * (i_c + i_c.T))
        w = np.maximum(w, 0.0)
        w[2] = min(w[2], w[0] + w[1])
        i_o = v @ np.diag(w) @ v.T - m * skew @ skew
        theta[4:10] = [i_o[0, 0], i_o[0, 1], i_o[1, 1], i_o[0, 2], i_o[1, 2], i_o[2, 2]]
