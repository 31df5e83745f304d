"""``adaptarm estimate``: payload parameters from a joint log, with honest error bars.

Pipeline: read the log (:mod:`.logs`), preprocess it (:mod:`.preprocess`), check that the
torques are plausible for the model, build the filtered residual and regressor
(:mod:`.regression`), fit (:mod:`.methods`), attach HAC standard errors
(:mod:`.uncertainty`), then write ``estimate.json`` and ``estimate.png`` and return a
one-line summary.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.identification import methods as M
from adaptarm.identification.baseline import Baseline, align, difference_regression
from adaptarm.identification.logs import JointLog, read_log
from adaptarm.identification.preprocess import PreprocessOptions, options_record, prepare
from adaptarm.identification.regression import Regression, build_regression
from adaptarm.identification.uncertainty import COVARIANCE_METHOD, COVARIANCES, HAC_METHOD, covariance
from adaptarm.identification.verdicts import judge
from adaptarm.model.payload import ParameterMap
from adaptarm.model.robots import Robot

__all__ = [
    "check_motion_plausible",
    "check_torque_plausible",
    "Estimate",
    "estimate",
    "EstimateOptions",
    "FRICTION_SHARE",
    "friction_share",
    "LIMIT_MARGIN_RAD",
    "load_robot",
    "MAX_SPEED_RAD_S",
    "PARAMS",
    "read_checked",
    "plot_estimate",
    "method_covariance",
    "VIF_SINGULAR",
    "VIF_WARN",
    "with_tool_frame",
    "write_outputs",
]

PARAMS = {"mass": "mass", "mass_com": "mass_first_moment", "full": "full"}
VIF_WARN = 100.0
VIF_SINGULAR = 1e12  # beyond this the parameter is not determined by the data at all


@dataclass(frozen=True)
class EstimateOptions:
    """What to estimate and how.

    Parameters
    ----------
    params : {"mass", "mass_com", "full"}
        p = 1 (mass at ``com_m``), 4 (mass and first moment, point-mass inertia), 10.
    methods : tuple of {"wls", "rls", "rpem"}
        The first one is the reported estimate; the others are compared with it.
    offsets : bool
        Estimate a constant torque offset per joint.
    com_m : (3,) floats
        For ``params = "mass"``: where the load sits in the tool frame [m].
    forgetting : float, optional
        RLS forgetting factor per kept sample (default: memory equal to the log's length).
    preprocess : PreprocessOptions
    friction : bool
        Also estimate per-joint corrections to the model's viscous and Coulomb friction.
    covariance : {"hac", "stationary"}
        The error bars (:mod:`.uncertainty`): the scores' HAC with VAR(1) prewhitening
        (default), or the exact covariance under per-joint stationary noise with the residual
        autocovariance corrected for the fit (``docs/identification.md`` compares them).
    topic : str, optional
        The ``sensor_msgs/JointState`` topic of a ROS bag (default: the only one).
    columns : dict, optional
        adaptarm column name -> the log's column name (``--columns MAP.toml``).
    """

    params: str = "mass"
    methods: tuple[str, ...] = ("wls",)
    offsets: bool = False
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    forgetting: float | None = None
    preprocess: PreprocessOptions = field(default_factory=PreprocessOptions)
    friction: bool = False
    covariance: str = "hac"
    topic: str | None = None
    columns: dict | None = None

    def __post_init__(self):
        if self.params not in PARAMS:
            raise ConfigError("--params", f"must be one of {', '.join(PARAMS)}, got {self.params!r}")
        for m in self.methods:
            if m not in M.METHODS:
                raise ConfigError("--method", f"must be one of {', '.join(M.METHODS)} or all, got {m!r}")
        if self.covariance not in COVARIANCES:
            raise ConfigError(
                "--covariance", f"must be one of {', '.join(COVARIANCES)}, got {self.covariance!r}"
            )
        if not self.methods:
            raise ConfigError("--method", "no method given")
        if self.forgetting is not None and not (0 < self.forgetting <= 1):
            raise ConfigError("--forgetting", f"must be in (0, 1], got {self.forgetting}")


# ---------------------------------------------------------------------------- robots
def with_tool_frame(robot: Robot, frame: str) -> Robot:
    """``robot`` with payloads attached at the model frame ``frame``."""
    model = robot.bare_model
    if not model.existFrame(frame):
        names = ", ".join(f.name for f in model.frames)
        raise ConfigError("--tool-frame", f"no frame named {frame!r} in {robot.name} (frames: {names})")
    fr = model.frames[model.getFrameId(frame)]
    if fr.parentJoint == 0:
        raise ConfigError("--tool-frame", f"{frame!r} is fixed to the base")
    return dataclasses.replace(robot, tool_joint_id=int(fr.parentJoint), tool_placement=fr.placement)


def load_robot(spec: str, tool_frame: str | None = None) -> Robot:
    """A built-in name, a URDF file or a robot TOML (a ``[robot]`` table as in a scenario)."""
    from adaptarm.model import robots

    path = Path(spec)
    if spec.endswith(".urdf"):  # through the robot-file path, so that Drake's rotor inertia is read too
        from adaptarm.scenario.build import build_robot
        from adaptarm.scenario.scenarios import from_dict

        table = {"urdf": str(path.resolve())} | ({"tool_frame": tool_frame} if tool_frame else {})
        return build_robot(from_dict({"robot": table}, source=str(path)))
    if spec.endswith(".toml"):
        from adaptarm.scenario.build import build_robot
        from adaptarm.scenario.scenarios import from_dict, read_toml

        raw = read_toml(path, "robot")
        if "robot" not in raw:
            raise ConfigError("robot", "a robot file needs a [robot] table", str(path))
        sc = from_dict({"robot": raw["robot"]}, source=str(path))
        robot = build_robot(sc)
    else:
        robot = robots.get(spec)
    return with_tool_frame(robot, tool_frame) if tool_frame else robot


# ---------------------------------------------------------------------------- checks
MAX_INFORMATION_CONDITION = 1e12  # beyond this, inv(H) has no correct digit left in float64


def check_identifiable(A: np.ndarray, w: np.ndarray, names: list[str], opts, source: str | None) -> None:
    """Refuse a log whose motion does not determine the unknowns (before any covariance or prior).

    The information matrix ``H = sum_k A_k^T W A_k`` (``W = diag(w)``), scaled to unit diagonal,
    must have a condition number below :data:`MAX_INFORMATION_CONDITION`; otherwise ``inv(H)``,
    the WLS covariance and the recursive methods' prior ``P0`` would be numerical noise. The
    message names the unknowns of the least-determined direction (the eigenvector of the
    smallest eigenvalue).
    """
    H = np.einsum("kjp,kjq->pq", A * w[None, :, None], A)
    d = np.diag(H)
    flags = " ".join(f for f, on in (("--offsets", opts.offsets), ("--friction", opts.friction)) if on)
    what = f"the {len(d)} unknowns of --params {opts.params}{' ' + flags if flags else ''}"
    if not np.all(np.isfinite(H)) or np.any(d <= 0):
        i = int(np.argmin(np.where(np.isfinite(d), d, -np.inf)))
        raise ConfigError(
            "log",
            f"the motion in the log does not touch {names[i]} ({what}): excite the arm (adaptarm excite)",
            source,
        )
    s = 1.0 / np.sqrt(d)
    eig, vec = np.linalg.eigh(H * s[:, None] * s[None, :])
    cond = float(eig[-1] / eig[0]) if eig[0] > 0 else np.inf
    if cond > MAX_INFORMATION_CONDITION:
        top = np.argsort(-np.abs(vec[:, 0]))[:2]
        raise ConfigError(
            "log",
            f"the motion in the log does not determine {what} (information condition number "
            f"{cond:.3g}; least determined: {', '.join(names[i] for i in top)}): excite the arm more "
            "(adaptarm excite) or estimate fewer unknowns",
            source,
        )


MAX_SPEED_RAD_S = 100.0  # no serial arm's joint moves this fast: a larger value is a unit or parse slip
LIMIT_MARGIN_RAD = 0.5  # encoders may read slightly past the URDF's soft limits


def check_motion_plausible(log: JointLog, robot: Robot) -> None:
    """Refuse positions far outside the joint limits and velocities no arm reaches (units, parse slips).

    Positions may exceed the model's limits by :data:`LIMIT_MARGIN_RAD` (joints without
    limits are not checked); measured velocities must stay below :data:`MAX_SPEED_RAD_S`.
    """
    lo, hi = robot.position_limits_rad[:, 0], robot.position_limits_rad[:, 1]
    out = (log.q < lo - LIMIT_MARGIN_RAD) | (log.q > hi + LIMIT_MARGIN_RAD)
    if out.any():
        k, j = np.argwhere(out)[0]
        raise ConfigError(
            f"line {int(log.lines[k])}, column q{j + 1}_rad",
            f"{log.q[k, j]:.6g} rad is outside joint {j + 1}'s limits [{lo[j]:.4g}, {hi[j]:.4g}] rad of the "
            "model: positions must be in rad, in the model's joint order",
            log.source,
        )
    if log.qd is not None:
        fast = np.abs(log.qd) > MAX_SPEED_RAD_S
        if fast.any():
            k, j = np.argwhere(fast)[0]
            raise ConfigError(
                f"line {int(log.lines[k])}, column qd{j + 1}_rad_s",
                f"{log.qd[k, j]:.6g} rad/s is faster than any arm joint ({MAX_SPEED_RAD_S:g} rad/s): "
                "velocities must be in rad/s",
                log.source,
            )


def check_torque_plausible(
    log: JointLog, robot: Robot, reg: Regression | None = None, friction: bool = False
) -> None:
    """Refuse torques that cannot be in N m for this model (a unit slip of 1000, say).

    Checks per joint: no sample above three times the effort limit; and wherever the model's
    nominal torque has an RMS above 1 N m, the measured torque's RMS within a factor 5 of it
    and not anti-correlated with it (correlation below -0.5: a flipped sign or joint order).
    A joint whose excess torque is friction the model lacks (the residual follows ``qd`` and
    ``sign(qd)``, :func:`friction_share` above :data:`FRICTION_SHARE`) is accepted with
    ``friction`` (``--friction`` estimates it) and otherwise refused with a hint naming friction.
    """
    lim = np.asarray(robot.torque_limits_Nm)
    over = np.abs(log.tau) > 3 * lim
    if over.any():
        k, j = np.argwhere(over)[0]
        raise ConfigError(
            f"line {int(log.lines[k])}, column tau{j + 1}_Nm",
            f"{log.tau[k, j]:.6g} is {abs(log.tau[k, j]) / lim[j]:.0f}x the effort limit {lim[j]:g} N m "
            "of the model: torques must be in N m (is the log in mN m?)",
            log.source,
        )
    if reg is None:
        return
    rms_nom = np.sqrt(np.mean(reg.nominal_torque**2, axis=0))
    rms_meas = np.sqrt(np.mean(reg.measured_torque**2, axis=0))
    for j in range(robot.n):
        if rms_nom[j] > 1.0:
            with np.errstate(invalid="ignore", divide="ignore"):  # a constant column has no correlation
                corr = float(np.corrcoef(reg.nominal_torque[:, j], reg.measured_torque[:, j])[0, 1])
            if corr < -0.5:
                raise ConfigError(
                    f"column tau{j + 1}_Nm",
                    f"anti-correlated with the model's torque (r = {corr:.2f}): is the sign convention "
                    "flipped or the joint order different from the model's?",
                    log.source,
                )
            ratio = rms_meas[j] / rms_nom[j]
            if not 0.2 <= ratio <= 5.0:
                share = friction_share(reg, j)
                if share >= FRICTION_SHARE and friction:
                    continue
                cause = (
                    f"the excess follows qd and sign(qd) ({100 * share:.0f} % of it): the model lacks this "
                    "joint's friction; give [robot.friction] or estimate it with --friction"
                    if share >= FRICTION_SHARE
                    else "wrong units (kN m? mN m?), joint order or robot model"
                )
                raise ConfigError(
                    f"column tau{j + 1}_Nm",
                    f"RMS {rms_meas[j]:.4g} N m is {ratio:.3g}x the model's gravity and inertia "
                    f"torque ({rms_nom[j]:.4g} N m): {cause}",
                    log.source,
                )


FRICTION_SHARE = 0.8  # the excess torque is friction when qd and sign(qd) explain this share of it


def friction_share(reg: Regression, j: int) -> float:
    """Share of joint ``j``'s residual variance explained by ``[1, qd, tanh(qd / eps)]`` (R^2)."""
    r = reg.residual[:, j]  # filtered like the friction columns
    X = np.column_stack([np.ones(len(r)), reg.friction_columns[:, j, :]])
    coef, *_ = np.linalg.lstsq(X, r, rcond=None)
    var = float(np.var(r))
    return float(1.0 - np.var(r - X @ coef) / var) if var > 0 else 0.0


