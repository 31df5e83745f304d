"""Simulation results: named arrays, metrics, CSV export and a standard plot."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from adaptarm.base.units import DEG_PER_RAD
from adaptarm.model.robots import Robot
from adaptarm.sim.metrics import peak_abs, relative_band_entry_time_s, rms, settling_time_s

__all__ = ["SimResult"]


@dataclass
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
        e = self.error * DEG_PER_RAD
        m: dict[str, Any] = dict(self.meta)
        m.update(
            status=self.status,
            flags=list(self.flags),
            flag_reasons={f: self.reasons.get(f, "") for f in self.flags},
            message=self.message,
            samples=len(self.t),
            max_abs_tracking_error_deg=peak_abs(e).tolist() if len(e) else None,
            rms_tracking_error_deg=rms(e).tolist() if len(e) else None,
            peak_abs_torque_Nm=peak_abs(self.tau).tolist() if len(e) else None,
            rms_torque_Nm=rms(self.tau).tolist() if len(e) else None,
            settling_time_2pct_s=self.settling_time_s(),
            parameter_names=list(self.parameter_names),
            theta_true=None,
            theta_hat_final=None,
            estimate_within_2pct_after_s=None,
            tool_position_final_m=self.robot.tool_position(self.q[-1]).tolist() if len(e) else None,
            controller_step_median_us=float(np.median(self.step_time_ns) / 1e3) if len(e) else None,
            wall_time_s=self.wall_time_s,
        )
        # "torque_limited": the run asked for more torque than the robot has on some samples
        # (applied unclipped under torque_limits = "flag", clipped under "clip").
        m["torque_limited"] = "torque_limited" in self.flags
        if "theta_hat" in self.signals and len(e):
            m["theta_true"] = self.signals["theta_true"][-1].tolist()
            m["theta_hat_final"] = self.signals["theta_hat"][-1].tolist()
            m["estimate_within_2pct_after_s"] = self.estimate_within_after_s()
        return m

    def columns(self) -> tuple[list[str], np.ndarray]:
        """Column names and the (N, k) table written by :meth:`to_csv`."""
        n = self.q.shape[1]
        names, cols = ["t_s"], [self.t[:, None]]
        for label, arr in (
            ("q_rad", self.q),
            ("qd_rad_s", self.qd),
            ("q_ref_rad", self.q_ref),
            ("qd_ref_rad_s", self.qd_ref),
            ("tau_Nm", self.tau),
        ):
            names += [f"{label}_{i + 1}" for i in range(n)]
            cols.append(arr)
        for name, arr in self.signals.items():
            flat = arr.reshape(len(self.t), -1)
            if flat.shape[1] == 1:
                names.append(name)
            else:
                names += [f"{name}_{i + 1}" for i in range(flat.shape[1])]
            cols.append(flat)
        return names, np.hstack(cols) if cols else np.zeros((0, 0))

    def to_csv(self, path: str | Path | None = None) -> str:
        """Write the time series as CSV (atomically, if ``path`` is given); return the text."""
        from adaptarm.output.tables import csv_text, write_csv

        names, table = self.columns()
        rows = ([f"{x:.10g}" for x in row] for row in table)
        return csv_text(names, rows) if path is None else write_csv(path, names, rows)

    def plot(self, path: str | Path | None = None, *, title: str | None = None):
        """Joint tracking, errors, torques and (if any) parameter estimates; returns the figure."""
        from adaptarm.output.plotting import plot_result

        return plot_result(self, path, title=title)
