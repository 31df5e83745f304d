"""Verdicts on an estimate: is the number to be trusted, and if not, what to do.

The error bar of :mod:`.uncertainty` covers the noise. It cannot cover a wrong model or a
wrong torque scale; these three tests look for them in the same regression (all Wald tests
with the estimate's sandwich covariance, so that coloured residuals do not make them fire):

``joints_disagree``
    The payload's torque ``g_j = Y10_j pi_hat`` is refitted on each joint alone with its own
    factor, ``r_j = alpha_j g_j + (offset_j) + (friction_j) + e_j``. With the right torque
    scales every ``alpha_j`` is 1 within its error bar; the Wald statistic of
    ``alpha_1 = ... = alpha_J`` over the joints that see the payload (``std(alpha_j) <
    0.5``) is chi-square with ``J - 1`` degrees of freedom. The named joints are those more
    than 3 sigma and :data:`JOINT_TOLERANCE` away from the weighted mean.
``model_inadequate``
    The next richer parameter set (``mass`` -> ``mass_com`` -> ``full``) is fitted and the
    restriction that gives the reported set is tested: for ``mass``, ``h = m c0`` (3 dof);
    for ``mass_com``, ``I_o = point-mass inertia of (m, h)`` (6 dof, delta method). It fires
    when the test rejects and the richer set also removes :data:`MATERIAL_REDUCTION` of the
    weighted residual sum of squares (a long log makes immaterial differences significant).
``unidentifiable``
    A parameter whose error bar exceeds half of ``max(|value|, physical scale)``: the
    physical scale is ``m_ref``, ``m_ref l`` and ``m_ref l^2`` for mass, first moment and
    inertia, with ``m_ref = max(|m_hat|, 1 % of the arm's mass)`` and ``l =``
    :data:`TOOL_LENGTH_M`. An error bar that is not a positive finite number is
    unidentifiable too.

The verdict is the first of these that fires, in the order above (a wrong torque scale
also makes a richer model look better: the joint test is therefore run with the richer
model when the nested test fires, and a scale error is reported before a model error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from adaptarm.identification import methods as M
from adaptarm.identification.regression import Regression
from adaptarm.identification.uncertainty import covariance
from adaptarm.model.payload import ParameterMap

__all__ = [
    "ALPHA",
    "joint_agreement",
    "judge",
    "JOINT_TOLERANCE",
    "MATERIAL_REDUCTION",
    "nested_model_test",
    "physical_scales",
    "SEEN_FRACTION",
    "TOOL_LENGTH_M",
    "unidentifiable",
    "Verdicts",
    "VERDICTS",
]

ALPHA = 1e-3  # test level: one false alarm in a thousand clean logs
SEEN_FRACTION = 0.01  # a joint sees the payload when its payload torque is 1 % of the largest one
MATERIAL_REDUCTION = 0.1  # a richer set must also remove 10 % of the weighted residual sum of squares
JOINT_TOLERANCE = 0.03  # a joint is named when its payload differs by more than 3 % (and 3 sigma)
TOOL_LENGTH_M = 0.1  # the length scale of a payload's centre-of-mass offset and radius of gyration
VERDICTS = ("ok", "joints_disagree", "model_inadequate", "unidentifiable")
RICHER = {"mass": "mass_first_moment", "mass_first_moment": "full"}
CLI_NAME = {"mass": "mass", "mass_first_moment": "mass_com", "full": "full"}


@dataclass
class Verdicts:
    """The verdict, one-line warnings, and the test statistics for ``estimate.json``."""

    verdict: str
    warnings: list[str]
    tests: dict


def _wald(r: np.ndarray, R: np.ndarray, cov: np.ndarray) -> tuple[float, float]:
    """Wald statistic ``r^T (R C R^T)^-1 r`` and its chi-square p-value (dof = len(r))."""
    V = R @ cov @ R.T
    W = float(r @ np.linalg.lstsq(V, r, rcond=None)[0])
    return W, float(stats.chi2.sf(W, len(r)))


def _fit(reg: Regression, pmap: ParameterMap, offsets: bool, friction: bool, cov_method: str):
    A, b, names = M.design(reg, pmap, offsets, friction)
    x, w = M.wls(A, b)
    e = b - A @ x
    cov, _, _ = covariance(A, e, w, method=cov_method)
    return x, cov, e


def nested_model_test(
    reg: Regression,
    kind: str,
    com_m: np.ndarray,
    offsets: bool,
    friction: bool,
    cov_method: str = "hac",
    residual: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> dict | None:
    """Test the reported parameter set against the next richer one (see the module notes).

    Returns ``None`` for ``full`` (nothing richer), else a dict with ``richer``, ``wald``,
    ``dof``, ``p_value``, the share of the reported fit's weighted residual sum of squares the
    richer set removes (``residual_reduction``, from ``residual`` and ``weights``), ``fires``
    and what the richer model finds (``message``).
    """
    if kind not in RICHER:
        return None
    richer = RICHER[kind]
    x, cov, e_rich = _fit(reg, ParameterMap.for_kind(richer), offsets, friction, cov_method)
    m, h = float(x[0]), x[1:4]
    if kind == "mass":
        c0 = np.asarray(com_m, float)
        r = h - m * c0
        R = np.zeros((3, len(x)))
        R[:, 0] = -c0
        R[:, 1:4] = np.eye(3)
        c = h / m if abs(m) > 1e-9 else np.full(3, np.nan)
        finds = (
            f"a centre of mass at ({', '.join(f'{v:.3f}' for v in c)}) m, "
            f"{np.linalg.norm(c - c0):.3f} m from --com-m, with a mass of {m:.4g} kg"
        )
    else:
        r = _inertia_about_com(x[:10])
        R = np.zeros((6, len(x)))
        R[:, :10] = _num_jac(_inertia_about_com, x[:10])
        finds = (
            "a rotational inertia about the centre of mass of ["
            + ", ".join(f"{v:.3g}" for v in r)
            + "] kg m^2"
        )
    W, pval = _wald(r, R, cov)
    reduction = None
    if residual is not None:
        w = np.ones(residual.shape[1]) if weights is None else weights
        ssr, ssr_rich = float(np.sum(w * residual**2)), float(np.sum(w * e_rich**2))
        reduction = 1.0 - ssr_rich / ssr if ssr > 0 else 0.0
    material = reduction is None or reduction > MATERIAL_REDUCTION
    return {
        "richer": CLI_NAME[richer],
        "wald": W,
        "dof": len(r),
        "p_value": pval,
        "residual_reduction": reduction,
        "fires": bool(pval < ALPHA and material),
        "message": (
            f"model_inadequate: --params {CLI_NAME[richer]} explains the residuals significantly better "
            f"(Wald chi2 = {W:.4g} on {len(r)} dof, p = {pval:.2g}"
            + (f", {100 * reduction:.0f} % less residual" if reduction is not None else "")
            + f"): it finds {finds}; "
            f"rerun with --params {CLI_NAME[richer]}"
        ),
        "theta_richer": x[: 4 if richer == "mass_first_moment" else 10].tolist(),
    }


def _inertia_about_com(pi: np.ndarray) -> np.ndarray:
    """``I_o - (|h|^2 I - h h^T) / m`` in Pinocchio's order (xx, xy, yy, xz, yz, zz)."""
    m, h = float(pi[0]), pi[1:4]
    pm = (float(h @ h) * np.eye(3) - np.outer(h, h)) / m if abs(m) > 1e-9 else np.zeros((3, 3))
    return pi[4:10] - pm[[0, 0, 1, 0, 1, 2], [0, 1, 1, 2, 2, 2]]


