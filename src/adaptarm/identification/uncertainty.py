"""Standard errors that hold when the residuals of a log are coloured.

The residual of a real log is not white: friction and model errors follow the motion, the
filter correlates neighbouring samples. The white-noise covariance ``(A^T W A)^-1`` (what a
recursive estimator's ``P`` reports) is then far too small. We use the heteroskedasticity-
and autocorrelation-consistent (HAC) sandwich of Newey & West (1987),

    Cov(theta) = H^-1 S H^-1,   H = sum_k A_k^T W A_k,
    S = Gamma_0 + sum_{l=1}^{L} (1 - l / (L + 1)) (Gamma_l + Gamma_l^T),
    Gamma_l = sum_k s_k s_{k-l}^T,   s_k = A_k^T W e_k,

(Bartlett kernel) with the bandwidth ``L`` chosen from the data by Andrews' (1991, eq. 6.2
and sec. 6) AR(1) plug-in rule, ``L = 1.1447 (alpha(1) M)^(1/3)``, after VAR(1)
prewhitening of the scores (Andrews & Monahan 1992): ``s_k = Phi^T s_{k-1} + u_k``, the HAC
estimate of the innovations ``u``, recoloured by ``(I - Phi^T)^-1``. ``k`` runs over time
samples; all joints of one sample enter one score ``s_k``, so correlation across joints is
kept too.

Measured on 40 synthetic logs (``docs/identification.md``): without prewhitening the error
bars covered 95-100 % on 20 s logs but only 57-80 % on 10 s windows; with it, 90-100 % on
both.
"""

from __future__ import annotations

import numpy as np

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
    "stationary-noise sandwich: per-joint residual autocovariances, flat-top (trapezoid) lag window of "
    "Politis & Romano (1995) with the empirical bandwidth rule of Politis (2003)"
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
) -> tuple[np.ndarray, np.ndarray, float]:
    """Sandwich covariance for noise that is stationary per joint (``--covariance stationary``).

    ``Cov = H^-1 S H^-1`` with ``S = sum_l k(l/L) sum_k A_k^T W G(l) W A_{k-l}`` and
    ``G(l) = diag_j (1/M) sum_k e_j(k) e_j(k-l)``: the residual's autocovariance is estimated
    per joint over all samples, not the scores' (whose products with the slowly varying
    regressor make a kernel estimate biased and noisy), and ``k`` is the flat-top trapezoid
    (1 up to ``L/2``, then linear to 0 at ``L``) of Politis & Romano (1995), whose bias does not
    grow with the slowly decaying, oscillating autocorrelation of a zero-phase-filtered residual
    kept at ten times its cut-off. ``L = 2 m`` by :func:`politis_lag`. Returns
    ``(cov, cov_white, L)`` like :func:`hac_covariance`.
    """
    M = A.shape[0]
    Aw = A * w[None, :, None]
    if sample_weights is not None:
        Aw = Aw * np.asarray(sample_weights, float)[:, None, None]
    H = np.einsum("kjp,kjq->pq", Aw, A)
    L = float(2 * politis_lag(e)) if bandwidth is None else float(bandwidth)
    S = np.einsum("kjp,j,kjq->pq", Aw, np.sum(e * e, axis=0) / M, Aw)
    for lag in range(1, min(int(L), M - 1) + 1):
        g = np.sum(e[lag:] * e[: M - lag], axis=0) / M
        T = np.einsum("kjp,j,kjq->pq", Aw[lag:], g, Aw[: M - lag])
        S += min(1.0, 2.0 * (1.0 - lag / L)) * (T + T.T)
    Hinv = np.linalg.pinv(H, rcond=1e-14, hermitian=True)
    cov = Hinv @ S @ Hinv
    dof = max(e.size - A.shape[2], 1)
    sigma2 = float(np.sum(w[None, :] * e**2) / dof)
    return 0.5 * (cov + cov.T), sigma2 * Hinv, L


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
    """The sandwich of ``method``: ``"hac"`` (:func:`hac_covariance` with VAR(1) prewhitening, the
    default) or ``"stationary"`` (:func:`noise_covariance`)."""
    if method == "hac":
        return hac_covariance(A, e, w, prewhiten=True, sample_weights=sample_weights)
    return noise_covariance(A, e, w, sample_weights=sample_weights)
