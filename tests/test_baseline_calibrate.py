"""Baseline differencing and calibration with a known mass (issue 22).

Synthetic UR5 logs written by ``adaptarm run --log`` (the excitation played with 1.0 kg at
0.1 m, with 0.7 kg elsewhere and unloaded), degraded like real logs. The torque sensors of
joints 2-4 read ``tau / s`` with ``s`` = 1.15, 0.85, 1.15; the unloaded run is logged on its own
clock (shifted by 1.2345 s and cut at both ends).
"""

from __future__ import annotations

import dataclasses
import json
import tomllib

import numpy as np
import pinocchio as pin
import pytest
from ident_support import excite_ur5, simulate, ur5, ur5_urdf, with_friction

from adaptarm.base.errors import ConfigError
from adaptarm.cli import main
from adaptarm.identification.baseline import Baseline
from adaptarm.identification.calibrate import calibrate
from adaptarm.identification.estimate import EstimateOptions, estimate, load_robot
from adaptarm.identification.logs import degrade, read_log, write_log

SCALE = np.array([1.0, 1.15, 0.85, 1.15, 1.0, 1.0])  # logged torque = true torque / SCALE
SHIFT_S = 1.2345
OPTS = EstimateOptions(params="mass_com", offsets=True)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("baseline")
    traj = excite_ur5(d / "traj.csv")
    out = {"dir": d}
    cases = {
        "loaded": (1.0, (0.0, 0.0, 0.1)),
        "second": (0.7, (0.03, -0.02, 0.06)),
        "unloaded": (0.0, (0, 0, 0)),
    }
    for i, (key, (m, c)) in enumerate(cases.items()):
        run, _ = simulate(traj, mass_kg=m, com_m=c)
        clean = read_log(run.log, 6)
        cols, _ = degrade(clean.t, clean.q, clean.tau, clean.qd, np.random.default_rng(70 + i))
        t, q, tau = cols["t"], cols["q"], cols["tau"]
        if key == "unloaded":  # its own clock, and it starts later and ends earlier
            k = slice(300, len(t) - 200)
            t, q, tau = t[k] + SHIFT_S, q[k], tau[k]
        for name, s in (("", np.ones(6)), ("_scaled", SCALE)):
            out[key + name] = d / f"{key}{name}.csv"
            write_log(out[key + name], t, q, tau / s)
    (d / "robot.toml").write_text(f'[robot]\nurdf = "{ur5_urdf()}"\ntool_frame = "tool0"\n')
    return out


def _wrong_arm():
    """The UR5 with link masses and inertias alternately +-10 % and no friction at all."""
    robot = ur5()
    model = pin.Model(robot.bare_model)
    for i in range(1, model.njoints):
        f = 1.1 if i % 2 else 0.9
        I = model.inertias[i]
        model.inertias[i] = pin.Inertia(I.mass * f, I.lever, I.inertia * f)
    return dataclasses.replace(robot, model=model, _bare_model=model, friction=False, friction_model=None)


def test_baseline_cancels_a_wrong_arm_model(runs):
    wrong = _wrong_arm()
    base = Baseline(str(runs["unloaded"]))
    r = estimate(runs["loaded"], wrong, OPTS, base).record
    assert abs(r["theta_hat"][0] - 1.0) <= 0.01
    np.testing.assert_allclose(r["derived"]["com_m"], [0.0, 0.0, 0.1], atol=0.005)
    # the loaded arm lags its reference a few ms more than the unloaded one: the best offset holds it
    assert abs(r["baseline"]["time_offset_s"] - SHIFT_S) < 0.02
    assert r["baseline"]["rms_motion_difference_rad"] < 0.02
    assert r["verdict"] == "ok", r["warnings"]  # the arm model's errors are gone with the baseline
    without = estimate(runs["loaded"], wrong, OPTS).record  # the same model without the baseline
    assert abs(without["theta_hat"][0] - 1.0) > 5 * abs(r["theta_hat"][0] - 1.0)