# ---------------------------------------------------------------------------- pipeline
@dataclass
class Estimate:
    """Everything ``estimate.json`` and ``estimate.png`` hold, plus the arrays behind them."""

    record: dict[str, Any]
    regression: Regression
    fits: dict[str, M.Fit]
    running: M.Fit | None
    std_inflation: np.ndarray
    design: tuple[np.ndarray, np.ndarray] | None = None
    forgetting: float = 1.0

    def running_estimate(self) -> M.Fit:
        """The running RLS estimate (computed on first use when ``rls`` was not a method)."""
        if self.running is None:
            A, b = self.design
            self.running = M.fit_recursive("rls", A, b, self.fits["wls"].weights, forgetting=self.forgetting)
        return self.running

    def __repr__(self) -> str:
        return f"<Estimate of {self.record.get('robot', '?')}: {self.summary()}>"

    def to_pandas(self):
        """One row per method and parameter: ``method``, ``parameter``, ``estimate``, ``std``."""
        try:
            import pandas as pd
        except ImportError:
            raise ConfigError("to_pandas", "needs pandas: pip install 'adaptarm[dataframes]'") from None
        r = self.record
        rows = [
            {"method": method, "parameter": name, "estimate": x, "std": s}
            for method, m in r.get("methods", {r["method"]: r}).items()
            for name, x, s in zip(r["parameter_names"], m["theta_hat"], m["theta_std"], strict=True)
        ]
        return pd.DataFrame(rows, columns=["method", "parameter", "estimate", "std"])

    def _repr_html_(self) -> str:
        """A notebook's view: the verdict, each parameter with its error bar, the warnings."""
        import html

        r = self.record
        rows = "".join(
            f"<tr><td>{html.escape(n)}</td><td>{x:.6g}</td><td>{s:.2g}</td></tr>"
            for n, x, s in zip(r["parameter_names"], r["theta_hat"], r["theta_std"], strict=True)
        )
        warns = "".join(f"<li>{html.escape(w)}</li>" for w in r.get("warnings", []))
        return (
            f"<div><p><strong>{html.escape(r.get('verdict', 'ok'))}</strong>: {html.escape(self.summary())}</p>"
            f"<table><tr><th>parameter</th><th>estimate</th><th>std</th></tr>{rows}</table>"
            + (f"<ul>{warns}</ul>" if warns else "")
            + "</div>"
        )

    def summary(self) -> str:
        """``mass 1.012 ± 0.021 kg [ok], com (...) m (wls, 19.6 s, cond 41)``: the verdict in brackets."""
        r = self.record
        th, sd = r["theta_hat"], r["theta_std"]
        parts = [f"mass {_pm(th[0], sd[0])} kg [{r.get('verdict', 'ok')}]"]
        d = r.get("derived") or {}
        if "com_m" in d and d["com_m"] is not None:
            c, cs = d["com_m"], d["com_std_m"]
            parts.append("com (" + ", ".join(_pm(x, e) for x, e in zip(c, cs, strict=True)) + ") m")
        return (
            ", ".join(parts) + f" ({r['method']}, {r['duration_s']:.1f} s, cond {r['condition_number']:.3g})"
        )


