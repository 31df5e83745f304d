"""Operation counting for Table IV of Kim & Shin (1983).

:class:`Counted` is a scalar that counts every multiplication and addition (subtractions
count as additions, as in the paper) done on it. Running the controller's real step function
on numpy object arrays of ``Counted`` gives the per-step counts without writing them by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["count_amfc_step", "Counted", "Tally"]


@dataclass
class Tally:
    mul: int = 0
    add: int = 0


class Counted:
    """A float that counts the arithmetic done on it into a shared :class:`Tally`."""

    __slots__ = ("v", "t")

    def __init__(self, v: float, tally: Tally) -> None:
        self.v = float(v)
        self.t = tally

    @staticmethod
    def _val(x):
        return x.v if isinstance(x, Counted) else float(x)

    def __mul__(self, o):
        self.t.mul += 1
        return Counted(self.v * self._val(o), self.t)

    __rmul__ = __mul__

    def __add__(self, o):
        self.t.add += 1
        return Counted(self.v + self._val(o), self.t)

    __radd__ = __add__

    def __sub__(self, o):
        self.t.add += 1
        return Counted(self.v - self._val(o), self.t)

    def __rsub__(self, o):
        self.t.add += 1
        return Counted(self._val(o) - self.v, self.t)

    def __neg__(self):
        return Counted(-self.v, self.t)

    def __float__(self):
        return self.v


def count_amfc_step(robot_name: str = "puma600") -> dict[str, int]:
    """Multiplications and additions of one decoupled AMFC step (``KimShinAMFC.adapt``)."""
    from adaptarm.base.units import DEG_PER_RAD
    from adaptarm.control.controllers.base import Measurement
    from adaptarm.model import robots
    from adaptarm.scenario import build, scenarios

    robot = robots.get(robot_name)
    n = robot.n
    q_design = np.array(robot.poses.get("flat", robot.poses.get("qn", np.zeros(n)))) * DEG_PER_RAD
    sc = scenarios.from_dict(  # the paper's gains (the scenario defaults), through the registry
        {
            "robot": {"name": robot_name},
            "controller": {
                "type": "kim_shin",
                "q_design_deg": q_design.tolist(),
                "F_prime": 10.0,
                "M_prime": 10.0,
            },
            "reference": {"type": "hold", "start_deg": q_design.tolist()},
        }
    )
    c = build.build(sc).controller
    c.reset(0.0, Measurement(np.zeros(n), np.zeros(n)), 1e-3, dtype=object)
    tally = Tally()
    rng = np.random.default_rng(0)

    def arr():
        return np.array([Counted(x, tally) for x in rng.normal(size=n)], dtype=object)

    q, qd, xp, xv, r = arr(), arr(), arr(), arr(), arr()
    tally.mul = tally.add = 0
    c.adapt(q, qd, xp, xv, r)
    return {"n": n, "multiplications": tally.mul, "additions": tally.add}