def _num_jac(f, x: np.ndarray) -> np.ndarray:
    f0 = f(x)
    J = np.empty((f0.size, x.size))
    for i in range(x.size):
        dx = 1e-7 * max(abs(x[i]), 1e-3)
        xp = x.copy()
        xp[i] += dx
        J[:, i] = (f(xp) - f0) / dx
    return J


def _per_joint_design(reg: Regression, g: np.ndarray, offsets: bool, friction: bool) -> np.ndarray:
    """``A`` (M, n, P): joint ``j``'s row holds ``g_j`` in column ``j``, its offset and friction columns."""
    Mk, n = g.shape
    blocks = [np.einsum("kj,jl->kjl", g, np.eye(n))]
    if offsets:
        blocks.append(np.broadcast_to(np.eye(n), (Mk, n, n)))
    if friction:
        fr = np.zeros((Mk, n, 2 * n))
        for j in range(n):
            fr[:, j, 2 * j : 2 * j + 2] = reg.friction_columns[:, j, :]
        blocks.append(fr)
    return np.concatenate(blocks, axis=2)


def joint_agreement(
    reg: Regression,
    pi_hat: np.ndarray,
    mass_kg: float,
    offsets: bool,
    friction: bool,
    weights: np.ndarray,
    cov_method: str = "hac",
    joint_names: list[str] | None = None,
) -> dict | None:
    """Refit the payload's torque on each joint alone and test that the joints agree.

    Returns ``None`` when fewer than two joints see the payload, else a dict with the per-joint
    factors ``alpha`` and their standard errors, the per-joint masses ``alpha_j m_hat``, the
    Wald statistic, ``p_value``, the named joints and ``fires``.
    """
    n = reg.Y10.shape[1]
    g = reg.Y10 @ pi_hat  # (M, n) the payload's torque per joint
    A = _per_joint_design(reg, g, offsets, friction)
    b = reg.residual
    g_rms = np.sqrt(np.mean(g**2, axis=0))
    seen = g_rms > SEEN_FRACTION * max(float(g_rms.max()), 1e-300)  # joints the payload moves
    keep_cols = np.ones(A.shape[2], bool)
    keep_cols[:n] = seen
    x = np.zeros(A.shape[2])
    sw = np.sqrt(weights)
    for j in range(n):  # each joint's unknowns are its own: one small LS per joint
        cols = np.flatnonzero(np.any(A[:, j, :] != 0, axis=0) & keep_cols)
        if cols.size:
            x[cols] = np.linalg.lstsq(A[:, j, cols] * sw[j], b[:, j] * sw[j], rcond=None)[0]
    e = b - A @ x
    cov = np.full((n, n), np.inf)
    with np.errstate(all="ignore"):
        try:
            c, _, _ = covariance(A[:, :, keep_cols], e, weights, method=cov_method)
            idx = np.flatnonzero(seen)
            cov[np.ix_(idx, idx)] = c[: idx.size, : idx.size]
        except np.linalg.LinAlgError:
            return None
    alpha = np.where(seen, x[:n], np.nan)
    std = np.sqrt(np.where(np.diag(cov) > 0, np.diag(cov), np.inf))
    use = np.flatnonzero(np.isfinite(std) & (std < 0.5))
    names = joint_names or [f"joint {j + 1}" for j in range(n)]
    out = {
        "alpha": alpha.tolist(),
        "alpha_std": std.tolist(),
        "mass_per_joint_kg": (alpha * mass_kg).tolist(),
        "joints_used": [names[j] for j in use],
    }
    if use.size < 2:
        return {**out, "fires": False, "p_value": None, "wald": None, "dof": 0, "named": []}
    R = np.zeros((use.size - 1, n))
    R[np.arange(use.size - 1), use[:-1]] = 1.0
    R[np.arange(use.size - 1), use[-1]] = -1.0
    C = cov[np.ix_(use, use)]
    W, pval = _wald(R[:, use] @ alpha[use], R[:, use], C)
    wts = 1.0 / std[use] ** 2
    mean = float(np.sum(wts * alpha[use]) / np.sum(wts))
    dev = np.abs(alpha[use] - mean)
    named = [int(use[i]) for i in np.flatnonzero((dev > 3 * std[use]) & (dev > JOINT_TOLERANCE * abs(mean)))]
    fires = bool(pval < ALPHA and named)
    msg = _disagreement(names, named, alpha, std, mass_kg, mean, W, use.size - 1, pval)
    return {
        **out,
        "wald": W,
        "dof": int(use.size - 1),
        "p_value": pval,
        "named": [names[j] for j in named],
        "fires": fires,
        "message": msg,
    }


