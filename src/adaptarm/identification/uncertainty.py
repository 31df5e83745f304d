"""Standard errors that hold when the residuals of a log are coloured.

The residual of a real log is not white: the zero-phase filter correlates neighbouring kept
samples (they are ten times oversampled), friction and model errors follow the motion, sensor
noise may be coloured. The white-noise covariance ``(A^T W A)^-1`` (what a recursive
estimator's ``P`` reports) is then far too small.

Default (:func:`hac_covariance`): the HAC sandwich of Newey & West (1987) on the scores
``s_k = A_k^T W e_k``,

    Cov(theta) = H^-1 S H^-1,   H = sum_k A_k^T W A_k,
    S = Gamma_0 + sum_{l=1}^{L} (1 - l / (L + 1)) (Gamma_l + Gamma_l^T),   Gamma_l = sum_k s_k s_{k-l}^T,

(Bartlett kernel, Andrews' 1991 AR(1) plug-in bandwidth ``L = 1.1447 (alpha(1) M)^(1/3)``)
after VAR(1) prewhitening (Andrews & Monahan 1992, ``s_k = Phi^T s_{k-1} + u_k``, recoloured by
``(I - Phi^T)^-1``). ``k`` runs over time samples; all joints of one sample enter one score.
On the oversampled residual a kernel estimate is biased low and the fit removes from the
residuals the part of the noise that looks like the regressors; prewhitening over-corrects
(``Phi`` near its 0.97 cap), so the bar is wider than the errors' spread and varies between
logs of one motion.

Alternative (:func:`noise_covariance`, ``--covariance stationary``): the estimate is linear in
the noise, ``theta_hat - theta = G eps`` with ``G = H^-1 A^T W``, so for noise that is
stationary per joint its covariance is exactly ``G Sigma G^T``, with ``Sigma`` from the
residuals' autocovariance corrected for the fit's projection. It matches the errors' spread
when the residual is noise, but counts a model error that follows the motion (friction off by
10 %) as long-correlated noise and is then wider than the HAC (``docs/identification.md``).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

__all__ = [
    "andrews_bandwidth",
    "COVARIANCE_METHOD",
    "covariance",
    "COVARIANCES",
    "HAC_METHOD",
    "hac_covariance",
    "noise_covariance",
    "politis_lag",
]

COVARIANCE_METHOD = (
    "exact covariance G Sigma G^T under per-joint stationary noise, residual autocovariances corrected for "
    "the fit's projection, flat-top lag window of Politis & Romano (1995), bandwidth 4 m (Politis 2003)"
)
COVARIANCES = ("hac", "stationary")
HAC_METHOD = "HAC of the scores: Bartlett kernel, Andrews (1991) AR(1) bandwidth, VAR(1) prewhitening (Andrews & Monahan 1992)"


def politis_lag(e: np.ndarray, K: int = 5, c: float = 2.0) -> int:
    """Politis (2003) rule: the smallest lag ``m`` after which ``K`` residual autocorrelations in a
    row stay within ``c sqrt(log10(M) / M)``; the flat-top window is then ``2 m`` long.

    ``e`` is (M, n); the autocorrelation is averaged over the joints.
    """
    M = e.shape[0]
    x = e - e.mean(axis=0)
    var = np.maximum(np.sum(x * x, axis=0), 1e-300)
    lags = max(min(M // 3, 400), K + 2)
    r = np.array([np.mean(np.sum(x[lag:] * x[: M - lag], axis=0) / var) for lag in range(lags)])
    thr = c * np.sqrt(np.log10(max(M, 10)) / M)
    for m in range(1, lags - K):
        if np.all(np.abs(r[m + 1 : m + 1 + K]) < thr):
            return m
    return lags // 2


def noise_covariance(
    A: np.ndarray,
    e: np.ndarray,
    w: np.ndarray,
    *,
    bandwidth: float | None = None,
    sample_weights: np.ndarray | None = None,
    iterations: int = 3,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Covariance for noise that is stationary per joint, with the fit's bias taken out
    (``--covariance stationary``).

    The estimate is ``theta_hat - theta = G eps`` with ``G = H^-1 A^T W``, so under per-joint
    stationary noise with autocovariance ``gamma_j(l)`` its covariance is exactly
    ``G Sigma(gamma) G^T`` (no kernel approximation). ``gamma`` is estimated from the residuals
    ``e = (I - P) eps``, whose autocovariance is biased by the projection ``P = A G``: the fit
    takes out the part of the noise that looks like the regressors, which is the part that
    matters. Its expectation ``E[gamma_hat](gamma)`` is linear in ``gamma`` and computed exactly
    (band sums of ``Sigma - P Sigma - Sigma P^T + P Sigma P^T``); the bias is removed by the
    fixed point ``gamma = gamma_hat - (E[gamma_hat](gamma) - gamma)`` (``iterations`` steps).
    Lags up to ``L = 4 m`` (:func:`politis_lag`) enter through the flat-top window of Politis &
    Romano (1995). Returns ``(cov, cov_white, L)`` like :func:`hac_covariance`.
    """
    M, n, P = A.shape
    Aw = A * w[None, :, None]
    if sample_weights is not None:
        Aw = Aw * np.asarray(sample_weights, float)[:, None, None]
    H = np.einsum("kjp,kjq->pq", Aw, A)
    Hinv = np.linalg.pinv(H, rcond=1e-14, hermitian=True)
    G = np.einsum("ap,kjp->akj", Hinv, Aw)
    L = int(min(4 * politis_lag(e) if bandwidth is None else bandwidth, M - 2))
    g_hat = np.array([np.sum(e[lag:] * e[: M - lag], axis=0) / M for lag in range(L + 1)])
    k = np.minimum(1.0, 2.0 * (1.0 - np.arange(L + 1) / max(L, 1)))[:, None]
    k[0] = 1.0
    gam = g_hat * k
    for _ in range(iterations):
        C, SG = _exact(G, gam)
        gam = (g_hat - (_expected_acf(A, SG, C, gam) - gam)) * k
    cov, _ = _exact(G, gam)
    dof = max(e.size - P, 1)
    sigma2 = float(np.sum(w[None, :] * e**2) / dof)
    return cov, sigma2 * Hinv, float(L)