def _pm(x: float, std: float) -> str:
    """``x ± std`` with two significant digits of ``std``."""
    d = int(np.clip(1 - np.floor(np.log10(std)), 1, 6)) if std > 0 and np.isfinite(std) else 4
    return f"{x:.{d}f} ± {std:.{d}f}"


def _derived(x: np.ndarray, cov: np.ndarray, kind: str) -> dict[str, Any]:
    if kind == "mass":
        return {}
    m, h = float(x[0]), x[1:4]
    if m <= 1e-9:
        return {"com_m": None, "com_std_m": None}
    c = h / m
    J = np.hstack([-h[:, None] / m**2, np.eye(3) / m])  # d c / d [m, h]
    cc = J @ cov[:4, :4] @ J.T
    return {"com_m": c.tolist(), "com_std_m": np.sqrt(np.maximum(np.diag(cc), 0.0)).tolist()}


def estimate(
    log_path: str | Path,
    robot: Robot,
    opts: EstimateOptions | None = None,
    baseline: Baseline | None = None,
    progress=None,
) -> Estimate:
    """Estimate the payload carried in the log at ``log_path`` (see the module notes).

    ``progress(done, total)``, if given, is called after each stage: the regression, then each
    method's fit.

    With ``baseline``, the torque of an unloaded run of the same trajectory is subtracted
    (:mod:`.baseline`) and the arm model's dynamics are not used.

    Runs with one BLAS thread: the matrices are small and threads only contend.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _estimate(
            log_path, robot, opts or EstimateOptions(), baseline, progress or (lambda d, n: None)
        )


def _estimate(log_path: str | Path, robot: Robot, opts: EstimateOptions, baseline, progress) -> Estimate:
    wall = time.perf_counter()
    stages = 1 + len(opts.methods)
    log, prep, reg, base_rec = _regression(log_path, robot, opts, baseline)
    progress(1, stages)
    kind = PARAMS[opts.params]
    pmap = ParameterMap.for_kind(kind, point_m=np.asarray(opts.com_m, float))
    p = pmap.p
    wfit, pmap, A = M.fit_wls(reg, pmap, opts.offsets, opts.friction)
    check_identifiable(A, wfit.weights, wfit.names, opts, log.source)
    b = reg.residual - reg.Y10 @ pmap.pi0
    Ms = A.shape[0]
    forgetting = opts.forgetting or (1.0 - 1.0 / Ms)
    fits = {"wls": wfit}
    for k, m in enumerate(opts.methods):
        if m != "wls":
            fits[m] = M.fit_recursive(m, A, b, wfit.weights, forgetting=forgetting if m == "rls" else 1.0)
        progress(2 + k, stages)
    vif = M.variance_inflation(A, wfit.weights, p)
    covs = {
        k: method_covariance(A, f, wfit.weights, forgetting, opts.covariance, vif) for k, f in fits.items()
    }
    main = fits[opts.methods[0]]
    cov, std, std_white, bw = covs[main.method]
    inflation = std / np.maximum(std_white, 1e-300)
    names = wfit.names
    record = _base_record(
        log_path, log, robot, opts, main, names, p, std, std_white, vif, A, wfit, reg.sample_period_s
    )
    record["uncertainty"] = {
        "method": "sandwich of the method's own estimate, "
        + (COVARIANCE_METHOD if opts.covariance == "stationary" else HAC_METHOD),
        "bandwidth_samples": bw,
        "std_inflation_over_white": inflation[:p].tolist(),
        "covers": "measurement noise (white or coloured); not model or torque-scale errors (see verdict)",
    }
    record["derived"] = _derived(main.x, cov, kind)
    record["preprocessing"] = {"options": options_record(opts.preprocess), "steps": prep.steps}
    record["methods"] = {
        k: {
            "theta_hat": f.x[:p].tolist(),
            "theta_std": covs[k][1][:p].tolist(),
            "difference_from_wls_in_std": _ratio(f.x[:p] - wfit.x[:p], std[:p]).tolist(),
            "notes": f.notes,
        }
        for k, f in fits.items()
    }
    if base_rec is not None:
        record["baseline"] = base_rec
    _extras(record, kind, pmap, main, std, p, robot.n, opts)
    v = judge(
        reg,
        pmap,
        main.x,
        std,
        names,
        p,
        com_m=opts.com_m,
        offsets=opts.offsets,
        friction=opts.friction,
        cov_method=opts.covariance,
        weights=wfit.weights,
        arm_mass_kg=float(pin.computeTotalMass(robot.bare_model)),
        joint_names=list(robot.joint_names),
        residual=wfit.residual,
    )
    record["verdict"], record["tests"] = v.verdict, v.tests
    record["warnings"] = record["warnings"] + v.warnings
    record["wall_time_s"] = time.perf_counter() - wall
    return Estimate(record, reg, fits, fits.get("rls"), inflation, (A, b), forgetting)


def _regression(log_path, robot: Robot, opts: EstimateOptions, baseline: Baseline | None = None):
    """Read, check and prepare the log; its filtered regression (and the baseline's record)."""
    log = read_checked(log_path, robot, opts.topic, opts.columns)
    prep = prepare(log, opts.preprocess)
    if baseline is None:
        reg = build_regression(prep, robot)
        check_torque_plausible(log, robot, reg, opts.friction)
        return log, prep, reg, None
    blog = read_checked(baseline.log, robot, opts.topic, opts.columns)
    bprep = prepare(blog, dataclasses.replace(opts.preprocess, window_s=None, cutoff_hz=prep.cutoff_hz))
    al = align(prep, bprep, baseline.tolerance_rad, str(baseline.log))
    prep, reg = difference_regression(prep, al, robot)
    return log, prep, reg, al.record(str(baseline.log), baseline.tolerance_rad)


def read_checked(log_path, robot: Robot, topic: str | None = None, columns: dict | None = None) -> JointLog:
    """The log with the robot file's ``torque_scale`` applied, checked for plausible motion and torque.

    A ROS bag (:mod:`.ros`) is read from ``topic``; a CSV by :func:`.logs.read_log`.
    """
    from adaptarm.identification.ros import is_bag, read_bag

    if is_bag(Path(log_path)):
        log = read_bag(log_path, robot.joint_names, topic)
    else:
        log = read_log(
            log_path,
            robot.n,
            torque_constant_Nm_per_A=robot.drive.get("torque_constant_Nm_per_A"),
            joint_names=robot.joint_names,
            columns=columns,
        )
    scale = robot.drive.get("torque_scale")
    if scale is not None:
        log = dataclasses.replace(log, tau=log.tau * scale)
    check_motion_plausible(log, robot)
    check_torque_plausible(log, robot)
    return log


def _std(cov: np.ndarray, vif: np.ndarray | None = None) -> np.ndarray:
    """Standard errors: ``sqrt(diag cov)``; ``inf`` where that is not a positive finite number.

    A parameter whose variance inflation is beyond :data:`VIF_SINGULAR` is not determined by
    the data at all: its error bar is ``inf`` too (never a spurious 0).
    """
    d = np.diag(cov)
    std = np.sqrt(np.where(np.isfinite(d) & (d > 0), d, np.inf))
    if vif is not None:
        k = len(vif)
        std[:k] = np.where(np.isfinite(vif) & (vif < VIF_SINGULAR), std[:k], np.inf)
    return std


def _ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(b) & (b > 0), a / np.where(b > 0, b, 1.0), np.nan)


