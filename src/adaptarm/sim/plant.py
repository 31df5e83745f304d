"""The continuous-time plant: classical RK4 on Pinocchio's forward dynamics, one Data per stage."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots import Robot
from adaptarm.model.robots.robot import mimic_forward_dynamics

__all__ = ["FRICTION_KINDS", "friction_step_limit_s", "native_plant_args", "Plant", "check_friction_step"]

FRICTION_KINDS = ("none", "viscous_coulomb", "sigmoid")  # the friction models of the native plant, by kind


class Plant:
    """RK4 integrator for one robot; owns one ``pinocchio.Data`` per RK4 stage and scratch buffers.

    With a Data per stage the four ABA results stay valid without copies.
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self._datas = [robot.model.createData() for _ in range(4)]
        n = robot.n
        self._friction = robot.friction and robot.friction_model.active
        self._friction_torque = robot.friction_model.torque
        self._tau = np.zeros(n)
        self._mimic = robot.has_mimic
        self._q = np.zeros(n)
        self._v = [np.zeros(n) for _ in range(3)]

    def native_args(self) -> dict:
        """The keyword arguments of the C++ twin ``adaptarm_native.Plant`` (:func:`native_plant_args`)."""
        return native_plant_args(self.robot)

    def acceleration(self, q, v, tau, stage: int = 0) -> np.ndarray:
        """qdd = ABA(q, v, tau + friction(v)); a view into the stage's Data."""
        data = self._datas[stage]
        if self._friction:
            t = self._friction_torque(v, out=self._tau)
            np.subtract(tau, t, out=t)
            tau = t
        if self._mimic:  # ABA does not support mimic joints
            return mimic_forward_dynamics(self.model, data, q, v, tau)
        return pin.aba(self.model, data, q, v, tau)

    def rk4(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float) -> None:
        """Advance ``(q, v)`` in place by one classical RK4 step of length ``h`` with ``tau`` held."""
        acc = self.acceleration
        qt = self._q
        v2, v3, v4 = self._v
        hh = 0.5 * h
        a1 = acc(q, v, tau, 0)
        np.multiply(v, hh, out=qt)
        qt += q
        np.multiply(a1, hh, out=v2)
        v2 += v
        a2 = acc(qt, v2, tau, 1)
        np.multiply(v2, hh, out=qt)
        qt += q
        np.multiply(a2, hh, out=v3)
        v3 += v
        a3 = acc(qt, v3, tau, 2)
        np.multiply(v3, h, out=qt)
        qt += q
        np.multiply(a3, h, out=v4)
        v4 += v
        a4 = acc(qt, v4, tau, 3)
        # q += h/6 (v + 2 v2 + 2 v3 + v4);  v += h/6 (a1 + 2 a2 + 2 a3 + a4)
        v2 += v3
        v2 *= 2.0
        v2 += v4
        v2 += v
        v2 *= h / 6.0
        q += v2
        a2 += a3  # a2, a3 are views into Data; they are recomputed at the next step
        a2 *= 2.0
        a2 += a1
        a2 += a4
        a2 *= h / 6.0
        v += a2


def native_plant_args(robot: Robot, *, model: bool = True) -> dict:
    """The keyword arguments of the C++ twin ``adaptarm_native.Plant`` of ``robot``: the model as
    a text archive (``model=False``: left out, for a caller that gives it otherwise) and the
    friction (kind 0 none, 1 viscous + smoothed Coulomb, 2 sigmoid; the friction model's every
    parameter vector). No Python :class:`Plant` (and its four Data) needed."""
    fm = robot.friction_model
    return ({"model": robot.model.saveToString()} if model else {}) | {
        "friction_kind": FRICTION_KINDS.index(fm.model) if robot.friction else 0,
        "viscous": fm.viscous_Nms_per_rad,
        "coulomb": fm.coulomb_Nm,
        "smoothing": fm.coulomb_smoothing_rad_s,
        "a": fm.sigmoid_a_Nm,
        "b": fm.sigmoid_b_s_per_rad,
        "c": fm.sigmoid_c_rad_s,
    }


def friction_step_limit_s(plant: Robot) -> float:
    """The longest stable RK4 step under the plant's friction [s] (``inf`` without friction).

    ``2.78 / max_i(slope_i / M_ii)`` at the middle of the joint ranges (see
    :func:`check_friction_step`).
    """
    lim = np.clip(plant.position_limits_rad, -np.pi, np.pi)  # continuous joints have no limits
    m = np.diag(plant.mass_matrix(np.mean(lim, axis=1)))
    rate = float(np.max(plant.friction_model.max_slope_Nms_per_rad() / m))
    return 2.78 / rate if rate > 0 else float("inf")


def check_friction_step(plant: Robot, h: float) -> None:
    """Refuse an RK4 step that the friction model makes unstable.

    Near rest the friction acts like a damper of slope ``d tau_f / d qd`` (``Fc / s + B`` for
    smoothed Coulomb, ``a b / 4`` for the sigmoid); with inertia ``M_ii`` the joint's rate
    ``slope / M_ii`` must stay inside RK4's real-axis stability limit 2.78 / h.
    """
    h_max = friction_step_limit_s(plant)
    if h > h_max:
        raise ConfigError(
            "simulation.plant_step_s",
            f"{h:g} s is too long for the plant's friction (stiff near rest): use at most {h_max:.3g} s",
        )
