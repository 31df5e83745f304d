"""Shared set-up of the identification tests: the UR5, its friction, excitation and synthetic logs.

``ur5()`` is the one place that says which UR5 model the tests use (the example-robot-data
URDF, located through the installed distribution's file list, as the ``ur5`` built-in does).

The plant's friction is Gaz et al.'s (2019) sigmoid form (``[robot.friction] model =
"sigmoid"``) with per-joint values of plausible size for a UR5 (:data:`PLANT_SIGMOID`; no
published UR5 identification is used). The estimator's model carries the same friction with
its amplitude scaled by 1.1 (10 % off). The synthetic logs are written by ``adaptarm run
--log`` itself (the CLI, in this process), then degraded like a real log (:func:`degrade`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
from functools import cache
from importlib.metadata import distribution
from pathlib import Path

import numpy as np

from adaptarm.cli import main
from adaptarm.identification.logs import Degradation, degrade, read_log, write_log
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.robots.friction import FrictionModel
from adaptarm.output.tables import read_csv
from adaptarm.scenario import scenarios

UR5_URDF_SUFFIX = "ur_description/urdf/ur5_robot.urdf"
PLANT_SIGMOID = {  # tau_f = a / (1 + exp(-b (qd + c))) - a / (1 + exp(-b c)), per joint
    "sigmoid_a_Nm": [1.2, 1.2, 0.8, 0.3, 0.3, 0.3],
    "sigmoid_b_s_per_rad": [8.0, 8.0, 8.0, 10.0, 10.0, 10.0],
    "sigmoid_c_rad_s": [0.03, 0.02, -0.03, 0.03, 0.02, -0.02],
}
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
    """``robot`` with the plant's sigmoid friction, its amplitude scaled by ``scale`` (per joint)."""
    a = np.asarray(PLANT_SIGMOID["sigmoid_a_Nm"]) * np.broadcast_to(np.asarray(scale, float), (robot.n,))
    params = {**PLANT_SIGMOID, "sigmoid_a_Nm": a}
    return dataclasses.replace(
        robot, friction=True, friction_model=FrictionModel.create("sigmoid", robot.n, **params)
    )


def _toml(v) -> str:
    return json.dumps(v)  # numbers, strings and lists of them are the same in JSON and TOML


def scenario_text(traj_csv: Path, *, mass_kg: float, com_m, duration_s: float, seed: int = 0) -> str:
    """The plant's scenario: the UR5 with sigmoid friction playing the excitation, a point load."""
    robot = "".join(f"{k} = {_toml(v)}\n" for k, v in ur5_table().items())
    friction = 'model = "sigmoid"\n' + "".join(f"{k} = {_toml(v)}\n" for k, v in PLANT_SIGMOID.items())
    return (
        f'name = "ur5-excite"\n[robot]\n{robot}[robot.friction]\n{friction}'
        f"[payload]\nmass_kg = {mass_kg!r}\ncom_m = {_toml(list(com_m))}\n"
        '[controller]\ntype = "computed_torque"\nkp_per_s2 = 400.0\nkd_per_s = 40.0\n'
        f'[reference]\ntype = "file"\nfile = {_toml(str(traj_csv))}\n'
        '[measurement]\nmode = "position_velocity"\n'
        f"[simulation]\nduration_s = {duration_s!r}\nsample_period_s = 1e-3\nplant_step_s = 5e-4\nseed = {seed}\n"
    )


@dataclasses.dataclass
class Run:
    """What ``adaptarm run --log`` left: the clean log, and the run's true state and status."""

    log: Path
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    status: str


def simulate(traj_csv: Path, *, mass_kg: float, com_m=(0.0, 0.0, 0.1), duration_s: float = 20.0):
    """``adaptarm run --log`` of the UR5 with friction on the excitation; returns (Run, Scenario)."""
    folder = Path(traj_csv).parent / f"run-{mass_kg:g}-{'_'.join(f'{c:g}' for c in com_m)}-{duration_s:g}"
    folder.mkdir(parents=True, exist_ok=True)
    toml = folder / "scenario.toml"
    toml.write_text(scenario_text(traj_csv, mass_kg=mass_kg, com_m=com_m, duration_s=duration_s))
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["run", str(toml), "--out", str(folder / "out"), "--log", str(folder / "clean.csv")])
    assert rc == 0, f"adaptarm run --log exited {rc}"
    header, rows = read_csv(folder / "out" / "timeseries.csv")
    data = np.array(rows, dtype=float)

    def cols(prefix: str) -> np.ndarray:
        return data[:, [header.index(f"{prefix}_{i + 1}") for i in range(6)]]

    status = json.loads((folder / "out" / "metrics.json").read_text())["status"]
    run = Run(folder / "clean.csv", data[:, 0], cols("q_rad"), cols("qd_rad_s"), cols("tau_Nm"), status)
    return run, scenarios.load(toml)


def synthetic_log(path: Path, run: Run, sc, seed: int, spec: Degradation | None = None) -> np.ndarray:
    """``run``'s log from ``adaptarm run --log``, degraded like a real log; returns the offsets."""
    rng = np.random.default_rng(seed)
    clean = read_log(run.log, 6)
    out, offsets = degrade(clean.t, clean.q, clean.tau, clean.qd, rng, spec)
    write_log(path, out["t"], out["q"], out["tau"], out["qd"])
    return offsets


def theta_true(kind: str, mass_kg: float, com_m) -> np.ndarray:
    load = Payload.point_mass(mass_kg, com_m) if mass_kg > 0 else None
    return ParameterMap.for_kind(kind).theta_of(load)


def coloured_log(path: Path, run: Run, seed: int, *, rho_per_ms: float = 0.995, std_Nm: float = 0.05) -> None:
    """``run``'s log with AR(1) torque noise (``rho`` per millisecond, stationary std ``std_Nm``)
    added before :func:`degrade` (white noise 0.1 N m, quantisation 0.037 N m, offsets, repeats,
    jitter): the coloured-noise calibration set of the error bars."""
    from scipy import signal

    rng = np.random.default_rng(seed)
    clean = read_log(run.log, 6)
    drive = rng.standard_normal((len(clean.t) + 2000, 6)) * std_Nm * np.sqrt(1 - rho_per_ms**2)
    ar = signal.lfilter([1.0], [1.0, -rho_per_ms], drive, axis=0)[2000:]
    out, _ = degrade(clean.t, clean.q, clean.tau + ar, clean.qd, rng)
    write_log(path, out["t"], out["q"], out["tau"], out["qd"])


def excite_ur5(path: Path, *, duration_s: float = 20.0) -> Path:
    """``adaptarm excite`` of the UR5 for ``mass_com`` from :data:`START` (6 iterations), into ``path``."""
    start = [f"{x:.6f}" for x in np.degrees(START)]
    argv = [
        "excite",
        *ur5_cli(),
        "--duration-s",
        f"{duration_s:g}",
        "--out",
        str(path),
        "--params",
        "mass_com",
    ]
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(argv + ["--iterations", "6", "--start-deg", *start]) == 0
    return path