def _disagreement(names, named, alpha, std, mass_kg, mean, W, dof, pval) -> str:
    says = ", ".join(f"{names[j]} {alpha[j] * mass_kg:.4g} ± {std[j] * abs(mass_kg):.2g} kg" for j in named)
    return (
        f"joints_disagree: the payload estimated from each joint alone disagrees beyond its error bars "
        f"(Wald chi2 = {W:.4g} on {dof} dof, p = {pval:.2g}; {says}, all joints {mean * mass_kg:.4g} kg): "
        f"the torque scales (or the joint order or units) of {', '.join(names[j] for j in named)} look wrong; "
        "run `adaptarm calibrate` with a known mass"
    )


def physical_scales(names: list[str], mass_kg: float, arm_mass_kg: float) -> np.ndarray:
    """The physical scale of each payload parameter (see the module notes)."""
    m_ref = max(abs(mass_kg), 0.01 * arm_mass_kg)
    scale = {"m": m_ref, "h": m_ref * TOOL_LENGTH_M, "I": m_ref * TOOL_LENGTH_M**2}
    return np.array([scale["m" if n == "m_kg" else "h" if n.startswith("mc") else "I"] for n in names])


def unidentifiable(names: list[str], theta: np.ndarray, std: np.ndarray, scales: np.ndarray) -> list[str]:
    """One message per parameter whose error bar exceeds half of ``max(|value|, scale)``."""
    out = []
    for name, v, s, sc in zip(names, theta, std, scales, strict=True):
        if np.isfinite(s) and s > 0 and s <= 0.5 * max(abs(v), sc):
            continue
        unit = "kg" if name == "m_kg" else "kg m" if name.startswith("mc") else "kg m^2"
        rel = f"relative std {100 * s / abs(v):.3g} %" if v != 0 and np.isfinite(s) else "no finite error bar"
        out.append(
            f"unidentifiable: {name} = {v:.4g} ± {s:.2g} {unit} ({rel}, physical scale {sc:.2g} {unit}): "
            "excite the arm more (adaptarm excite) or estimate fewer parameters"
        )
    return out


