"""The joint log format: strict reading, writing, and a seeded real-log degradation.

A log is a CSV file with a header row and one row per sample (``docs/logs.md``):

``time_s, q1_rad .. qn_rad, [qd1_rad_s .. qdn_rad_s,] tau1_Nm .. taun_Nm``

Joint order is the robot model's. ``tau`` is the measured joint torque, gravity included.
Columns may come in any order; other columns are ignored. Every problem is a one-line
:class:`~adaptarm.base.errors.ConfigError` naming the file, the line and the column.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adaptarm.base.errors import ConfigError

__all__ = [
    "column_names",
    "Degradation",
    "degrade",
    "JointLog",
    "log_from_result",
    "MAX_LOG_BYTES",
    "read_column_map",
    "read_log",
    "write_log",
]

_JOINT_COL = re.compile(r"^(q|qd|tau)([1-9]\d*)_(rad|rad_s|Nm)$")
_CURRENT_COL = re.compile(r"^current([1-9]\d*)_A$")
_UNITS = {"q": "rad", "qd": "rad_s", "tau": "Nm"}


def column_names(n: int, *, velocities: bool) -> list[str]:
    """The header of an ``n``-joint log."""
    cols = ["time_s"] + [f"q{i + 1}_rad" for i in range(n)]
    if velocities:
        cols += [f"qd{i + 1}_rad_s" for i in range(n)]
    return cols + [f"tau{i + 1}_Nm" for i in range(n)]


MAX_LOG_BYTES = 2 * 1024**3  # read into memory whole: about 10 million rows of a 7-joint arm


@dataclass(frozen=True)
class JointLog:
    """A log as read from disk (rows in file order, nothing dropped).

    Attributes
    ----------
    t : ndarray (N,)
        Host time stamps [s].
    q, tau : ndarray (N, n)
        Joint positions [rad] and measured joint torques [N m].
    qd : ndarray (N, n) or None
        Measured joint velocities [rad/s], if the log has them.
    lines : ndarray (N,) of int
        File line of each row (the header is line 1), for error messages.
    source : str
        The file name.
    ignored_columns : tuple of str
        Columns that are not part of the format.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray | None
    tau: np.ndarray
    lines: np.ndarray
    source: str = ""
    ignored_columns: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return self.q.shape[1]

    def rows(self, keep: np.ndarray) -> JointLog:
        """The log restricted to the rows selected by ``keep`` (index or boolean array)."""
        return JointLog(
            self.t[keep],
            self.q[keep],
            None if self.qd is None else self.qd[keep],
            self.tau[keep],
            self.lines[keep],
            self.source,
            self.ignored_columns,
        )


def _csv_rows(reader, source: str):
    """The rows of ``reader``; a malformed CSV (a field over the csv module's limit) is a one-line error."""
    try:
        yield from reader
    except csv.Error as exc:
        raise ConfigError(f"line {reader.line_num}", f"not a CSV row: {exc}", source) from None


def _joint_columns(header: list[str], n_robot: int, source: str) -> tuple[dict[str, int], bool, tuple]:
    index: dict[str, int] = {}
    for i, name in enumerate(header):
        name = name.strip()
        if name in index:
            raise ConfigError(f"column {name}", "appears twice in the header", source)
        index[name] = i
    for name in index:
        bad = re.match(r"^(q|qd|tau)0+(\d+)_(rad|rad_s|Nm)$", name)
        if bad:
            good = f"{bad.group(1)}{int(bad.group(2))}_{bad.group(3)}"
            raise ConfigError(
                f"column {name}",
                f"joint numbers have no leading zeros: name it {good} (docs/logs.md)",
                source,
            )
    if "time_s" not in index:
        raise ConfigError("column time_s", "missing from the header", source)
    found: dict[str, set[int]] = {"q": set(), "qd": set(), "tau": set()}
    for name in index:
        m = _JOINT_COL.match(name)
        if m and m.group(2) != str(int(m.group(2))):
            raise ConfigError(
                f"column {name}",
                f"joint numbers start at 1 without a leading zero: {m.group(1)}{int(m.group(2))}_...",
                source,
            )
        if m and _UNITS[m.group(1)] == m.group(3):
            found[m.group(1)].add(int(m.group(2)))
    n_log = max(found["q"] | found["tau"] | {0})
    if n_log != n_robot:
        kind = "q" if found["q"] and max(found["q"]) == n_log else "tau"
        raise ConfigError(
            f"column {kind}{n_log}_{_UNITS[kind]}" if n_log > n_robot else f"column q{n_robot}_rad",
            f"wrong joint count: the log has {n_log} joints, the robot model {n_robot}",
            source,
        )
    for kind in ("q", "tau"):
        for j in range(1, n_robot + 1):
            if j not in found[kind]:
                raise ConfigError(f"column {kind}{j}_{_UNITS[kind]}", "missing from the header", source)
    velocities = bool(found["qd"])
    if velocities:
        for j in range(1, n_robot + 1):
            if j not in found["qd"]:
                raise ConfigError(
                    f"column qd{j}_rad_s", "missing (give all joint velocities or none)", source
                )
    wanted = set(column_names(n_robot, velocities=velocities))
    ignored = tuple(c for c in index if c not in wanted)
    return index, velocities, ignored