def method_covariance(A, fit: M.Fit, w, forgetting: float, method: str = "hac", vif=None):
    """``(cov, std, std_white, bandwidth)`` of one method's own estimate.

    WLS and RPEM (no forgetting) weigh every sample alike; RLS with forgetting ``lambda`` is
    the WLS estimate with sample weights ``lambda^(M-1-k)``, and its sandwich uses them.
    """
    Ms = A.shape[0]
    sw = forgetting ** np.arange(Ms - 1, -1, -1.0) if fit.method == "rls" else None
    cov, white, bw = covariance(A, fit.residual, w, method=method, sample_weights=sw)
    return cov, _std(cov, vif), _std(white, vif), bw


def _base_record(log_path, log, robot, opts, main, names, p, std, std_white, vif, A, wfit, period_s):
    """The record's fields that say what was fitted to what."""
    cond = M.weighted_condition_number(A, wfit.weights, A.shape[2])  # all unknowns, offsets too
    warnings = [
        f"parameter {names[i]} is poorly excited (variance inflation {vif[i]:.3g} > {VIF_WARN:g}): "
        "excite the arm more (adaptarm excite) or estimate fewer parameters"
        for i in range(p)
        if not vif[i] <= VIF_WARN
    ]
    Ms = A.shape[0]
    return {
        "log": str(log_path),
        "robot": robot.name,
        "tool_joint": robot.joint_names[robot.tool_joint_id - 1],
        "params": opts.params,
        "parameter_names": names[:p],
        "theta_hat": main.x[:p].tolist(),
        "theta_std": std[:p].tolist(),
        "theta_std_white_residuals": std_white[:p].tolist(),
        "method": main.method,
        "samples_used": int(Ms),
        "rows_in_log": len(log.t),
        "duration_s": float(Ms * period_s),
        "residual_rms_Nm": np.sqrt(np.mean(main.residual**2, axis=0)).tolist(),
        "condition_number": cond,
        "variance_inflation": vif.tolist(),
        "warnings": warnings,
        "notes": main.notes + (wfit.notes if main is not wfit else []),
        "nominal_model": {
            "inverse_dynamics": "pinocchio computeJointTorqueRegressor (RNEA) + armature, no payload",
            "friction": bool(robot.friction),
            "viscous_friction_Nms": np.asarray(robot.viscous_friction_Nms).tolist(),
            "coulomb_friction_Nm": np.asarray(robot.coulomb_friction_Nm).tolist(),
        },
    }


