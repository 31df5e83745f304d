"""``adaptarm calibrate``: per-joint torque-scale factors from a known load.

A loaded and an unloaded run of the same trajectory are aligned and differenced
(:mod:`.baseline`); the difference is the known payload's torque seen through each joint's
torque sensor (or current-to-torque constant):

    dtau_j(k) = beta_j g_j(k; c) + o_j + e_j(k),    g = Y10(q, qd, qdd) pi(m, c),

with ``pi`` the point load of the known mass ``m`` at ``c`` (given, or estimated with the
factors), ``o_j`` a constant offset and ``e_j`` the measurement error, which stays on the
torque side: the measured torque is the dependent variable, the known load's torque the
regressor (putting the measured torques or currents among the regressors would attenuate the
factors by their noise). The factor that turns a logged torque into the joint torque is
``s_j = 1 / beta_j`` (``robot.torque_scale``); its standard error is the delta-method
``std(beta_j) / beta_j^2`` with the stationary-noise sandwich of :mod:`.uncertainty`.
A joint the load does not load (its ``g_j`` below 1 % of the largest), or whose factor is not
determined within :data:`MAX_RELATIVE_STD` (or comes out negative), keeps its factor.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from adaptarm.base.errors import ConfigError
from adaptarm.identification.baseline import Baseline, align, difference_regression
from adaptarm.identification.estimate import read_checked
from adaptarm.identification.preprocess import PreprocessOptions, prepare
from adaptarm.identification.uncertainty import noise_covariance
from adaptarm.model.payload import ParameterMap
from adaptarm.model.robots import Robot

__all__ = ["Calibration", "calibrate", "MAX_RELATIVE_STD", "robot_table", "write_calibration"]

SEEN_FRACTION = 0.01
MAX_RELATIVE_STD = 0.1  # a factor not determined within 10 % (or not positive) is not changed


@dataclass
class Calibration:
    """The factors and everything ``calibration.json`` holds."""

    torque_scale: np.ndarray
    record: dict[str, Any]

    def summary(self) -> str:
        r = self.record
        parts = ", ".join(
            f"{s:.4f} ± {e:.2g}" if np.isfinite(e) else f"{s:.4f} (kept)"
            for s, e in zip(r["torque_scale"], r["torque_scale_std"], strict=True)
        )
        return f"torque_scale [{parts}] (known mass {r['known_mass_kg']:g} kg, com {r['com_m']} m)"


def _point_load(m: float, c: np.ndarray) -> np.ndarray:
    return m * ParameterMap.for_kind("mass", point_m=c).S[:, 0]


def calibrate(
    log_path: str | Path,
    baseline: Baseline,
    robot: Robot,
    known_mass_kg: float,
    known_com_m=None,
    preprocess: PreprocessOptions | None = None,
    columns: dict | None = None,
) -> Calibration:
    """Fit ``robot.torque_scale`` from a loaded run, its unloaded baseline and the load's mass."""
    if not (np.isfinite(known_mass_kg) and known_mass_kg > 0):
        raise ConfigError("--known-mass-kg", f"must be > 0, got {known_mass_kg}")
    pre = preprocess or PreprocessOptions()
    prep = prepare(read_checked(log_path, robot, columns=columns), pre)
    bprep = prepare(
        read_checked(baseline.log, robot, columns=columns), PreprocessOptions(cutoff_hz=prep.cutoff_hz)
    )
    al = align(prep, bprep, baseline.tolerance_rad, str(baseline.log))
    _, reg = difference_regression(prep, al, robot)
    Mk, n, _ = reg.Y10.shape
    free_com = known_com_m is None
    c0 = np.zeros(3) if free_com else np.asarray(known_com_m, float)
    g0 = reg.Y10 @ _point_load(known_mass_kg, c0)
    g_rms = np.sqrt(np.mean(g0**2, axis=0))
    loaded = g_rms > SEEN_FRACTION * g_rms.max()
    w = np.ones(n)

    def unpack(v):
        beta = np.ones(n)
        beta[loaded] = v[: loaded.sum()]
        k = loaded.sum()
        c = v[k : k + 3] if free_com else c0
        return beta, c, v[k + (3 if free_com else 0) :]

    def residual(v):
        beta, c, o = unpack(v)
        g = reg.Y10 @ _point_load(known_mass_kg, c)
        return (reg.residual - beta * g - o) * np.sqrt(w)

    v0 = np.concatenate([np.ones(loaded.sum()), c0 if free_com else [], np.zeros(n)])
    for _ in range(3):  # per-joint weights 1 / sigma_j^2, re-estimated (as in wls)
        sol = least_squares(lambda v: residual(v).ravel(), v0, method="lm")
        v0 = sol.x
        e = residual(v0) / np.sqrt(w)
        w = 1.0 / np.maximum(np.mean(e**2, axis=0), 1e-12)
    J = sol.jac.reshape(Mk, n, -1) / np.sqrt(w)[None, :, None]  # d(weighted r)/dv, unweighted rows
    cov, _, bw = noise_covariance(-J, e, w)
    beta, c, o = unpack(v0)
    std_beta = np.full(n, np.inf)
    std_beta[loaded] = np.sqrt(np.maximum(np.diag(cov)[: loaded.sum()], 0.0))
    old = np.asarray(robot.drive.get("torque_scale", np.ones(n)), float)
    with np.errstate(divide="ignore", invalid="ignore"):
        determined = loaded & (std_beta < MAX_RELATIVE_STD * np.abs(beta)) & (beta > 0)
    scale = np.where(determined, old / np.where(determined, beta, 1.0), old)
    scale_std = np.where(determined, old * std_beta / np.where(determined, beta, 1.0) ** 2, np.inf)
    k = int(loaded.sum())
    com_std = np.sqrt(np.diag(cov)[k : k + 3]).tolist() if free_com else None
    record = _record(
        log_path,
        robot,
        known_mass_kg,
        c,
        com_std,
        free_com,
        scale,
        scale_std,
        old,
        beta,
        loaded,
        determined,
        o,
        e,
    )
    record["samples_used"] = int(Mk)
    record["baseline"] = al.record(str(baseline.log), baseline.tolerance_rad)
    record["uncertainty"] = {
        "method": "noise_covariance (stationary noise, corrected for the fit) at the solution, delta method for 1 / beta",
        "bandwidth": bw,
    }
    return Calibration(scale, record)


