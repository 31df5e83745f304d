"""Logs as they come from ROS (issue 22): rosbag2 (sqlite3, MCAP), ROS 1 bags and JointState CSV.

The JointState messages carry the joints in alphabetical order (as the UR driver publishes
them); the estimate must equal the one from the same samples in the CSV log format.
"""

from __future__ import annotations

import numpy as np
import pytest
from ident_support import ur5, ur5_cli, with_friction

from adaptarm.cli import main
from adaptarm.identification.estimate import EstimateOptions, estimate
from adaptarm.identification.logs import read_log, write_log

OPTS = EstimateOptions(params="mass_com", offsets=True)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """A short synthetic log: a point load moved by a smooth multi-sine (exact model torques)."""
    from adaptarm.identification.regression import nominal_and_regressor
    from adaptarm.model.payload import Payload

    robot = with_friction(ur5(), 1.0)
    t = np.arange(0.0, 8.0, 2e-3)
    q0 = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    w = 2 * np.pi * np.array([0.21, 0.33, 0.27, 0.41, 0.37, 0.29])
    q = q0 + 0.5 * np.sin(w * t[:, None])
    qd = 0.5 * w * np.cos(w * t[:, None])
    qdd = -0.5 * w**2 * np.sin(w * t[:, None])
    tau, Y = nominal_and_regressor(robot, q, qd, qdd)
    tau = tau + Y @ Payload.point_mass(1.0, (0.0, 0.0, 0.1)).dynamic_parameters()
    tau += 0.05 * np.random.default_rng(3).standard_normal(tau.shape)
    path = tmp_path_factory.mktemp("ros") / "log.csv"
    write_log(path, t + 100.0, q, tau)
    return path, robot


def _messages(path):
    log = read_log(path, 6)
    names = list(ur5().joint_names)
    alpha = sorted(names)
    idx = [names.index(n) for n in alpha]
    return log, alpha, idx


def _write_bag(path, log, alpha, idx, kind):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if kind != "ros1" else Stores.ROS1_NOETIC)
    JS = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    msgs = []
    for k in range(len(log.t)):
        ns = int(round(log.t[k] * 1e9))
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        header = (
            Header(stamp=stamp, frame_id="") if kind != "ros1" else Header(seq=k, stamp=stamp, frame_id="")
        )
        msgs.append(
            (
                ns,
                JS(
                    header=header,
                    name=alpha,
                    position=log.q[k, idx],
                    velocity=np.zeros(0),
                    effort=log.tau[k, idx],
                ),
            )
        )
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        with Writer(path) as w:
            conn = w.add_connection("/joint_states", JS.__msgtype__, typestore=store)
            for ns, m in msgs:
                w.write(conn, ns, store.serialize_ros1(m, JS.__msgtype__))
        return
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as w:
        conn = w.add_connection("/joint_states", JS.__msgtype__, typestore=store)
        w.add_connection("/other", "std_msgs/msg/Header", typestore=store)
        for ns, m in msgs:
            w.write(conn, ns, store.serialize_cdr(m, JS.__msgtype__))


@pytest.mark.parametrize("kind", ["sqlite3", "mcap", "ros1"])
def test_bags_give_the_csv_estimate(log, kind, tmp_path):
    path, robot = log
    ref = estimate(path, robot, OPTS).record
    assert abs(ref["theta_hat"][0] - 1.0) < 0.02
    lg, alpha, idx = _messages(path)
    bag = tmp_path / ("joint.bag" if kind == "ros1" else "bag2")
    _write_bag(bag, lg, alpha, idx, kind)
    r = estimate(bag, robot, OPTS).record
    np.testing.assert_allclose(r["theta_hat"], ref["theta_hat"], rtol=1e-6, atol=1e-9)
    r2 = estimate(bag, robot, EstimateOptions(params="mass_com", offsets=True, topic="/joint_states")).record
    assert r2["theta_hat"] == r["theta_hat"]


def test_ros_csv_export_with_alphabetical_names(log, tmp_path):
    path, robot = log
    ref = estimate(path, robot, OPTS).record
    lg, alpha, idx = _messages(path)
    n = len(alpha)
    header = ["%time", "field.header.seq", "field.header.stamp", "field.header.frame_id"]
    header += [f"field.name{i}" for i in range(n)] + [f"field.position{i}" for i in range(n)]
    header += [f"field.effort{i}" for i in range(n)]
    lines = [",".join(header)]
    for k in range(len(lg.t)):
        ns = int(round(lg.t[k] * 1e9))
        row = [str(ns), str(k), str(ns), ""] + alpha + [f"{x:.10g}" for x in lg.q[k, idx]]
        lines.append(",".join(row + [f"{x:.10g}" for x in lg.tau[k, idx]]))
    csv = tmp_path / "joint_states.csv"
    csv.write_text("\n".join(lines) + "\n")
    r = estimate(csv, robot, OPTS).record
    np.testing.assert_allclose(r["theta_hat"], ref["theta_hat"], rtol=1e-6, atol=1e-9)


