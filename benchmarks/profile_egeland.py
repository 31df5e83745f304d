"""Where the time of one Egeland step goes (puma560, p = 1, velocity measured).

    .venv/bin/python benchmarks/profile_egeland.py

Times each piece of ``EgelandAdaptiveCT.step`` in isolation at a representative state
(median of repeated calls), next to the whole step and one ``pin.rnea`` call.
"""

from __future__ import annotations

import timeit

import numpy as np
import pinocchio as pin

from adaptarm.control.controllers.base import Measurement, ReferenceSample
from adaptarm.scenario import build, scenarios


def med(fn, number=20000) -> float:
    return float(np.median(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6)


def main(kind: str = "mass") -> None:
    # built like any scenario's controller: through the scenario loader and the registry
    sc = scenarios.from_dict(
        {
            "robot": {"name": "puma560"},
            "controller": {
                "type": "egeland",
                "mode": "position_velocity",
                "kp_per_s2": 400.0,
                "kd_per_s": 40.0,
            },
            "estimator": {"type": "rpem", "parameters": kind, "P0": 1.0, "V": 1e-4, "W": 0.01},
            "measurement": {"mode": "position_velocity"},
        },
        source="profile_egeland",
    )
    setup = build.build(sc)
    r, c = setup.model_robot, setup.controller
    pmap = c.parameter_map
    q, qd = np.array(r.poses["qn"]), np.full(6, 0.1)
    meas = Measurement(q.copy(), qd.copy())
    ref = ReferenceSample(q + 0.01, np.zeros(6), np.zeros(6), q + 0.01)
    c.reset(0.0, meas, 1e-3)
    c.step(0.0, meas, ref)
    reg, est = c.reg, c.estimator
    u = np.full(6, 0.5)
    y_theta = reg.Y_theta(q, qd, u)
    A = np.zeros((6, pmap.p))
    psi, eps = c.predictor.Z2.T.copy(), np.full(6, 1e-3)
    m, d = r.model, r.model.createData()
    parts = {
        "pin.rnea (reference)": lambda: pin.rnea(m, d, q, qd, u),
        "whole step": lambda: c.step(0.0, meas, ref),
        "computeJointTorqueRegressor": lambda: pin.computeJointTorqueRegressor(reg.model, reg.data, q, qd, u),
        "torque_and_regressor (regressor + Y pi + armature + Y_theta)": lambda: reg.torque_and_regressor(
            q, qd, u
        ),
        "set_theta (tool inertia of the private model)": lambda: reg.set_theta(est.theta),
        "solve_mass (CRBA + Cholesky + solves)": lambda: reg.solve_mass(q, y_theta, A),
        "RPEM update (8)-(10)": lambda: est.update(eps, psi),
    }
    for name, fn in parts.items():
        print(f"{name:62s} {med(fn):7.2f} us")


if __name__ == "__main__":
    main()
