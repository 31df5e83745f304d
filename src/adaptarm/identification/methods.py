"""Identification methods on a filtered regression: WLS, RLS, RPEM, physically consistent full inertia.

The unknowns are ``x = [theta, o, df]``: the payload parameters of a
:class:`~adaptarm.model.payload.ParameterMap`, with ``offsets`` one torque offset per joint, and
with ``friction`` per-joint corrections to the model's viscous and Coulomb coefficients.
The design is ``A[k, j] = [Y10[k, j] S, e_j]`` and the data ``b[k, j] = r[k, j] - Y10[k, j] pi0``.

* ``wls``: weighted batch least squares; the weight of joint ``j`` is ``1 / sigma_j^2`` with
  ``sigma_j^2`` the variance of joint ``j``'s residual, re-estimated over three passes
  (iteratively reweighted LS; Gautier & Khalil 1990 use the same per-joint weighting).
* ``rls``: :class:`~adaptarm.control.estimators.RLSEstimator` over the samples, with the WLS noise
  levels as ``W`` and forgetting.
* ``rpem``: :class:`~adaptarm.control.estimators.RPEMEstimator` (Egeland 1987, eqs. 8-10) driven
  offline, prediction error ``b - A x``, sensitivity ``A^T``, ``V = 0``.
* ``full`` parameters are made physically consistent with Pinocchio's log-Cholesky
  parameterisation (``pin.LogCholeskyParameters``; Rucker & Wensing 2022): WLS over the 10
  log-Cholesky coordinates (``scipy.optimize.least_squares``, analytic Jacobian from
  ``calculateJacobian``), so the mass is positive, the inertia positive definite and the
  triangle inequality holds by construction.

``mass_first_moment`` (the CLI's ``mass_com``) treats the load as a point mass: the inertia about
the tool origin that ``m`` and ``m c`` imply, ``(|m c|^2 I - (m c)(m c)^T) / m``, is put into
``pi0`` and the fit repeated (three passes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from adaptarm.control.estimators.rls import RLSEstimator
from adaptarm.control.estimators.rpem import RPEMEstimator
from adaptarm.identification.regression import Regression
from adaptarm.model.payload import ParameterMap

__all__ = [
    "design",
    "Fit",
    "fit_recursive",
    "fit_wls",
    "METHODS",
    "point_mass_inertia",
    "variance_inflation",
    "weighted_condition_number",
    "wls",
]

METHODS = ("wls", "rls", "rpem")


@dataclass
class Fit:
    """One method's result on the unknowns ``x = [theta, o]``.

    Attributes
    ----------
    x : ndarray (P,)
    names : list of str
    residual : ndarray (M, n)
        ``b - A x``.
    weights : ndarray (n,)
        Per-joint weights ``1 / sigma_j^2``.
    history : ndarray (M, P), optional
        Running estimate of a recursive method.
    history_var : ndarray (M, P), optional
        Its own (white-residual) variance at each sample.
    notes : list of str
    """

    method: str
    x: np.ndarray
    names: list[str]
    residual: np.ndarray
    weights: np.ndarray
    history: np.ndarray | None = None
    history_var: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


def point_mass_inertia(theta4: np.ndarray) -> np.ndarray:
    """Inertia about the tool origin of a point mass with ``[m, m cx, m cy, m cz]``."""
    m, h = float(theta4[0]), np.asarray(theta4[1:4], dtype=float)
    if m <= 1e-6:
        return np.zeros((3, 3))
    return (float(h @ h) * np.eye(3) - np.outer(h, h)) / m


def design(
    reg: Regression, pmap: ParameterMap, offsets: bool, friction: bool = False
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``A`` (M, n, P) and ``b`` (M, n) for the unknowns ``[theta, offsets, friction corrections]``."""
    M, n, _ = reg.Y10.shape
    blocks = [reg.Y10 @ pmap.S]
    b = reg.residual - reg.Y10 @ pmap.pi0
    names = list(pmap.names)
    if offsets:
        blocks.append(np.broadcast_to(np.eye(n), (M, n, n)))
        names += [f"offset{j + 1}_Nm" for j in range(n)]
    if friction:  # joint j's row holds qd_j and tanh(qd_j / eps) in its own two columns
        fr = np.zeros((M, n, 2 * n))
        for j in range(n):
            fr[:, j, 2 * j : 2 * j + 2] = reg.friction_columns[:, j, :]
        blocks.append(fr)
        names += [f"{k}{j + 1}" for j in range(n) for k in ("dFv_Nms", "dFc_Nm")]
    A = np.concatenate(blocks, axis=2) if len(blocks) > 1 else blocks[0]
    return A, b, names


