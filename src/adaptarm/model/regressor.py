"""The payload regressor ``Y_theta = d tau / d theta`` from Pinocchio's joint-torque regressor.

Joint torques are linear in every body's dynamic parameters:
``tau = Y(q, qd, qdd) pi_all`` (``computeJointTorqueRegressor``, n x 10n), plus the rotor
inertia term ``armature * qdd``. The payload enters the tool body as
``pi_tool = pi_link + T (pi0 + S theta)`` (``T`` moves tool-frame parameters into the tool
joint's frame), so ``Y_theta = Y[:, tool columns] @ T @ S`` and
``tau(theta) = tau(0) + Y_theta theta`` exactly. One regressor call gives both ``tau`` and
``Y_theta``.

:class:`PayloadRegressor` owns a private copy of the model whose tool inertia follows the
current ``theta``, so that ``M(q; theta)`` comes from one CRBA call and is factorised once by
Pinocchio's sparse Cholesky.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.base.memo import memoized
from adaptarm.model.payload import ParameterMap
from adaptarm.model.robots import Robot

__all__ = ["PayloadRegressor", "regressor_native_args"]


class PayloadRegressor:
    """Torques, the regressor in theta, and ``M^-1`` products for a robot with an estimated payload.

    Parameters
    ----------
    robot : Robot
        The known part of the model; any payload it carries is ignored (the bare model is used).
    parameter_map : ParameterMap
        How theta enters the payload.
    """

    def __init__(self, robot: Robot, parameter_map: ParameterMap) -> None:
        if robot.has_mimic:
            raise ConfigError(
                "robot.locked_joints",
                f"{robot.name} has mimic joints, which Pinocchio's joint-torque regressor does not support: "
                "lock the mimicked joint (robot.locked_joints) to use an estimating controller",
            )
        self.robot = robot
        self.parameter_map = parameter_map
        self.model = pin.Model(robot.bare_model)
        self.data = self.model.createData()
        j = robot.tool_joint_id
        self._j = j
        self.columns = slice(10 * (j - 1), 10 * j)
        tmat = robot.payload_transform
        self.TS = tmat @ parameter_map.S  # (10, p)
        self._pi_link_fixed = (
            np.asarray(self.model.inertias[j].toDynamicParameters()) + tmat @ parameter_map.pi0
        )
        self.pi_all = np.concatenate(
            [np.asarray(self.model.inertias[i].toDynamicParameters()) for i in range(1, self.model.njoints)]
        )
        self.armature = np.array(self.model.armature)
        self.theta = np.zeros(parameter_map.p)
        self.set_theta(self.theta)
        # Some Pinocchio versions fill only the upper triangle of computeMinverse's result.
        probe = pin.computeMinverse(self.model, self.data, pin.neutral(self.model))
        self._minv_upper_only = self.model.nv > 1 and not np.allclose(probe, probe.T)

    def native_args(self) -> dict:
        """The C++ twin's inputs: the bare model, the tool joint and the map's arrays (copies)."""
        return {
            "bare_model": self.model.saveToString(),
            "tool_joint": int(self._j),
            "TS": np.array(self.TS, dtype=float),
            "pi_link_fixed": np.array(self._pi_link_fixed, dtype=float),
            "pi_all": np.array(self.pi_all, dtype=float),
            "minv_upper_only": bool(self._minv_upper_only),
        }

    def set_theta(self, theta: np.ndarray) -> None:
        """Make the private model carry the payload ``theta``."""
        self.theta[:] = theta
        pi_tool = self._pi_link_fixed + self.TS @ theta
        self.pi_all[self.columns] = pi_tool
        self.model.inertias[self._j] = pin.Inertia.FromDynamicParameters(pi_tool)

    def Y_theta(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """``d tau / d theta`` at ``(q, qd, qdd)``, shape (n, p) (a new array)."""
        Y = pin.computeJointTorqueRegressor(self.model, self.data, q, qd, qdd)
        return Y[:, self.columns] @ self.TS

    def torque_and_regressor(
        self, q, qd, qdd, theta: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``tau = RNEA(q, qd, qdd; theta)`` and ``Y_theta`` from one regressor call."""
        if theta is not None:
            self.set_theta(theta)
        Y = pin.computeJointTorqueRegressor(self.model, self.data, q, qd, qdd)
        tau = Y @ self.pi_all
        tau += self.armature * qdd
        return tau, Y[:, self.columns] @ self.TS

    def solve_mass(self, q: np.ndarray, B: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out = M(q; theta)^-1 B`` for B of shape (n, p).

        Up to three columns: one CRBA and one sparse Cholesky (``pin.cholesky``), reused for
        every column. More columns: ``pin.computeMinverse`` once and one product.
        """
        if B.shape[1] <= 3:
            pin.crba(self.model, self.data, q)
            pin.cholesky.decompose(self.model, self.data)
            for c in range(B.shape[1]):
                out[:, c] = pin.cholesky.solve(self.model, self.data, B[:, c])
            return out
        minv = pin.computeMinverse(self.model, self.data, q)
        if self._minv_upper_only:
            minv = np.triu(minv) + np.triu(minv, 1).T
        np.matmul(minv, B, out=out)
        return out


def regressor_native_args(robot: Robot, parameter_map: ParameterMap) -> dict:
    """``PayloadRegressor(robot, parameter_map).native_args()`` (arrays read-only): built once per
    robot and map in a sweep worker (:mod:`adaptarm.base.memo`), whose runs share the robot."""
    pm = parameter_map
    key = (pm.kind, pm.names, pm.S.shape, pm.S.tobytes(), pm.pi0.tobytes())
    return memoized(
        "regressor_args", (robot,), key, lambda: _frozen_args(PayloadRegressor(robot, pm).native_args())
    )


def _frozen_args(args: dict) -> dict:
    for v in args.values():
        if isinstance(v, np.ndarray):
            v.setflags(write=False)
    return args