def test_columns_by_joint_name_in_any_order(log, tmp_path):
    path, robot = log
    ref = estimate(path, robot, OPTS).record
    lg, alpha, idx = _messages(path)
    cols = ["time_s"] + [f"q_{a}" for a in alpha] + [f"tau_{a}" for a in alpha]
    data = np.hstack([lg.t[:, None], lg.q[:, idx], lg.tau[:, idx]])
    named = tmp_path / "named.csv"
    np.savetxt(named, data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    r = estimate(named, robot, OPTS).record
    np.testing.assert_allclose(r["theta_hat"], ref["theta_hat"], rtol=1e-9)


def test_bag_errors_are_one_line(log, tmp_path, capsys):
    path, robot = log
    lg, alpha, idx = _messages(path)
    bag = tmp_path / "bag2"
    _write_bag(bag, lg, alpha, idx, "sqlite3")
    argv = ["estimate", str(bag), "--robot", "ur5", "--out", str(tmp_path / "o")]
    assert main(argv + ["--topic", "/nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "/joint_states" in err and "--topic" in err


@pytest.mark.parametrize(
    "text, expect",
    [
        ("0.0,1.0,2.0\n0.1,1.1,2.1\n", "is data, not a header"),
        ("time_s,q01_rad\n0,0\n", "name it q1_rad"),
        ("time_s," + "x" * 140000 + "\n0,0\n", "not a CSV row"),
    ],
)
def test_odd_files_give_one_line_errors(text, expect, tmp_path, capsys):
    f = tmp_path / "odd.csv"
    f.write_text(text)
    assert main(["estimate", str(f), "--robot", "ur5", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err and "Traceback" not in err


def test_a_log_without_motion_is_refused(tmp_path, capsys):
    f = tmp_path / "still.csv"
    t = np.arange(0, 5, 1e-3)
    q = np.tile([0.0, -1.57, 1.57, -1.57, -1.57, 0.0], (len(t), 1))
    write_log(f, t, q, np.zeros_like(q) + 1.0)
    assert main(["estimate", str(f), "--robot", "ur5", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no joint moves" in err


def test_friction_missing_from_the_model_is_named_and_estimated(log, tmp_path, capsys):
    """Joint 1 carries Coulomb and viscous friction far above its inertia torque; the model has none."""
    path, robot = log
    lg = read_log(path, 6)
    w = 2 * np.pi * 0.21
    qd1 = 0.5 * w * np.cos(w * (lg.t - 100.0))
    fc, fv = 8.0, 4.0  # N m, N m s/rad
    tau = lg.tau.copy()
    tau[:, 0] += fc * np.tanh(qd1 / 1e-3) + fv * qd1
    f = tmp_path / "friction.csv"
    write_log(f, lg.t, lg.q, tau)
    argv = ["estimate", str(f), "--robot", *ur5_cli(), "--params", "mass_com", "--offsets"]
    assert main(argv + ["--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "friction" in err and "tau1_Nm" in err and "kN m" not in err
    assert main(argv + ["--friction", "--out", str(tmp_path / "b")]) == 0
    import json

    r = json.loads((tmp_path / "b" / "estimate.json").read_text())
    fr = r["friction_corrections"]
    # the plant's own sigmoid friction (up to 1.2 N m) is missing from the model too
    assert abs(fr["coulomb_Nm"][0] - fc) < 1.5 and abs(fr["viscous_Nms"][0] - fv) < 0.25 * fv
    assert abs(r["theta_hat"][0] - 1.0) < 0.03


def test_columns_map_file(log, tmp_path, capsys):
    path, robot = log
    ref = estimate(path, robot, OPTS).record
    lg = read_log(path, 6)
    theirs = ["stamp"] + [f"pos{j}" for j in range(6)] + [f"trq{j}" for j in range(6)]
    odd = tmp_path / "odd.csv"
    np.savetxt(
        odd,
        np.hstack([lg.t[:, None], lg.q, lg.tau]),
        delimiter=",",
        header=",".join(theirs),
        comments="",
        fmt="%.10g",
    )
    ours = ["time_s"] + [f"q{j + 1}_rad" for j in range(6)] + [f"tau{j + 1}_Nm" for j in range(6)]
    cmap = tmp_path / "map.toml"
    cmap.write_text("[columns]\n" + "".join(f'{o} = "{t}"\n' for o, t in zip(ours, theirs, strict=True)))
    from adaptarm.identification.logs import read_column_map

    a = estimate(
        odd, robot, EstimateOptions(params="mass_com", offsets=True, columns=read_column_map(cmap))
    ).record
    np.testing.assert_allclose(a["theta_hat"], ref["theta_hat"], rtol=1e-9)
    cmap.write_text('[columns]\nq1_rad = "nope"\n')
    assert (
        main(["estimate", str(odd), "--robot", "ur5", "--columns", str(cmap), "--out", str(tmp_path / "p")])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--columns q1_rad" in err and "'nope'" in err


def test_plotjuggler_style_ros2_export(log, tmp_path):
    """A ROS 2 joint_states CSV as PlotJuggler writes it: ``__time`` and ``/joint_states/<joint>/effort``."""
    path, robot = log
    ref = estimate(path, robot, OPTS).record
    lg, alpha, idx = _messages(path)
    cols = (
        ["__time"]
        + [f"/joint_states/{a}/position" for a in alpha]
        + [f"/joint_states/{a}/effort" for a in alpha]
    )
    data = np.hstack([lg.t[:, None], lg.q[:, idx], lg.tau[:, idx]])
    f = tmp_path / "pj.csv"
    np.savetxt(f, data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    r = estimate(f, robot, OPTS).record
    np.testing.assert_allclose(r["theta_hat"], ref["theta_hat"], rtol=1e-9)