def _exact(G: np.ndarray, gam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``G Sigma G^T`` and ``Sigma G^T`` (M, n, P) for per-joint autocovariances ``gam`` (L+1, n)."""
    P, M, n = G.shape
    SG = np.empty((M, n, P))
    for j in range(n):
        ker = np.concatenate([gam[:0:-1, j], gam[:, j]])  # lags -L..L, symmetric
        for a in range(P):
            SG[:, j, a] = signal.fftconvolve(G[a, :, j], ker, mode="same")
    C = np.einsum("akj,kjb->ab", G, SG)
    return 0.5 * (C + C.T), SG


def _expected_acf(A: np.ndarray, SG: np.ndarray, C: np.ndarray, gam: np.ndarray) -> np.ndarray:
    """``E[(1/M) sum_k e_j(k) e_j(k-l)]`` for ``e = (I - A G) eps`` under ``gam``."""
    M = A.shape[0]
    AC = A @ C
    out = np.empty_like(gam)
    for lag in range(gam.shape[0]):
        b1 = np.einsum("kjp,kjp->j", A[lag:], SG[: M - lag])  # band sum of P Sigma
        b2 = np.einsum("kjp,kjp->j", SG[lag:], A[: M - lag])  # of Sigma P^T
        b3 = np.einsum("kjp,kjp->j", AC[lag:], A[: M - lag])  # of P Sigma P^T
        out[lag] = ((M - lag) * gam[lag] - b1 - b2 + b3) / M
    return out


def andrews_bandwidth(scores: np.ndarray) -> float:
    """Andrews (1991) AR(1) plug-in bandwidth for the Bartlett kernel; ``scores`` is (M, p)."""
    M = scores.shape[0]
    num = den = 0.0
    for a in range(scores.shape[1]):
        x = scores[:, a] - scores[:, a].mean()
        xx = float(x[:-1] @ x[:-1])
        if xx <= 0:
            continue
        rho = float(np.clip(x[1:] @ x[:-1] / xx, -0.99, 0.99))
        s2 = float(np.mean((x[1:] - rho * x[:-1]) ** 2))
        num += 4 * rho**2 * s2**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)
        den += s2**2 / (1 - rho) ** 4
    alpha = num / den if den > 0 else 0.0
    return float(min(1.1447 * (alpha * M) ** (1 / 3), M - 1))


def hac_covariance(
    A: np.ndarray,
    e: np.ndarray,
    w: np.ndarray,
    *,
    bandwidth: float | None = None,
    prewhiten: bool = True,
    sample_weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """HAC covariance of a weighted least-squares estimate.

    Parameters
    ----------
    A : ndarray (M, n, P)
        Design: row ``A[k, j]`` maps the unknowns to joint ``j`` at sample ``k``.
    e : ndarray (M, n)
        Residuals at the estimate.
    w : ndarray (n,)
        Per-joint weights used by the estimate.
    bandwidth : float, optional
        Bartlett bandwidth ``L`` in samples (default: Andrews' plug-in).
    prewhiten : bool
        VAR(1) prewhitening (Andrews & Monahan 1992) before the kernel estimate.
    sample_weights : ndarray (M,), optional
        Weights ``lambda_k`` of the samples in the estimate (RLS forgetting:
        ``lambda^(M-1-k)``); ``H`` and the scores carry them.

    Returns
    -------
    cov_hac : ndarray (P, P)
        The sandwich covariance.
    cov_white : ndarray (P, P)
        ``sigma^2 H^-1`` with ``sigma^2`` the weighted residual variance: what white
        residuals would give.
    bandwidth : float
    """
    Aw = A * w[None, :, None]
    if sample_weights is not None:
        Aw = Aw * np.asarray(sample_weights, float)[:, None, None]
    H = np.einsum("kjp,kjq->pq", Aw, A)
    scores = np.einsum("kjp,kj->kp", Aw, e)
    recolor = None
    if prewhiten:  # Andrews & Monahan (1992): VAR(1) prewhitening, HAC of the innovations, recolouring
        phi, *_ = np.linalg.lstsq(scores[:-1], scores[1:], rcond=None)  # s_k^T = s_{k-1}^T phi
        eig = np.abs(np.linalg.eigvals(phi))
        if eig.max() > 0.97:  # keep (I - phi) invertible, as Andrews & Monahan do
            phi *= 0.97 / eig.max()
        scores = scores[1:] - scores[:-1] @ phi
        recolor = np.linalg.inv(np.eye(phi.shape[0]) - phi.T)
    L = andrews_bandwidth(scores) if bandwidth is None else float(bandwidth)
    S = scores.T @ scores
    for lag in range(1, int(np.floor(L)) + 1):
        g = scores[lag:].T @ scores[:-lag]
        S += (1.0 - lag / (L + 1.0)) * (g + g.T)
    if recolor is not None:
        S = recolor @ S @ recolor.T * (A.shape[0] / scores.shape[0])
    Hinv = np.linalg.pinv(H, rcond=1e-14, hermitian=True)
    cov = Hinv @ S @ Hinv
    dof = max(e.size - A.shape[2], 1)
    sigma2 = float(np.sum(w[None, :] * e**2) / dof)
    return 0.5 * (cov + cov.T), sigma2 * Hinv, L


def covariance(
    A: np.ndarray,
    e: np.ndarray,
    w: np.ndarray,
    *,
    method: str = "hac",
    sample_weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The covariance of ``method``: ``"hac"`` (:func:`hac_covariance` with VAR(1) prewhitening, the
    default) or ``"stationary"`` (:func:`noise_covariance`)."""
    if method == "hac":
        return hac_covariance(A, e, w, prewhiten=True, sample_weights=sample_weights)
    return noise_covariance(A, e, w, sample_weights=sample_weights)
