"""Joint logs as ROS records come: ``sensor_msgs/JointState`` from bags and CSV exports.

* Bags: ROS 2 (rosbag2, sqlite3 or MCAP storage) and ROS 1 ``.bag`` files, read with the
  ``rosbags`` library (``rosbags.highlevel.AnyReader``, types from the bag). The topic is
  ``--topic`` (default: the only ``sensor_msgs/msg/JointState`` topic). The time is the
  message's ``header.stamp`` (the bag's receive time when the stamp is zero).
* CSV: the ``rostopic echo -p`` / ``ros2 bag`` export layout, one row per message with the
  columns ``field.name0..``, ``field.position0..``, ``field.velocity0..``, ``field.effort0..``
  and the stamp in ``field.header.stamp`` (or ``%time``), in nanoseconds.

Joints are mapped by name to the model's order (drivers often publish them alphabetically);
``effort`` is the joint torque [N m], ``position`` [rad], ``velocity`` [rad/s].
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.identification.logs import JointLog

__all__ = ["is_bag", "is_ros_csv", "JOINT_STATE_TYPES", "read_bag", "read_ros_csv"]

JOINT_STATE_TYPES = ("sensor_msgs/msg/JointState", "sensor_msgs/JointState")


def is_bag(path: Path) -> bool:
    """A ROS 1 ``.bag``, a rosbag2 folder, or a rosbag2 ``.db3`` / ``.mcap`` file."""
    return path.suffix in (".bag", ".db3", ".mcap") or (path.is_dir() and (path / "metadata.yaml").is_file())


def is_ros_csv(header: list[str]) -> bool:
    return "field.name0" in header and "field.position0" in header


def _order(names: list[str], joint_names, source: str, where: str) -> np.ndarray:
    missing = [j for j in joint_names if j not in names]
    if missing:
        raise ConfigError(
            where, f"has no joint {missing[0]!r} of the model (it has {', '.join(names)})", source
        )
    return np.array([names.index(j) for j in joint_names])


def _log(t, q, qd, tau, source) -> JointLog:
    t = np.asarray(t, float)
    order = np.argsort(t, kind="stable")
    qd = None if qd is None else np.asarray(qd, float)[order]
    return JointLog(
        t[order],
        np.asarray(q, float)[order],
        qd,
        np.asarray(tau, float)[order],
        np.arange(1, len(t) + 1),
        source,
    )


def read_bag(path: str | Path, joint_names, topic: str | None = None) -> JointLog:
    """``sensor_msgs/JointState`` messages of a bag as a log (module notes)."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    source = str(path)
    bag = (
        path.parent
        if path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file()
        else path
    )
    try:
        reader = AnyReader([bag])
        reader.open()
    except Exception as exc:  # rosbags raises its own error types per format
        raise ConfigError("log", f"not a readable ROS bag ({exc})", source) from None
    try:
        return _joint_states(reader, joint_names, topic, source)
    finally:
        reader.close()


def _joint_states(reader, joint_names, topic: str | None, source: str) -> JointLog:
    if True:
        conns = [
            c
            for c in reader.connections
            if c.msgtype in JOINT_STATE_TYPES and (topic is None or c.topic == topic)
        ]
        topics = sorted({c.topic for c in conns})
        if not topics:
            have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})) or "none"
            want = (
                f"topic {topic!r} of type sensor_msgs/JointState"
                if topic
                else "a sensor_msgs/JointState topic"
            )
            raise ConfigError("--topic", f"the bag has no {want}; its topics: {have}", source)
        if len(topics) > 1:
            raise ConfigError(
                "--topic", f"the bag has several JointState topics ({', '.join(topics)}): choose one", source
            )
        t, q, qd, tau, order = [], [], [], [], None
        for conn, stamp_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if order is None:
                order = _order(list(msg.name), joint_names, source, f"topic {topics[0]}")
            st = msg.header.stamp
            ns = int(st.sec) * 1_000_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))
            t.append((ns or stamp_ns) * 1e-9)
            q.append(np.asarray(msg.position)[order])
            qd.append(np.asarray(msg.velocity)[order] if len(msg.velocity) else None)
            tau.append(np.asarray(msg.effort)[order] if len(msg.effort) else None)
    if any(x is None for x in tau):
        raise ConfigError(
            f"topic {topics[0]}", "messages without effort: the joint torques are needed", source
        )
    vel = None if any(v is None for v in qd) else qd
    if len(t) < 2:
        raise ConfigError("log", f"has {len(t)} JointState messages; need many more", source)
    return _log(t, q, vel, tau, source)


def read_ros_csv(text: str, joint_names, source: str) -> JointLog:
    """A JointState CSV export (module notes)."""
    rows = list(csv.reader(io.StringIO(text)))
    header = [h.strip() for h in rows[0]]
    col = {h: i for i, h in enumerate(header)}
    stamp = "field.header.stamp" if "field.header.stamp" in col else "%time" if "%time" in col else None
    if stamp is None:
        raise ConfigError("column field.header.stamp", "missing from the JointState export", source)
    n_msg = sum(1 for h in header if h.startswith("field.name"))
    t, q, qd, tau, order = [], [], [], [], None
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            names = [row[col[f"field.name{i}"]].strip() for i in range(n_msg)]
            if order is None:
                order = _order(names, joint_names, source, f"line {lineno}, field.name*")
            get = lambda kind, row=row, order=order: np.array(  # noqa: E731
                [float(row[col[f"field.{kind}{i}"]]) for i in range(n_msg)]
            )[order]
            t.append(int(row[col[stamp]]) * 1e-9)
            q.append(get("position"))
            tau.append(get("effort"))
            qd.append(get("velocity") if "field.velocity0" in col else None)
        except (ValueError, IndexError, KeyError) as exc:
            raise ConfigError(f"line {lineno}", f"not a JointState row ({exc})", source) from None
    if len(t) < 2:
        raise ConfigError("log", f"has {len(t)} data rows; need many more", source)
    return _log(t, q, None if any(v is None for v in qd) else qd, tau, source)