def test_baseline_of_another_motion_is_refused(runs, tmp_path, capsys):
    other = tmp_path / "other.csv"
    log = read_log(runs["unloaded"], 6)
    q = log.q.copy()
    q[:, 0] += 0.2 * np.sin(2 * np.pi * 0.3 * log.t)  # joint 1 moves differently
    write_log(other, log.t, q, log.tau)
    argv = [
        "estimate",
        str(runs["loaded"]),
        "--baseline",
        str(other),
        "--robot",
        str(runs["dir"] / "robot.toml"),
    ]
    assert main(argv + ["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "rad rms" in err and "--baseline" in err
    assert not (tmp_path / "o").exists()


def test_calibrate_recovers_the_scales_and_a_second_load(runs, tmp_path, capsys):
    out = tmp_path / "cal"
    argv = ["calibrate", str(runs["loaded_scaled"]), "--baseline", str(runs["unloaded_scaled"])]
    argv += ["--robot", str(runs["dir"] / "robot.toml"), "--known-mass-kg", "1.0", "--out", str(out)]
    assert main(argv) == 0
    cal = json.loads((out / "calibration.json").read_text())
    s, sd = np.array(cal["torque_scale"]), np.array(cal["torque_scale_std"], dtype=float)
    loaded = [i for i, n in enumerate(cal["joint_names"]) if n in cal["joints_calibrated"]]
    kept = [i for i in range(6) if i not in loaded]
    assert kept and np.all(s[kept] == 1.0) and np.all(np.isnan(sd[kept]))  # kept factors: no error bar
    assert {1, 2, 3} <= set(loaded)
    np.testing.assert_allclose(s[loaded], SCALE[loaded], rtol=0.02)
    assert np.all(sd[loaded] > 0) and np.all(np.abs(s[loaded] - SCALE[loaded]) <= 4 * sd[loaded] + 0.005)
    np.testing.assert_allclose(cal["com_m"], [0.0, 0.0, 0.1], atol=0.005)
    table = tomllib.loads((out / "robot.toml").read_text())["robot"]
    assert table["torque_scale"] == pytest.approx(s.tolist())
    # loadable from any folder: the URDF path is absolute
    robot = load_robot(str(out / "robot.toml"))
    np.testing.assert_allclose(robot.drive["torque_scale"], s)
    est = tmp_path / "est"
    argv = ["estimate", str(runs["second_scaled"]), "--baseline", str(runs["unloaded_scaled"])]
    assert (
        main(
            argv
            + ["--robot", str(out / "robot.toml"), "--params", "mass_com", "--offsets", "--out", str(est)]
        )
        == 0
    )
    r = json.loads((est / "estimate.json").read_text())
    assert abs(r["theta_hat"][0] - 0.7) <= 0.007
    assert r["verdict"] == "ok", r["warnings"]
    # uncalibrated, the same estimate is not ok
    argv = ["estimate", str(runs["second_scaled"]), "--baseline", str(runs["unloaded_scaled"]), "--strict"]
    argv += ["--robot", str(runs["dir"] / "robot.toml"), "--params", "mass_com", "--offsets"]
    assert main(argv + ["--out", str(tmp_path / "raw")]) == 1
    assert json.loads((tmp_path / "raw" / "estimate.json").read_text())["verdict"] == "joints_disagree"


def test_calibrate_with_a_given_com_and_bad_input(runs, tmp_path, capsys):
    model = with_friction(ur5(), 1.1)
    cal = calibrate(
        runs["loaded_scaled"], Baseline(str(runs["unloaded_scaled"])), model, 1.0, (0.0, 0.0, 0.1)
    )
    assert cal.record["com_given"] and cal.record["com_m"] == [0.0, 0.0, 0.1]
    np.testing.assert_allclose(cal.torque_scale[1:4], SCALE[1:4], rtol=0.02)
    argv = ["calibrate", str(runs["loaded"]), "--baseline", str(runs["unloaded"]), "--robot", "ur5"]
    assert main(argv + ["--known-mass-kg", "-1", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--known-mass-kg" in err


def test_robot_file_drive_keys(tmp_path):
    urdf = ur5_urdf()
    f = tmp_path / "r.toml"
    f.write_text(
        f'[robot]\nurdf = "{urdf}"\ntool_frame = "tool0"\narmature_kgm2 = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]\n'
    )
    robot = load_robot(str(f))
    np.testing.assert_allclose(robot.model.armature, [0.1, 0.2, 0.3, 0, 0, 0])
    np.testing.assert_allclose(robot.bare_model.armature, [0.1, 0.2, 0.3, 0, 0, 0])
    assert robot.drive == {}
    for bad in (
        "torque_scale = [1, 1, 1]",
        "torque_scale = [1, 1, 0, 1, 1, 1]",
        "armature_kgm2 = [0, 0, -1, 0, 0, 0]",
    ):
        f.write_text(f'[robot]\nurdf = "{urdf}"\ntool_frame = "tool0"\n{bad}\n')
        with pytest.raises(ConfigError, match="robot." + bad.split(" ")[0]):
            load_robot(str(f))


def test_current_columns_with_torque_constants(runs, tmp_path):
    log = read_log(runs["loaded"], 6)
    k = np.array([10.0, 20.0, 15.0, 5.0, 5.0, 5.0])  # N m per A, gear ratio included
    cur = tmp_path / "cur.csv"
    header = (
        "time_s,"
        + ",".join(f"q{i + 1}_rad" for i in range(6))
        + ","
        + ",".join(f"current{i + 1}_A" for i in range(6))
    )
    data = np.hstack([log.t[:, None], log.q, log.tau / k])
    np.savetxt(cur, data, delimiter=",", header=header, comments="", fmt="%.10g")
    robot_file = tmp_path / "r.toml"
    robot_file.write_text(
        f'[robot]\nurdf = "{ur5_urdf()}"\ntool_frame = "tool0"\ntorque_constant_Nm_per_A = {k.tolist()}\n'
    )
    robot = dataclasses.replace(load_robot(str(robot_file)))
    robot = dataclasses.replace(with_friction(robot, 1.1), drive=robot.drive)
    a = estimate(cur, robot, OPTS).record
    b = estimate(runs["loaded"], with_friction(ur5(), 1.1), OPTS).record
    np.testing.assert_allclose(a["theta_hat"], b["theta_hat"], rtol=1e-6, atol=1e-8)
    with pytest.raises(Exception, match="torque_constant_Nm_per_A"):
        estimate(cur, with_friction(ur5(), 1.1), OPTS)


def test_drake_rotor_inertia_becomes_armature(tmp_path):
    text = ur5_urdf().read_text()
    tr = (
        '<transmission name="t2"><joint name="shoulder_lift_joint"/>'
        '<actuator name="m2"><drake:rotor_inertia value="0.0002"/><drake:gear_ratio value="100"/></actuator>'
        "</transmission>"
    )
    text = text.replace("</robot>", tr + "</robot>")
    text = text.replace("<robot ", '<robot xmlns:drake="http://drake.mit.edu" ', 1)
    urdf = tmp_path / "ur5_drake.urdf"
    urdf.write_text(text)
    robot = load_robot(str(urdf), "tool0")
    np.testing.assert_allclose(robot.model.armature, [0, 2.0, 0, 0, 0, 0])  # 2e-4 kg m^2 x 100^2
    f = tmp_path / "r.toml"
    f.write_text(f'[robot]\nurdf = "{urdf.name}"\ntool_frame = "tool0"\narmature_kgm2 = [0, 1, 0, 0, 0, 0]\n')
    np.testing.assert_allclose(load_robot(str(f)).model.armature, [0, 1, 0, 0, 0, 0])  # the key wins
    plain = load_robot(str(ur5_urdf()), "tool0")
    np.testing.assert_allclose(plain.model.armature, 0.0)


def test_calibrated_robot_file_loads_from_any_folder(tmp_path):
    from adaptarm.identification.calibrate import robot_table

    src = tmp_path / "arm"
    src.mkdir()
    (src / "meshes").mkdir()
    (src / "robot.toml").write_text('[robot]\nurdf = "arm.urdf"\ntool_frame = "tool0"\nmesh_dir = "meshes"\n')
    (src / "arm.urdf").write_text(ur5_urdf().read_text())
    table = robot_table(str(src / "robot.toml"), None)
    assert table["urdf"] == str((src / "arm.urdf").resolve())
    assert table["mesh_dir"] == str((src / "meshes").resolve())
    assert table["tool_frame"] == "tool0"  # a name, not a path
    assert robot_table(str(ur5_urdf()), "tool0") == {"urdf": str(ur5_urdf().resolve()), "tool_frame": "tool0"}
    assert robot_table("ur5", None) == {"name": "ur5"}