def read_log(
    path: str | Path,
    n_joints: int,
    *,
    torque_constant_Nm_per_A: np.ndarray | None = None,
    joint_names: tuple[str, ...] | list[str] | None = None,
    columns: dict[str, str] | None = None,
) -> JointLog:
    """Read and validate a log for an ``n_joints`` robot.

    ``columns`` maps adaptarm's column names to the log's (``{"q1_rad": "shoulder_pos"}``,
    ``--columns MAP.toml``).

    With ``joint_names``, columns may be named ``q_<joint>``, ``qd_<joint>``, ``tau_<joint>``
    (any order). Without torque columns, ``current{i}_A`` columns times
    ``torque_constant_Nm_per_A`` (joint torque per motor ampere) are the torques.

    Raises
    ------
    ConfigError
        Missing file or column, wrong joint count, a row of the wrong length, a value that is
        not a finite number; the message names the line and column.
    """
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise ConfigError("log", f"file not found: {path}")
    size = path.stat().st_size
    if size > MAX_LOG_BYTES:
        raise ConfigError(
            "log",
            f"{size / 1024**3:.1f} GiB; at most {MAX_LOG_BYTES / 1024**3:.0f} GiB (cut it first)",
            source,
        )
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (spreadsheet export) is dropped
    except UnicodeDecodeError:
        raise ConfigError("log", "not a UTF-8 text file", source) from None
    reader = _csv_rows(csv.reader(io.StringIO(text)), source)
    header = next(reader, None)
    if not header:
        raise ConfigError("log", "empty file (expected a header row)", source)
    if len(header) == 1 and any(sep in header[0] for sep in ";\t "):
        raise ConfigError("log", "the header has one column: the file must be comma-separated", source)
    header = _mapped(header, columns, source)
    _refuse_headerless(header, n_joints, source)
    if "field.name0" in header:  # a ROS JointState CSV export
        from adaptarm.identification.ros import read_ros_csv

        if not joint_names:
            raise ConfigError("log", "a JointState export needs the model's joint names", source)
        return read_ros_csv(text, joint_names, source)
    header = _named_columns([h.strip() for h in header], joint_names)
    header, current = _current_columns(header, n_joints, torque_constant_Nm_per_A, source)
    index, velocities, ignored = _joint_columns(header, n_joints, source)
    cols = column_names(n_joints, velocities=velocities)
    take = [index[c] for c in cols]
    width = len(header)
    data = _fast_table(text, width)
    if data is not None:  # numpy's C parser; any problem falls through to the checking loop
        data = data[:, take]
        lines = np.arange(2, len(data) + 2)
        if len(data) >= 2:
            return _scaled(_split(data, lines, n_joints, velocities, source, ignored), current)
    try:
        values, lines = _checked_rows(reader, width, cols, take, source)
    except csv.Error as exc:
        raise ConfigError("log", f"unreadable CSV ({exc})", source) from None
    if len(values) < 2:
        raise ConfigError("log", f"has {len(values)} data rows; need many more", source)
    log = _split(np.asarray(values, dtype=float), np.asarray(lines), n_joints, velocities, source, ignored)
    return _scaled(log, current)


def _checked_rows(reader, width, cols, take, source):
    values: list[list[float]] = []
    lines: list[int] = []
    for lineno, row in enumerate(reader, start=2):
        if not row or (len(row) == 1 and not row[0].strip()):
            continue  # blank line
        if len(row) != width:
            raise ConfigError(f"line {lineno}", f"has {len(row)} fields, the header {width}", source)
        out = []
        for c, i in zip(cols, take, strict=True):
            cell = row[i].strip()
            try:
                v = float(cell)
            except ValueError:
                raise ConfigError(f"line {lineno}, column {c}", f"not a number: {cell!r}", source) from None
            if not math.isfinite(v):
                raise ConfigError(f"line {lineno}, column {c}", f"not a finite number: {cell!r}", source)
            out.append(v)
        values.append(out)
        lines.append(lineno)
    return values, lines


def _scaled(log: JointLog, current: np.ndarray | None) -> JointLog:
    """Motor currents (read into ``tau``) times the torque constants."""
    return log if current is None else dataclasses.replace(log, tau=log.tau * current[None, :])


