"""A run's ``scenario.json``: the scenario as run, with absolute, content-hashed references.

``adaptarm run`` writes it beside ``timeseries.csv``; ``adaptarm animate RUN_DIR`` and
``adaptarm run --from RUN_DIR`` read it back from any working directory. Every file the run
read (the scenario file, a URDF) is named by its absolute path with its SHA-256, so a file
that changed or vanished since the run is refused instead of silently giving another robot.
A robot file may read others (a xacro's includes and arguments, an MJCF's ``<include>``), so
the record also holds the SHA-256 of the model as loaded (Pinocchio's text archive of the bare
model), and a rerun whose file loads another model is refused too.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

from adaptarm.base.errors import ConfigError
from adaptarm.scenario import registry, scenarios
from adaptarm.scenario.build import build_robot, input_files, resolve_input
from adaptarm.scenario.loaders import read_json

__all__ = ["FORMAT", "inputs_of", "load_record", "robot_model_sha256", "scenario_record", "sha256_file"]

FORMAT = "adaptarm.scenario-record/1"


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def robot_model_sha256(robot) -> str:
    """Hex SHA-256 of a robot's bare model as loaded (Pinocchio's text archive, payload removed)."""
    return hashlib.sha256(robot.with_payload(None).model.saveToString().encode()).hexdigest()


def inputs_of(sc: scenarios.Scenario) -> dict[str, dict[str, str]]:
    """``{key: {"path": absolute path, "sha256": digest}}`` for every file ``sc`` reads."""
    out = {}
    for key, path in input_files(sc).items():
        try:
            out[key] = {"path": str(path), "sha256": sha256_file(path)}
        except OSError as exc:
            raise ConfigError(key, f"cannot read {path}: {exc.strerror or exc}", sc.source or None) from None
    return out


def scenario_record(sc: scenarios.Scenario, robot_name: str | None = None, robot=None) -> dict[str, Any]:
    """The JSON object written as ``scenario.json``.

    For a robot file, ``robot.name`` records ``robot_name`` (the loaded robot's name, e.g. the
    URDF's ``<robot name>``), not the built-in default; :func:`load_record` drops it again.
    ``robot``, the robot the run built from that file, adds ``robot_model_sha256``
    (:func:`robot_model_sha256`).
    """
    inputs = inputs_of(sc)
    raw = sc.to_dict()
    if "robot.urdf" in inputs:
        raw["robot"]["urdf"] = inputs["robot.urdf"]["path"]
        raw["robot"]["name"] = robot_name or Path(inputs["robot.urdf"]["path"]).name
        raw["robot"]["package_dirs"] = {
            k: str(resolve_input(sc, v)) for k, v in raw["robot"].get("package_dirs", {}).items()
        }
    if "reference.file" in inputs:
        raw["reference"]["file"] = inputs["reference.file"]["path"]
    source = str(Path(sc.source).resolve()) if sc.source else ""
    record = {"format": FORMAT, **raw, "source": source, "inputs": inputs}
    if robot is not None and "robot.urdf" in inputs:
        record["robot_model_sha256"] = robot_model_sha256(robot)
    return record


def load_record(run_dir: str | Path) -> scenarios.Scenario:
    """The scenario of a run folder, after checking that every input is unchanged."""
    path = Path(run_dir) / "scenario.json"
    if not Path(run_dir).is_dir():
        raise ConfigError("run folder", f"{run_dir} is not a folder written by `adaptarm run`")
    raw = read_json(path, "scenario.json")
    if not isinstance(raw, dict):
        raise ConfigError("scenario.json", "expected a JSON object", str(path))
    raw = dict(raw)
    fmt = raw.pop("format", FORMAT)  # records of adaptarm 0.1 had no format key
    if fmt != FORMAT:
        raise ConfigError(
            "format",
            f"{str(fmt)[:60]!r} is not a run record this adaptarm reads (it reads {FORMAT!r})",
            str(path),
        )
    source = raw.pop("source", "")
    inputs = raw.pop("inputs", {})
    model_digest = raw.pop("robot_model_sha256", None)
    if not isinstance(source, str) or not isinstance(inputs, dict):
        raise ConfigError("scenario.json", "source must be a string and inputs an object", str(path))
    if model_digest is not None and not isinstance(model_digest, str):
        raise ConfigError("scenario.json: robot_model_sha256", "expected a hex string", str(path))
    if isinstance(raw.get("robot"), dict) and raw["robot"].get("urdf"):
        raw["robot"] = {k: v for k, v in raw["robot"].items() if k != "name"}  # the file's robot name
    est, ctrl = raw.get("estimator"), raw.get("controller")
    if isinstance(est, dict) and isinstance(ctrl, dict) and isinstance(est.get("type", "auto"), str):
        # Records written before [estimator] became a tagged union hold every estimator key;
        # those of other estimator types were ignored by that run, so they are dropped here.
        kind = registry.controller_type(ctrl.get("type", registry.DEFAULT_TYPE), str(path))
        raw["estimator"] = scenarios.estimator_keys_for(est, est.get("type", "auto"), kind, str(path))
    sc = scenarios.from_dict(raw, source=str(path))
    # Errors of the rerun name the record, not the original file (its paths are absolute already).
    sc = dataclasses.replace(sc, source=str(path))
    for key, ref in inputs.items():
        if not isinstance(ref, dict) or not isinstance(ref.get("path"), str) or "sha256" not in ref:
            raise ConfigError(f"scenario.json: inputs.{key}", "expected {path, sha256}", str(path))
        p = Path(ref["path"])
        if not p.is_file():
            raise ConfigError(key, f"{p} no longer exists (the run read it)", str(path))
        if sha256_file(p) != ref["sha256"]:
            raise ConfigError(key, f"{p} has changed since the run (SHA-256 differs)", str(path))
    if model_digest is not None and robot_model_sha256(build_robot(sc)) != model_digest:
        raise ConfigError(
            "robot.urdf",
            f"{sc.robot.urdf} now loads another model than the run's (a file it includes, or an "
            "argument, has changed: the loaded model's SHA-256 differs)",
            str(path),
        )
    return sc