def _wls_solve(A: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    sw = np.sqrt(w)[None, :, None]
    Aw = (A * sw).reshape(-1, A.shape[2])
    bw = (b * sw[..., 0]).ravel()
    x, *_ = np.linalg.lstsq(Aw, bw, rcond=None)
    return x


def wls(A: np.ndarray, b: np.ndarray, *, passes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Iteratively reweighted LS with per-joint weights; returns ``x`` and the weights ``1/sigma_j^2``."""
    n = b.shape[1]
    w = np.ones(n)
    for _ in range(passes):
        x = _wls_solve(A, b, w)
        e = b - A @ x
        var = np.maximum(np.mean(e**2, axis=0), 1e-12)
        w = 1.0 / var
    return _wls_solve(A, b, w), w


def _named_map(pmap: ParameterMap, pi0: np.ndarray) -> ParameterMap:
    return ParameterMap(pmap.kind, pmap.names, pmap.S, pi0)


def fit_wls(
    reg: Regression, pmap: ParameterMap, offsets: bool, friction: bool = False
) -> tuple[Fit, ParameterMap, np.ndarray]:
    """WLS fit; returns the fit, the (possibly point-mass-updated) map and the design ``A``."""
    notes = []
    passes = 3 if pmap.kind == "mass_first_moment" else 1
    for _ in range(passes):
        A, b, names = design(reg, pmap, offsets, friction)
        x, w = wls(A, b)
        if pmap.kind == "mass_first_moment":
            i_o = point_mass_inertia(x[:4])
            pi0 = np.zeros(10)
            pi0[4:] = [i_o[0, 0], i_o[0, 1], i_o[1, 1], i_o[0, 2], i_o[1, 2], i_o[2, 2]]
            pmap = _named_map(pmap, pi0)
    if pmap.kind == "mass_first_moment":
        notes.append("mass_com: point-mass inertia about the tool origin implied by m and m c, 3 passes")
        A, b, names = design(reg, pmap, offsets, friction)
        x, w = wls(A, b)
    fit = Fit("wls", x, names, b - A @ x, w, notes=notes)
    if pmap.kind == "full":
        fit = _make_consistent(fit, A, b, pmap.p)
    return fit, pmap, A


def _lc_to_pi(z: np.ndarray) -> np.ndarray:
    return np.asarray(pin.LogCholeskyParameters(z).toDynamicParameters(), dtype=float)


def _lc_jac(z: np.ndarray) -> np.ndarray:
    return np.asarray(pin.LogCholeskyParameters(z).calculateJacobian(), dtype=float)


def _make_consistent(fit: Fit, A: np.ndarray, b: np.ndarray, p: int) -> Fit:
    """Refit ``full`` over log-Cholesky coordinates (positive mass, PD inertia, triangle inequality)."""
    from adaptarm.model.payload import inertia_problem

    x_ls = fit.x
    m_ls = float(x_ls[0])
    i_o = np.array([[x_ls[4], x_ls[5], x_ls[7]], [x_ls[5], x_ls[6], x_ls[8]], [x_ls[7], x_ls[8], x_ls[9]]])
    if m_ls > 0:
        c = x_ls[1:4] / m_ls
        i_c = i_o - m_ls * (float(c @ c) * np.eye(3) - np.outer(c, c))
        if inertia_problem(i_c) is None and np.all(np.linalg.eigvalsh(i_c) > 0):
            fit.notes.append("full: the unconstrained WLS estimate is physically consistent")
            return fit
    # start: a small sphere at the estimated centre of mass
    m0 = max(m_ls, 1e-2)
    c0 = np.clip(x_ls[1:4] / m0, -1.0, 1.0)
    target = pin.Inertia(m0, c0, np.eye(3) * 1e-4 * m0).toDynamicParameters()
    z0 = least_squares(lambda z: _lc_to_pi(z) - target, np.zeros(10), jac=_lc_jac).x
    sw = np.sqrt(fit.weights)[None, :, None]
    Aw = (A * sw).reshape(-1, A.shape[2])
    bw = (b * sw[..., 0]).ravel()
    n_off = A.shape[2] - p
    x0 = np.concatenate([z0, x_ls[p:]])

    def res(v):
        return Aw[:, :p] @ _lc_to_pi(v[:p]) + Aw[:, p:] @ v[p:] - bw

    def jac(v):
        return np.hstack([Aw[:, :p] @ _lc_jac(v[:p]), Aw[:, p:]]) if n_off else Aw @ _lc_jac(v[:p])

    with np.errstate(over="ignore", invalid="ignore"):  # exp() of trial steps may overflow
        sol = least_squares(res, x0, jac=jac, method="trf", x_scale="jac")
    x = np.concatenate([_lc_to_pi(sol.x[:p]), sol.x[p:]])
    fit.notes.append(
        "full: unconstrained WLS estimate not physically consistent; refitted over Pinocchio's "
        "log-Cholesky parameters"
    )
    return Fit(fit.method, x, fit.names, b - A @ x, fit.weights, notes=fit.notes)


def _p0_scale(A: np.ndarray, w: np.ndarray) -> np.ndarray:
    """A diffuse prior: 1e4 times the WLS variances' scale, per unknown."""
    H = np.einsum("kjp,kjq->pq", A * w[None, :, None], A)
    return 1e4 * np.diag(np.linalg.inv(H)) * A.shape[0]


def fit_recursive(method: str, A: np.ndarray, b: np.ndarray, w: np.ndarray, *, forgetting: float) -> Fit:
    """Drive :class:`RLSEstimator` (``rls``) or :class:`RPEMEstimator` (``rpem``) through the samples."""
    M, n, P = A.shape
    W = np.diag(1.0 / w)
    P0 = np.diag(_p0_scale(A, w))
    x0 = np.zeros(P)
    hist = np.empty((M, P))
    hvar = np.empty((M, P))
    if method == "rls":
        est = RLSEstimator(x0, P0, W, forgetting=forgetting)
        for k in range(M):
            est.update_regression(b[k], A[k])
            hist[k] = est.theta
            hvar[k] = np.diag(est.P)
        notes = [
            f"rls: forgetting {forgetting:.6g} per sample (memory {1 / max(1 - forgetting, 1e-12):.3g} samples)"
        ]
    elif method == "rpem":
        est = RPEMEstimator(x0, P0, 0.0, W, trace_limit=1e3 * float(np.trace(P0)))
        for k in range(M):
            eps = b[k] - A[k] @ est.theta
            est.update(eps, A[k].T)
            hist[k] = est.theta
            hvar[k] = np.diag(est.P)
        notes = ["rpem: Egeland (1987) eqs. (8)-(10) offline, V = 0, W = diag(sigma_j^2) from WLS"]
    else:  # pragma: no cover - guarded by the CLI
        raise ValueError(method)
    x = hist[-1].copy()
    return Fit(method, x, [], b - A @ x, w, history=hist, history_var=hvar, notes=notes)


def weighted_condition_number(A: np.ndarray, w: np.ndarray, p: int) -> float:
    """Condition number of the first ``p`` columns of the weighted design, each scaled to unit norm.

    ``estimate`` reports it for all unknowns (payload parameters, offsets, friction
    corrections), the matrix whose conditioning decides how well they can be told apart.
    """
    Aw = (A[:, :, :p] * np.sqrt(w)[None, :, None]).reshape(-1, p)
    norms = np.linalg.norm(Aw, axis=0)
    if np.any(norms == 0):
        return float("inf")
    return float(np.linalg.cond(Aw / norms))


def variance_inflation(A: np.ndarray, w: np.ndarray, p: int) -> np.ndarray:
    """Variance inflation factor of each payload parameter, given all other unknowns (offsets too)."""
    Aw = (A * np.sqrt(w)[None, :, None]).reshape(-1, A.shape[2])
    norms = np.linalg.norm(Aw, axis=0)
    norms[norms == 0] = 1.0
    C = (Aw / norms).T @ (Aw / norms)
    try:
        return np.diag(np.linalg.inv(C))[:p]
    except np.linalg.LinAlgError:
        return np.full(p, np.inf)