def _mapped(header: list[str], columns: dict[str, str] | None, source: str) -> list[str]:
    """The header with the log's names replaced by adaptarm's (``--columns``)."""
    if not columns:
        return header
    stripped = [h.strip() for h in header]
    rename = {}
    for ours, theirs in columns.items():
        if theirs not in stripped:
            raise ConfigError(f"--columns {ours}", f"the log has no column {theirs!r}", source)
        rename[theirs] = ours
    return [rename.get(h, h) for h in stripped]


def read_column_map(path: str | Path) -> dict[str, str]:
    """A ``--columns`` file: a ``[columns]`` table of ``adaptarm_name = "log column"``."""
    import tomllib

    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("--columns", f"file not found: {path}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("--columns", f"not a TOML file ({exc})", str(path)) from None
    table = raw.get("columns")
    if not isinstance(table, dict) or not table:
        raise ConfigError("--columns", 'needs a [columns] table, e.g. q1_rad = "shoulder_pos"', str(path))
    for k, v in table.items():
        if not isinstance(v, str):
            raise ConfigError(
                f"columns.{k}", f"must be the log's column name (a string), got {v!r}", str(path)
            )
    return dict(table)


def _refuse_headerless(header: list[str], n: int, source: str) -> None:
    def number(x: str) -> bool:
        try:
            float(x)
        except ValueError:
            return False
        return True

    if header and all(number(h) for h in header):
        raise ConfigError(
            "log, line 1",
            "is data, not a header: the first line must name the columns, "
            f"e.g. {','.join(column_names(n, velocities=False))} (docs/logs.md)",
            source,
        )


_TOPIC_COL = re.compile(r"^(?:.*/)?([^/]+)/(position|velocity|effort)$")  # PlotJuggler-style export
_TOPIC_KIND = {"position": "q", "velocity": "qd", "effort": "tau"}


def _named_columns(header: list[str], joint_names) -> list[str]:
    """``q_<joint>`` / ``qd_<joint>`` / ``tau_<joint>`` and ``/joint_states/<joint>/position``
    (``velocity``, ``effort``; time ``__time``) renamed to the model-order columns."""
    if not joint_names:
        return header
    pos = {name: i + 1 for i, name in enumerate(joint_names)}
    out = []
    for h in header:
        kind, _, joint = h.partition("_")
        topic = _TOPIC_COL.match(h)
        if kind in _UNITS and joint in pos and not _JOINT_COL.match(h):
            h = f"{kind}{pos[joint]}_{_UNITS[kind]}"
        elif topic and topic.group(1) in pos:
            k = _TOPIC_KIND[topic.group(2)]
            h = f"{k}{pos[topic.group(1)]}_{_UNITS[k]}"
        elif h == "__time" and "time_s" not in header:
            h = "time_s"
        out.append(h)
    return out


def _current_columns(header: list[str], n: int, k_Nm_per_A, source: str):
    """Header with ``current{i}_A`` read as ``tau{i}_Nm`` when there are no torque columns."""
    has_tau = any(h.startswith("tau") and _JOINT_COL.match(h) for h in header)
    cur = [h for h in header if _CURRENT_COL.match(h)]
    if has_tau or not cur:
        return header, None
    if k_Nm_per_A is None:
        raise ConfigError(
            f"column {cur[0]}",
            "motor currents without torque columns: give robot.torque_constant_Nm_per_A in the robot file",
            source,
        )
    renamed = [f"tau{_CURRENT_COL.match(h).group(1)}_Nm" if _CURRENT_COL.match(h) else h for h in header]
    return renamed, np.asarray(k_Nm_per_A, dtype=float)


def _fast_table(text: str, width: int) -> np.ndarray | None:
    """The data rows via ``np.loadtxt`` if they are all finite numbers and no line is blank."""
    body = text.split("\n", 1)[1] if "\n" in text else ""
    if "\n\n" in body.rstrip("\n") or not body.strip():
        return None
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=float)
    except ValueError:
        return None
    if data.shape[1] != width or not np.all(np.isfinite(data)):
        return None
    return data


def _split(data, lines, n, velocities, source, ignored) -> JointLog:
    q = data[:, 1 : 1 + n]
    qd = data[:, 1 + n : 1 + 2 * n] if velocities else None
    tau = data[:, -n:]
    return JointLog(
        data[:, 0].copy(), q.copy(), None if qd is None else qd.copy(), tau.copy(), lines, source, ignored
    )