def _extras(record, kind, pmap, main, std, p, n, opts) -> None:
    """Offsets and friction corrections, when estimated."""
    if kind == "mass_first_moment":
        record["pi0_inertia_about_tool_origin"] = pmap.pi0[4:].tolist()
    k = p
    if opts.offsets:
        record["offsets_Nm"] = main.x[k : k + n].tolist()
        record["offsets_std_Nm"] = std[k : k + n].tolist()
        k += n
    if opts.friction:
        record["friction_corrections"] = {
            "viscous_Nms": main.x[k : k + 2 * n : 2].tolist(),
            "viscous_std_Nms": std[k : k + 2 * n : 2].tolist(),
            "coulomb_Nm": main.x[k + 1 : k + 2 * n : 2].tolist(),
            "coulomb_std_Nm": std[k + 1 : k + 2 * n : 2].tolist(),
        }


# ---------------------------------------------------------------------------- outputs
def write_outputs(est: Estimate, out: str | Path) -> tuple[Path, Path]:
    """Write ``estimate.json`` and ``estimate.png`` into ``out``, replaced as one unit."""
    from adaptarm.output.io import atomic_write_json
    from adaptarm.output.outputs import StagedDir

    out = Path(out)
    with StagedDir(out) as staged:
        atomic_write_json(staged.path / "estimate.json", est.record)
        plot_estimate(est, staged.path / "estimate.png")
    return out / "estimate.json", out / "estimate.png"