def _record(
    log_path,
    robot,
    known_mass_kg,
    c,
    com_std,
    free_com,
    scale,
    scale_std,
    old,
    beta,
    loaded,
    determined,
    o,
    e,
):
    """``calibration.json`` without the alignment and the sample count."""
    n = robot.n
    return {
        "log": str(log_path),
        "robot": robot.name,
        "joint_names": list(robot.joint_names),
        "known_mass_kg": known_mass_kg,
        "com_m": [float(x) for x in c],
        "com_std_m": com_std,
        "com_given": not free_com,
        "torque_scale": scale.tolist(),
        "torque_scale_std": scale_std.tolist(),
        "previous_torque_scale": old.tolist(),
        "beta": beta.tolist(),
        "joints_loaded": [robot.joint_names[j] for j in range(n) if loaded[j]],
        "joints_calibrated": [robot.joint_names[j] for j in range(n) if determined[j]],
        "offsets_Nm": o.tolist(),
        "residual_rms_Nm": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "model": "dtau_j = beta_j (Y10 pi(m, c))_j + o_j + e_j; torque_scale_j = previous_j / beta_j",
    }


def robot_table(spec: str, tool_frame: str | None) -> dict[str, Any]:
    """The ``[robot]`` table of ``spec`` (a built-in name, URDF or robot TOML), with absolute paths."""
    path = Path(spec)
    if spec.endswith(".toml"):
        from adaptarm.scenario.scenarios import read_toml

        table = {k: _absolute(v, path.parent) for k, v in read_toml(path, "robot").get("robot", {}).items()}
    elif spec.endswith(".urdf"):
        table = {"urdf": str(path.resolve())}
    else:
        table = {"name": spec}
    if tool_frame:
        table["tool_frame"] = tool_frame
    return table


def _absolute(v, folder: Path):
    """Strings (and lists of strings) naming a file or folder next to the robot file, made absolute."""
    if isinstance(v, list):
        return [_absolute(x, folder) for x in v]
    if isinstance(v, str) and v and not Path(v).is_absolute() and (folder / v).exists():
        return str((folder / v).resolve())
    return v


def _toml_value(v) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v)  # strings, numbers and booleans are spelled alike in JSON and TOML


def write_calibration(
    cal: Calibration, spec: str, tool_frame: str | None, out: str | Path
) -> tuple[Path, Path]:
    """Write ``robot.toml`` (the robot file plus ``torque_scale``) and ``calibration.json``."""
    from adaptarm.output.io import atomic_write_json, atomic_write_text
    from adaptarm.output.outputs import StagedDir

    table = robot_table(spec, tool_frame)
    table["torque_scale"] = [float(x) for x in cal.torque_scale]
    text = "# written by adaptarm calibrate\n[robot]\n" + "".join(
        f"{k} = {_toml_value(v)}\n" for k, v in table.items()
    )
    out = Path(out)
    with StagedDir(out) as staged:
        atomic_write_text(staged.path / "robot.toml", text)
        atomic_write_json(staged.path / "calibration.json", cal.record)
    return out / "robot.toml", out / "calibration.json"
