"""Shared set-up of the identification tests: the UR5, its friction, excitation and synthetic logs.

``ur5()`` is the one place that says which UR5 model the tests use (the example-robot-data
URDF, located through the installed distribution's file list); switch it to a built-in when
one lands.

The plant's friction: adaptarm's viscous + Coulomb model (``Robot.friction_torque``, Coulomb
smoothed by ``tanh(qd / 1e-3)``) with the values of ``PLANT_VISCOUS``/``PLANT_COULOMB``; the
estimator's model carries the same friction scaled by 1.1 (10 % off). The plant is the
scenario's robot with friction switched on through ``dataclasses.replace`` (the URDF path of
scenarios has no friction keys yet).
"""

from __future__ import annotations

import dataclasses
from functools import cache
from importlib.metadata import distribution
from pathlib import Path

import numpy as np

from adaptarm import build, robots, scenarios
from adaptarm.identification.logs import Degradation, degrade, log_from_result, write_log
from adaptarm.payload import ParameterMap, Payload

UR5_URDF_SUFFIX = "ur_description/urdf/ur5_robot.urdf"
PLANT_VISCOUS = np.array([2.0, 2.0, 1.0, 0.3, 0.3, 0.3])  # N m s/rad
PLANT_COULOMB = np.array([0.5, 0.5, 0.25, 0.04, 0.04, 0.04])  # N m
START = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])  # rad; a pose at rest, wrist down


@cache
def ur5_urdf() -> Path:
    """The UR5 URDF shipped by example-robot-data (found through the installed file list)."""
    dist = distribution("example-robot-data")
    for f in dist.files or []:
        if str(f).endswith(UR5_URDF_SUFFIX):
            return Path(dist.locate_file(f))
    raise FileNotFoundError(UR5_URDF_SUFFIX)


def ur5():
    """The UR5 the identification tests use, payload at the flange ``tool0``."""
    return robots.from_urdf(ur5_urdf(), tool_frame="tool0", name="ur5")


def ur5_table() -> dict:
    """The same UR5 as a scenario ``[robot]`` table (switch with :func:`ur5`)."""
    return {"urdf": str(ur5_urdf()), "tool_frame": "tool0"}


def ur5_cli() -> list[str]:
    """The same UR5 as the ``ROBOT`` argument of ``estimate``/``excite`` plus its tool frame."""
    return [str(ur5_urdf()), "--tool-frame", "tool0"]


def with_friction(robot, scale: np.ndarray | float = 1.0):
    s = np.broadcast_to(np.asarray(scale, float), (robot.n,))
    return dataclasses.replace(
        robot, viscous_friction_Nms=PLANT_VISCOUS * s, coulomb_friction_Nm=PLANT_COULOMB * s, friction=True
    )


def scenario(traj_csv: Path, *, mass_kg: float, com_m, duration_s: float, seed: int = 0):
    raw = {
        "name": "ur5-excite",
        "robot": ur5_table(),
        "payload": {"mass_kg": mass_kg, "com_m": list(com_m)},
        "controller": {"type": "computed_torque", "kp_per_s2": 400.0, "kd_per_s": 40.0},
        "reference": {"type": "file", "file": str(traj_csv)},
        "measurement": {"mode": "position_velocity"},
        "simulation": {"duration_s": duration_s, "sample_period_s": 1e-3, "plant_step_s": 5e-4, "seed": seed},
    }
    return scenarios.from_dict(raw)


def simulate(traj_csv: Path, *, mass_kg: float, com_m=(0.0, 0.0, 0.1), duration_s: float = 20.0):
    """Closed-loop run of the UR5 with friction on the excitation; returns the SimResult."""
    sc = scenario(traj_csv, mass_kg=mass_kg, com_m=com_m, duration_s=duration_s)
    setup = build.build(sc)
    setup.plant = with_friction(setup.plant)
    return setup.run(), sc


def synthetic_log(path: Path, res, sc, seed: int, spec: Degradation | None = None) -> np.ndarray:
    """Write ``res`` as a real-looking log (``run --log`` columns, then :func:`degrade`); returns the offsets."""
    rng = np.random.default_rng(seed)
    cols = log_from_result(res, sc.measurement, rng)
    out, offsets = degrade(cols["t"], cols["q"], cols["tau"], cols["qd"], rng, spec)
    write_log(path, out["t"], out["q"], out["tau"], out["qd"])
    return offsets


def theta_true(kind: str, mass_kg: float, com_m) -> np.ndarray:
    load = Payload.point_mass(mass_kg, com_m) if mass_kg > 0 else None
    return ParameterMap.for_kind(kind).theta_of(load)
