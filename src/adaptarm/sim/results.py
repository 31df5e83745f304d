"""Simulation results: named arrays, metrics, CSV export and a standard plot."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from adaptarm.base import memo
from adaptarm.base.arrays import as_rows
from adaptarm.base.units import DEG_PER_RAD
from adaptarm.model.robots import Robot
from adaptarm.sim.metrics import peak_abs, relative_band_entry_time_s, rms, settling_time_s

__all__ = ["SimResult"]


def _tool_position(robot: Robot, q: np.ndarray) -> list[float]:
    """``robot.tool_position(q)`` as a list; in a sweep worker in a Pinocchio ``Data`` kept per
    thread for the robot's bare model (a payload changes no size of it), not a new one a run."""
    model, bare = robot.model, robot.bare_model
    if memo.active() is None or (model.njoints, model.nq, model.nv) != (bare.njoints, bare.nq, bare.nv):
        return robot.tool_position(q).tolist()
    import pinocchio as pin

    data = memo.memoized("kinematics_data", (bare,), threading.get_ident(), bare.createData)
    pin.forwardKinematics(model, data, np.asarray(q, dtype=float))  # every joint's pose anew
    return np.array((data.oMi[robot.tool_joint_id] * robot.tool_placement).translation).tolist()


@dataclass(repr=False)
class SimResult:
    """Output of :func:`adaptarm.sim.loop.simulate`.

    Attributes
    ----------
    t : ndarray (N,)
        Sample instants [s].
    q, qd : ndarray (N, n)
        True plant state at the samples [rad, rad/s].
    q_ref, qd_ref, qdd_ref, r : ndarray (N, n)
        Reference and command.
    tau : ndarray (N, n)
        Torque applied over the following sample period [N m].
    signals : dict[str, ndarray]
        Controller signals per sample (``theta_hat``, ``P``, ...) and ``theta_true``.
    step_time_ns : ndarray (N,)
        Wall time of each controller step.
    status : str
        The most severe of ``flags``, or ``"ok"`` (:data:`adaptarm.sim.verdict.STATUSES`).
    flags : tuple of str
        Every verdict that applies to the run (:func:`adaptarm.sim.verdict.judge`).
    reasons : dict[str, str]
        One line per flag: why it applies.
    message : str
        One reason per flag, most severe first (why the run stopped early, why its estimate ran away, ...).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    r: np.ndarray
    tau: np.ndarray
    signals: dict[str, np.ndarray]
    step_time_ns: np.ndarray
    robot: Robot
    controller_name: str
    parameter_names: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""
    flags: tuple[str, ...] = ()
    reasons: dict[str, str] = field(default_factory=dict)
    wall_time_s: float = 0.0

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``q_ref - q`` (N, n) [rad]."""
        return self.q_ref - self.q

    def tool_positions(self) -> np.ndarray:
        """World position of the tool point at every sample, shape (N, 3) [m]."""
        import pinocchio as pin

        model = self.robot.bare_model
        data = model.createData()
        j, x = self.robot.tool_joint_id, self.robot.tool_placement
        out = np.empty((len(self.t), 3))
        for k, qk in enumerate(self.q):
            pin.forwardKinematics(model, data, qk)
            out[k] = (data.oMi[j] * x).translation
        return out

    def settling_time_s(self, tol: float = 0.02) -> float | None:
        """Time after which every moving joint stays within ``tol`` of its move to the final reference."""
        if len(self.t) < 2:
            return None
        return settling_time_s(self.t, self.q, self.q[0], self.q_ref[-1], tol)

    def estimate_within_after_s(self, rel_tol: float = 0.02, abs_floor: float = 1e-3) -> float | None:
        """Time after which every estimated parameter stays within ``rel_tol`` of the truth.

        ``None`` when the run diverged (its logs stop at the offending sample) or when the
        estimate ends outside the band; a non-finite estimate is never within it.
        """
        if "theta_hat" not in self.signals or "theta_true" not in self.signals or self.status == "diverged":
            return None
        return relative_band_entry_time_s(
            self.t, self.signals["theta_hat"], self.signals["theta_true"], rel_tol, abs_floor
        )

    def metrics(self) -> dict[str, Any]:
        """Summary numbers (JSON-serialisable); see ``docs/scenarios.md`` for each key."""
        e = self.error  # a new array (q_ref - q): scaled in place, let go before the other metrics
        e *= DEG_PER_RAD
        n = len(e)
        err_max, err_rms = (peak_abs(e).tolist(), rms(e).tolist()) if n else (None, None)
        del e
        m: dict[str, Any] = dict(self.meta)
        m.update(
            status=self.status,
            flags=list(self.flags),
            flag_reasons={f: self.reasons.get(f, "") for f in self.flags},
            message=self.message,
            samples=len(self.t),
            max_abs_tracking_error_deg=err_max,
            rms_tracking_error_deg=err_rms,
            peak_abs_torque_Nm=peak_abs(self.tau).tolist() if n else None,
            rms_torque_Nm=rms(self.tau).tolist() if n else None,
            settling_time_2pct_s=self.settling_time_s(),
            parameter_names=list(self.parameter_names),
            theta_true=None,
            theta_hat_final=None,
            estimate_within_2pct_after_s=None,
            tool_position_final_m=_tool_position(self.robot, self.q[-1]) if n else None,
            controller_step_median_us=float(np.median(self.step_time_ns) / 1e3) if n else None,
            wall_time_s=self.wall_time_s,
        )
        # "torque_limited": the run asked for more torque than the robot has on some samples
        # (applied unclipped under torque_limits = "flag", clipped under "clip").
        m["torque_limited"] = "torque_limited" in self.flags
        if "theta_hat" in self.signals and n:
            m["theta_true"] = self.signals["theta_true"][-1].tolist()
            m["theta_hat_final"] = self.signals["theta_hat"][-1].tolist()
            m["estimate_within_2pct_after_s"] = self.estimate_within_after_s()
        return m

    def __repr__(self) -> str:
        n = self.q.shape[1] if self.q.ndim == 2 else 0
        span = f"{self.t[-1] - self.t[0]:.3g} s" if len(self.t) else "0 s"
        est = ""
        if "theta_hat" in self.signals and len(self.t):
            est = ", theta_hat_final=" + np.array2string(self.signals["theta_hat"][-1], precision=4)
        return (
            f"<SimResult {self.controller_name} on {self.robot.name}: {self.status}, {len(self.t)} samples "
            f"over {span}, {n} joints{est}>"
        )

    def _repr_html_(self) -> str:
        """A notebook's view: the summary table and the standard figure (an inline PNG)."""
        import base64
        import html
        import io

        m = self.metrics()
        keys = ("status", "message", "robot", "controller", "samples", "sample_period_s", "backend")
        rows = [(k, m.get(k)) for k in keys if m.get(k) not in (None, "")]
        labels = list(getattr(self.robot, "joint_names", ())) or [str(i + 1) for i in range(self.q.shape[1])]
        per_joint = ("max_abs_tracking_error_deg", "rms_tracking_error_deg", "peak_abs_torque_Nm")
        head = "".join(f"<th>{html.escape(j)}</th>" for j in labels)
        joint_rows = "".join(
            f"<tr><td>{k}</td>" + "".join(f"<td>{v:.4g}</td>" for v in m[k]) + "</tr>"
            for k in per_joint
            if m.get(k)
        )
        summary = "".join(f"<tr><td>{k}</td><td>{html.escape(str(v))}</td></tr>" for k, v in rows)
        if m.get("theta_hat_final") is not None:
            for name, est, true in zip(
                self.parameter_names, m["theta_hat_final"], m["theta_true"], strict=True
            ):
                summary += f"<tr><td>{html.escape(name)}</td><td>{est:.5g} (true {true:.5g})</td></tr>"
        buf = io.BytesIO()
        fig = self.plot()
        fig.savefig(buf, format="png", dpi=80)
        img = base64.b64encode(buf.getvalue()).decode("ascii")
        return (
            f"<div><table>{summary}</table><table><tr><th></th>{head}</tr>{joint_rows}</table>"
            f'<img src="data:image/png;base64,{img}" alt="response of {html.escape(self.robot.name)}"/></div>'
        )

    def to_pandas(self):
        """The time series as a :class:`pandas.DataFrame` indexed by ``t_s``.

        Columns are named by quantity, unit and the robot's joint name (``q_rad[shoulder]``);
        controller signals keep their names (``theta_hat[m_kg]`` for the estimates).
        """
        try:
            import pandas as pd
        except ImportError:
            from adaptarm.base.errors import ConfigError

            raise ConfigError("to_pandas", "needs pandas: pip install 'adaptarm[dataframes]'") from None
        joints = list(getattr(self.robot, "joint_names", ())) or [str(i + 1) for i in range(self.q.shape[1])]
        cols: dict[str, np.ndarray] = {}
        for label, arr in (
            ("q_rad", self.q),
            ("qd_rad_s", self.qd),
            ("q_ref_rad", self.q_ref),
            ("qd_ref_rad_s", self.qd_ref),
            ("tau_Nm", self.tau),
        ):
            for j, name in enumerate(joints):
                cols[f"{label}[{name}]"] = arr[:, j]
        for name, arr in self.signals.items():
            flat = as_rows(arr)
            names = (
                self.parameter_names
                if name.startswith("theta") and flat.shape[1] == len(self.parameter_names)
                else ()
            )
            for k in range(flat.shape[1]):
                sub = names[k] if names else str(k + 1)
                cols[name if flat.shape[1] == 1 and not names else f"{name}[{sub}]"] = flat[:, k]
        return pd.DataFrame(cols, index=pd.Index(self.t, name="t_s"))

    def column_blocks(self) -> tuple[list[str], list[np.ndarray]]:
        """Column names and the arrays behind them, side by side (no copy of the table)."""
        n = self.q.shape[1]
        names, blocks = ["t_s"], [self.t]
        for label, arr in (
            ("q_rad", self.q),
            ("qd_rad_s", self.qd),
            ("q_ref_rad", self.q_ref),
            ("qd_ref_rad_s", self.qd_ref),
            ("tau_Nm", self.tau),
        ):
            names += [f"{label}_{i + 1}" for i in range(n)]
            blocks.append(arr)
        for name, arr in self.signals.items():
            flat = as_rows(arr)
            if flat.shape[1] == 1:
                names.append(name)
            else:
                names += [f"{name}_{i + 1}" for i in range(flat.shape[1])]
            blocks.append(flat)
        return names, blocks

    def columns(self) -> tuple[list[str], np.ndarray]:
        """Column names and the (N, k) table written by :meth:`to_csv` (a new array)."""
        names, blocks = self.column_blocks()
        return names, np.hstack([as_rows(b) for b in blocks])

    def to_csv(self, path: str | Path | None = None) -> str | Path:
        """The time series as CSV: streamed to ``path`` atomically (returns the path), else the text.

        Every cell is ``%.10g``; the file is written a chunk of rows at a time, so it costs no
        second copy of the arrays, and its cells are formatted in C++ when the extension is
        built (:mod:`adaptarm.output.native_csv`: the same bytes, several times faster).
        """
        from adaptarm.output.tables import csv_text, write_numeric_csv

        names, blocks = self.column_blocks()
        if path is not None:
            return write_numeric_csv(path, names, blocks)
        table = np.hstack([as_rows(b) for b in blocks])
        return csv_text(names, ([f"{x:.10g}" for x in row] for row in table))

    def to_npz(self, path: str | Path) -> Path:
        """The time series as a NumPy ``.npz`` archive (one array per column name), atomically."""
        from adaptarm.output.io import atomic_file

        names, blocks = self.column_blocks()
        arrays, k = {}, 0
        for b in blocks:
            flat = as_rows(b)
            for j in range(flat.shape[1]):
                arrays[names[k]] = flat[:, j]
                k += 1
        path = Path(path)
        with atomic_file(path) as f:
            np.savez(f, **arrays)
        return path

    def to_parquet(self, path: str | Path) -> Path:
        """The time series as an Apache Parquet file (needs ``pyarrow``), atomically."""
        from adaptarm.base.errors import ConfigError
        from adaptarm.output.io import atomic_file

        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise ConfigError(
                "--format", "parquet needs pyarrow: pip install 'adaptarm[dataframes]'"
            ) from None
        names, blocks = self.column_blocks()
        cols = [c for b in blocks for c in as_rows(b).T]
        path = Path(path)
        with atomic_file(path) as f:
            pq.write_table(pa.table(dict(zip(names, cols, strict=True))), f)
        return path

    def write_timeseries(self, path: str | Path, fmt: str = "csv") -> Path:
        """Write the time series in ``fmt`` (``"csv"``, ``"npz"`` or ``"parquet"``)."""
        writers = {"csv": self.to_csv, "npz": self.to_npz, "parquet": self.to_parquet}
        if fmt not in writers:
            from adaptarm.base.errors import ConfigError

            raise ConfigError("--format", f"must be one of {', '.join(writers)}, got {fmt!r}")
        return Path(writers[fmt](path))

    def plot(self, path: str | Path | None = None, *, title: str | None = None, canvas=None):
        """Joint tracking, errors, torques and (if any) parameter estimates; returns the figure.

        ``canvas``: an empty figure from :func:`adaptarm.output.plotting.result_canvas`.
        """
        from adaptarm.output.plotting import plot_result

        return plot_result(self, path, title=title, canvas=canvas)