def judge(
    reg: Regression,
    pmap: ParameterMap,
    x: np.ndarray,
    std: np.ndarray,
    names: list[str],
    p: int,
    *,
    com_m,
    offsets: bool,
    friction: bool,
    cov_method: str,
    weights: np.ndarray,
    arm_mass_kg: float,
    joint_names: list[str],
    residual: np.ndarray | None = None,
) -> Verdicts:
    """All three tests on one estimate; the verdict is the first that fires (module notes)."""
    com = np.asarray(com_m, float)
    nested = nested_model_test(reg, pmap.kind, com, offsets, friction, cov_method, residual, weights)
    if nested is not None and nested["fires"]:  # judge the joints with the model that fits
        rich = ParameterMap.for_kind(RICHER[pmap.kind])
        pi_hat = rich.dynamic_parameters(np.asarray(nested["theta_richer"]))
    else:
        pi_hat = pmap.dynamic_parameters(x[:p])
    joints = joint_agreement(
        reg, pi_hat, float(pi_hat[0]), offsets, friction, weights, cov_method, joint_names
    )
    scales = physical_scales(names[:p], float(pi_hat[0]), arm_mass_kg)
    unident = unidentifiable(names[:p], x[:p], std[:p], scales)
    warnings, verdict = [], "ok"
    for name, fired, msgs in (
        ("joints_disagree", joints is not None and joints["fires"], [joints and joints.get("message")]),
        ("model_inadequate", nested is not None and nested["fires"], [nested and nested.get("message")]),
        ("unidentifiable", bool(unident), unident),
    ):
        if fired:
            warnings += [m for m in msgs if m]
            verdict = name if verdict == "ok" else verdict
    tests = {
        "joint_agreement": joints,
        "nested_model": nested,
        "physical_scales": dict(zip(names[:p], scales.tolist(), strict=True)),
        "level": ALPHA,
    }
    return Verdicts(verdict, warnings, tests)