def plot_estimate(est: Estimate, path: Path) -> None:
    """Residual per joint, and the running RLS estimate with its (HAC-inflated) 2-sigma band."""
    from adaptarm.output.plotting import figure, save

    r = est.record
    p = len(r["parameter_names"])
    show = min(p, 4)
    fig, grid = figure(1 + show, 1, width=8.0, height_per_row=2.4, sharex=True)
    axes = grid[:, 0]
    t = est.regression.t
    main = est.fits[r["method"]]
    for j in range(main.residual.shape[1]):
        axes[0].plot(t, main.residual[:, j], lw=0.8, label=f"joint {j + 1}")
    axes[0].set_ylabel("residual [N m]")
    axes[0].set_title(f"{r['robot']}: residual after {r['method']} (filtered)")
    axes[0].legend(fontsize=7, ncol=min(7, main.residual.shape[1]))
    run = est.running_estimate()
    h, hv = run.history, run.history_var
    for i in range(show):
        ax = axes[1 + i]
        band = 2 * np.sqrt(np.maximum(hv[:, i], 0)) * est.std_inflation[i]
        ax.fill_between(t, h[:, i] - band, h[:, i] + band, alpha=0.3, label="2 sigma (RLS P x HAC inflation)")
        ax.plot(t, h[:, i], label="running RLS")
        ax.axhline(r["theta_hat"][i], color="k", ls="--", lw=0.8, label=f"{r['method']} estimate")
        lo, hi = r["theta_hat"][i] - 6 * r["theta_std"][i], r["theta_hat"][i] + 6 * r["theta_std"][i]
        ax.set_ylim(lo - 1e-9, hi + 1e-9)
        ax.set_ylabel(r["parameter_names"][i])
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    save(fig, path)
