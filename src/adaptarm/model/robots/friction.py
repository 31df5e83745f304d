"""Joint friction models: none, viscous plus smoothed Coulomb, and Gaz et al.'s (2019) sigmoid.

``tau_f(qd)`` is the torque the actuators spend on friction: the motor torque that moves the
arm is ``tau = M(q) qdd + C(q, qd) qd + g(q) + tau_f(qd)``, so the plant accelerates under
``tau - tau_f(qd)``. Every parameter is per joint (length n).

* ``viscous_coulomb``: ``tau_f = B qd + Fc tanh(qd / s)`` with the smoothing velocity ``s``
  (``coulomb_smoothing_rad_s``) so that fixed-step integration stays well-posed.
* ``sigmoid`` (Gaz, Cognetti, Oliva, Robuffo Giordano & De Luca 2019, "Dynamic identification
  of the Franka Emika Panda robot with retrieval of feasible parameters using penalty-based
  optimization", IEEE RA-L 4(4), eq. 5 with the offset that makes ``tau_f(0) = 0``)::

      tau_f = a / (1 + exp(-b (qd + c))) - a / (1 + exp(-b c))
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from adaptarm.base.errors import ConfigError

__all__ = ["DEFAULT_COULOMB_SMOOTHING_RAD_S", "FrictionModel", "GAZ2019_PANDA", "MODELS"]

MODELS = ("none", "viscous_coulomb", "sigmoid")
DEFAULT_COULOMB_SMOOTHING_RAD_S = 1e-3

# Gaz et al. (2019), Table (friction parameters phi_1, phi_2, phi_3 of the seven Panda joints).
GAZ2019_PANDA = {
    "sigmoid_a_Nm": (0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489),
    "sigmoid_b_s_per_rad": (5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336),
    "sigmoid_c_rad_s": (0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526),
}

_KEYS = {
    "none": (),
    "viscous_coulomb": ("viscous_Nms_per_rad", "coulomb_Nm", "coulomb_smoothing_rad_s"),
    "sigmoid": ("sigmoid_a_Nm", "sigmoid_b_s_per_rad", "sigmoid_c_rad_s"),
}


def _frozen(a) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class FrictionModel:
    """A per-joint friction law (immutable).

    Parameters
    ----------
    model : {"none", "viscous_coulomb", "sigmoid"}
    viscous_Nms_per_rad, coulomb_Nm : ndarray (n,)
        ``viscous_coulomb``: ``B`` and ``Fc`` (joint side).
    coulomb_smoothing_rad_s : ndarray (n,)
        ``viscous_coulomb``: ``s`` in ``Fc tanh(qd / s)``.
    sigmoid_a_Nm, sigmoid_b_s_per_rad, sigmoid_c_rad_s : ndarray (n,)
        ``sigmoid``: Gaz et al.'s ``phi_1``, ``phi_2``, ``phi_3``.
    source : str
        Where the numbers come from (for ``adaptarm inspect``).
    """

    model: str
    n: int
    viscous_Nms_per_rad: np.ndarray
    coulomb_Nm: np.ndarray
    coulomb_smoothing_rad_s: np.ndarray
    sigmoid_a_Nm: np.ndarray
    sigmoid_b_s_per_rad: np.ndarray
    sigmoid_c_rad_s: np.ndarray
    source: str = ""

    @classmethod
    def none(cls, n: int) -> FrictionModel:
        return cls.create("none", n)

    @classmethod
    def create(cls, model: str, n: int, *, field: str = "robot.friction", source: str = "", **params):
        """Validate and build; a parameter may be one number (all joints) or n numbers."""
        if model not in MODELS:
            raise ConfigError(f"{field}.model", f"{model!r} is not one of {', '.join(MODELS)}")
        allowed = set(_KEYS[model])
        extra = sorted(k for k, v in params.items() if v is not None and k not in allowed)
        if extra:
            raise ConfigError(f"{field}.{extra[0]}", f"does not apply to model = {model!r}")
        vals: dict[str, np.ndarray] = {}
        defaults = {"coulomb_smoothing_rad_s": DEFAULT_COULOMB_SMOOTHING_RAD_S}
        for key in (k for keys in _KEYS.values() for k in keys):
            v = params.get(key)
            if v is None:
                if (
                    key in allowed
                    and key not in defaults
                    and key not in ("viscous_Nms_per_rad", "coulomb_Nm")
                ):
                    raise ConfigError(f"{field}.{key}", f"is required for model = {model!r}")
                v = defaults.get(key, 0.0)
            arr = np.array(v, dtype=float)
            if arr.ndim == 0:
                arr = np.full(n, float(arr))
            if arr.shape != (n,):
                raise ConfigError(f"{field}.{key}", f"expected one number or {n} numbers, got {arr.size}")
            if not np.all(np.isfinite(arr)):
                raise ConfigError(f"{field}.{key}", "contains a non-finite value")
            if key != "sigmoid_c_rad_s" and np.any(arr < 0):
                raise ConfigError(f"{field}.{key}", f"must be >= 0, got {arr.tolist()}")
            if key == "coulomb_smoothing_rad_s" and np.any(arr <= 0):
                raise ConfigError(f"{field}.{key}", "must be > 0")
            vals[key] = _frozen(arr)
        return cls(model=model, n=n, source=source, **vals)

    @classmethod
    def from_table(cls, table: Mapping, n: int, *, field: str = "robot.friction") -> FrictionModel:
        """From a scenario's ``[robot.friction]`` table."""
        table = dict(table)
        model = table.pop("model", None)
        if model is None:
            raise ConfigError(f"{field}.model", f"is required: one of {', '.join(MODELS)}")
        known = {k for keys in _KEYS.values() for k in keys}
        for k in table:
            if k not in known:
                raise ConfigError(
                    f"{field}.{k}", f"unknown key; friction keys are model, {', '.join(sorted(known))}"
                )
        return cls.create(model, n, field=field, source="scenario [robot.friction]", **table)

    @property
    def active(self) -> bool:
        return self.model != "none"

    def torque(self, qd: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``tau_f(qd)``, shape (n,): the torque spent on friction (opposes the motion)."""
        qd = np.asarray(qd, dtype=float)
        if out is None:
            out = np.zeros(np.shape(qd))  # (n,) or a batch (N, n)
        if self.model == "viscous_coulomb":
            np.divide(qd, self.coulomb_smoothing_rad_s, out=out)
            np.tanh(out, out=out)
            out *= self.coulomb_Nm
            out += self.viscous_Nms_per_rad * qd
        elif self.model == "sigmoid":
            a, b, c = self.sigmoid_a_Nm, self.sigmoid_b_s_per_rad, self.sigmoid_c_rad_s
            out[:] = a / (1.0 + np.exp(-b * (qd + c))) - a / (1.0 + np.exp(-b * c))
        else:
            out[:] = 0.0
        return out

    def max_slope_Nms_per_rad(self) -> np.ndarray:
        """Largest ``d tau_f / d qd`` per joint (its stiffness for an explicit integrator)."""
        if self.model == "viscous_coulomb":
            return self.viscous_Nms_per_rad + self.coulomb_Nm / self.coulomb_smoothing_rad_s
        if self.model == "sigmoid":
            return self.sigmoid_a_Nm * self.sigmoid_b_s_per_rad / 4.0
        return np.zeros(self.n)

    def describe(self) -> str:
        if self.model == "none":
            return "none"
        f = lambda a: "[" + ", ".join(f"{x:.4g}" for x in a) + "]"  # noqa: E731
        if self.model == "viscous_coulomb":
            body = f"viscous {f(self.viscous_Nms_per_rad)} N m s/rad, Coulomb {f(self.coulomb_Nm)} N m"
        else:
            body = f"a {f(self.sigmoid_a_Nm)} N m, b {f(self.sigmoid_b_s_per_rad)} s/rad, c {f(self.sigmoid_c_rad_s)} rad/s"
        return f"{self.model}: {body}" + (f" ({self.source})" if self.source else "")