def write_log(
    path: str | Path | None,
    t: np.ndarray,
    q: np.ndarray,
    tau: np.ndarray,
    qd: np.ndarray | None = None,
) -> str:
    """Write a log (atomically if ``path`` is given) and return its text.

    Values are written with 10 significant digits (``%.10g``), which keeps sub-microsecond
    time stamps and sub-microradian positions.
    """
    t = np.asarray(t, dtype=float)
    q, tau = np.atleast_2d(q), np.atleast_2d(tau)
    n = q.shape[1]
    parts = [t[:, None], q] + ([np.atleast_2d(qd)] if qd is not None else []) + [tau]
    table = np.hstack(parts)
    buf = io.StringIO()
    buf.write(",".join(column_names(n, velocities=qd is not None)) + "\n")
    np.savetxt(buf, table, fmt="%.10g", delimiter=",")
    text = buf.getvalue()
    if path is not None:
        from adaptarm.output.io import atomic_write_text

        atomic_write_text(Path(path), text)
    return text


@dataclass(frozen=True)
class Degradation:
    """How :func:`degrade` spoils a clean simulated log to look like a real one.

    Defaults are the figures of the real 7-joint log in issue 15.

    Parameters
    ----------
    torque_noise_std_Nm : float
        White Gaussian torque noise.
    torque_quantum_Nm : float
        Torque quantisation step (0: none).
    offset_max_Nm : float
        Constant per-joint offsets drawn uniformly in ``[-offset_max, offset_max]``.
    repeated_fraction : float
        Fraction of rows written twice (an exact copy right after the original).
    jitter_s : float
        Time stamps get uniform noise in ``[-jitter, jitter]`` (kept increasing).
    drop_velocities : bool
        Remove the velocity columns (the estimator differentiates positions).
    """

    torque_noise_std_Nm: float = 0.1
    torque_quantum_Nm: float = 0.037
    offset_max_Nm: float = 0.5
    repeated_fraction: float = 0.05
    jitter_s: float = 0.3e-3
    drop_velocities: bool = True


def degrade(
    t: np.ndarray,
    q: np.ndarray,
    tau: np.ndarray,
    qd: np.ndarray | None,
    rng: np.random.Generator,
    spec: Degradation | None = None,
) -> tuple[dict[str, np.ndarray | None], np.ndarray]:
    """Make a clean log look like a real one; returns the new columns and the offsets used.

    Order of the steps: offsets, noise, quantisation (so the offset is inside the quantised
    signal, as in a sensor), time-stamp jitter, repeated rows.

    Returns
    -------
    columns : dict with ``t``, ``q``, ``qd`` (None if dropped) and ``tau``
    offsets_Nm : ndarray (n,)
    """
    spec = spec or Degradation()
    t = np.asarray(t, dtype=float)
    n = q.shape[1]
    offsets = rng.uniform(-spec.offset_max_Nm, spec.offset_max_Nm, n)
    tau = tau + offsets + spec.torque_noise_std_Nm * rng.standard_normal(tau.shape)
    if spec.torque_quantum_Nm > 0:
        tau = np.round(tau / spec.torque_quantum_Nm) * spec.torque_quantum_Nm
    dt = np.min(np.diff(t)) if len(t) > 1 else 1.0
    jitter = min(spec.jitter_s, 0.45 * dt)  # keep the stamps increasing
    t = t + rng.uniform(-jitter, jitter, len(t))
    qd = None if spec.drop_velocities else qd
    reps = rng.random(len(t)) < spec.repeated_fraction
    idx = np.repeat(np.arange(len(t)), np.where(reps, 2, 1))
    cols = {"t": t[idx], "q": q[idx], "qd": None if qd is None else qd[idx], "tau": tau[idx]}
    return cols, offsets


def log_from_result(
    res,
    measurement,
    rng: np.random.Generator,
    *,
    torque_noise_std_Nm: float = 0.0,
    torque_resolution_Nm: float = 0.0,
) -> dict[str, np.ndarray | None]:
    """The sensor view of a simulation, as log columns (what ``adaptarm run --log`` writes).

    Positions get the scenario's position noise and encoder quantisation, velocities (only
    when ``measurement.mode`` measures them) its velocity noise, and the applied joint torque
    (gravity included, held over each sample period) the torque noise and quantisation.

    Parameters
    ----------
    res : SimResult
    measurement : MeasurementModel or scenarios.MeasurementSection
    rng : numpy.random.Generator
    """
    q = res.q + measurement.position_noise_std_rad * rng.standard_normal(res.q.shape)
    if measurement.position_resolution_rad > 0:
        q = np.round(q / measurement.position_resolution_rad) * measurement.position_resolution_rad
    qd = None
    if measurement.mode == "position_velocity":
        qd = res.qd + measurement.velocity_noise_std_rad_s * rng.standard_normal(res.qd.shape)
    tau = res.tau + torque_noise_std_Nm * rng.standard_normal(res.tau.shape)
    if torque_resolution_Nm > 0:
        tau = np.round(tau / torque_resolution_Nm) * torque_resolution_Nm
    return {"t": res.t, "q": q, "qd": qd, "tau": tau}
