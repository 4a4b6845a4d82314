"""Covariance of least-squares estimates when the residuals are serially correlated.

Residuals come in independent segments (one per test window); within a segment they may be correlated
(band-limited load-cell noise, model misfit). Two estimators of the covariance of the fit variables:

- ``ar1_covariance``: s^2 (J^T J)^-1 times the AR(1) long-run variance factor (1 + rho) / (1 - rho);
  exact for AR(1) noise and slowly varying Jacobian columns, otherwise a guess.
- ``ar_sandwich_covariance`` (the one ``identify.fitting.summarise`` reports): per segment, an AR(p)
  model of the residuals (Yule-Walker, order by AIC, p <= ``AR_ORDER_MAX``) gives the noise covariance
  Sigma_i (Toeplitz of the model's autocovariance); cov = (J^T J)^-1 (sum_i J_i^T Sigma_i J_i) (J^T J)^-1
  times n / (n - p). It allows a different noise level and spectrum per test (tests at different drive
  frequencies are decimated to different sample rates, so the same band-limited noise is correlated
  over a different number of samples), and weights the spectrum where each Jacobian column has its
  power instead of at zero frequency only.
- ``hac_covariance``: the sandwich (J^T J)^-1 S (J^T J)^-1 with S the Newey-West (Bartlett kernel)
  long-run covariance of the scores J_t r_t within each segment, summed over segments, scaled by
  n / (n - p) for the fitted degrees of freedom. Right for any short-memory noise spectrum and for
  every Jacobian column, as long as the noise correlation is short against the bandwidth.

Segments are given as ``offsets`` (cumulative lengths, ``offsets[0] = 0``).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_toeplitz
from scipy.signal import fftconvolve, lfilter, lfiltic

AR_ORDER_MAX = 8
RHO_MAX = 0.999  # lag-1 autocorrelation above this is treated as a unit root (factor capped)
FACTOR_CAP = 1e3


def window_offsets(windows) -> np.ndarray:
    """Offsets of the residual segments of ``identify.problem.Window``s (the scored samples of each)."""
    return np.cumsum([0] + [int(w.mask.sum()) for w in windows])


def lag1_autocorrelation(residuals: np.ndarray, offsets: np.ndarray) -> float:
    """Pooled lag-1 autocorrelation of the residuals, each segment centred on its own mean."""
    num = den = 0.0
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        seg = residuals[a:b] - residuals[a:b].mean()
        num += float(seg[1:] @ seg[:-1])
        den += float(seg @ seg)
    return num / den if den > 0 else 0.0


def ar1_factor(rho: float) -> float:
    """Long-run variance over variance of an AR(1) process, (1 + rho) / (1 - rho), at least 1."""
    if rho >= RHO_MAX:
        return FACTOR_CAP
    return max(1.0, (1.0 + rho) / (1.0 - rho))


def andrews_bandwidth(residuals: np.ndarray, offsets: np.ndarray, cap_fraction: float = 0.25) -> int:
    """Bartlett-kernel lag truncation L from Andrews' (1991) AR(1) plug-in rule,
    L = 1.1447 (a n)^(1/3), a = 4 rho^2 / ((1 - rho)^2 (1 + rho)^2), n = the median segment length;
    at least the Newey-West default 4 (n/100)^(2/9), at most ``cap_fraction`` of a segment."""
    lengths = np.diff(offsets)
    n = float(np.median(lengths))
    rho = min(max(lag1_autocorrelation(residuals, offsets), -0.99), 0.99)
    a = 4.0 * rho ** 2 / ((1.0 - rho) ** 2 * (1.0 + rho) ** 2)
    lag = max(1.1447 * (a * n) ** (1.0 / 3.0), 4.0 * (n / 100.0) ** (2.0 / 9.0))
    return int(min(np.ceil(lag), max(1, cap_fraction * lengths.min())))


def long_run_score_covariance(jac: np.ndarray, residuals: np.ndarray, offsets: np.ndarray,
                              bandwidth: int) -> np.ndarray:
    """S = sum over segments of sum_{|l| <= L} (1 - |l| / (L + 1)) sum_t g_t g_{t-l}^T, g_t = J_t r_t."""
    p = jac.shape[1]
    s = np.zeros((p, p))
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        g = jac[a:b] * residuals[a:b, None]
        s += g.T @ g
        for lag in range(1, min(bandwidth, b - a - 1) + 1):
            gamma = g[lag:].T @ g[:-lag]
            s += (1.0 - lag / (bandwidth + 1.0)) * (gamma + gamma.T)
    return s


def hac_covariance(jac: np.ndarray, residuals: np.ndarray, offsets: np.ndarray,
                   bandwidth: int | None = None, rcond: float = 1e-12) -> tuple[np.ndarray, int]:
    """Newey-West sandwich covariance of the fit variables and the bandwidth used."""
    n, p = jac.shape
    lag = andrews_bandwidth(residuals, offsets) if bandwidth is None else bandwidth
    bread = np.linalg.pinv(jac.T @ jac, rcond=rcond)
    meat = long_run_score_covariance(jac, residuals, offsets, lag)
    cov = bread @ meat @ bread * (n / max(n - p, 1))
    return 0.5 * (cov + cov.T), lag


def ar1_covariance(jac: np.ndarray, residuals: np.ndarray, offsets: np.ndarray,
                   rcond: float = 1e-12) -> tuple[np.ndarray, float]:
    """s^2 (J^T J)^-1 (s^2 = SSR / (n - p)) inflated by the AR(1) factor; returns (cov, factor)."""
    n, p = jac.shape
    s2 = float(residuals @ residuals) / max(n - p, 1)
    factor = ar1_factor(lag1_autocorrelation(residuals, offsets))
    return np.linalg.pinv(jac.T @ jac, rcond=rcond) * s2 * factor, factor


def autocovariance(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Biased sample autocovariance of the centred series, lags 0..max_lag (a positive-definite sequence)."""
    x = x - x.mean()
    n = len(x)
    full = np.correlate(x, x, mode="full")[n - 1:n + max_lag] / n
    return np.concatenate([full, np.zeros(max_lag + 1 - len(full))])


def yule_walker(x: np.ndarray, order_max: int = AR_ORDER_MAX) -> tuple[np.ndarray, float]:
    """AR coefficients phi (x_t = sum_j phi_j x_{t-j} + e_t) and innovation variance, the order
    0..order_max with the least AIC = n log(sigma_e^2) + 2 p (Yule-Walker equations)."""
    n = len(x)
    order_max = max(0, min(order_max, n // 10))
    gamma = autocovariance(x, order_max)
    if gamma[0] <= 0:
        return np.zeros(0), 0.0
    best = (n * np.log(gamma[0]), np.zeros(0), float(gamma[0]))
    for p in range(1, order_max + 1):
        phi = solve_toeplitz(gamma[:p], gamma[1:p + 1])
        sigma2 = float(gamma[0] - phi @ gamma[1:p + 1])
        if sigma2 <= 0:
            break
        aic = n * np.log(sigma2) + 2 * p
        if aic < best[0]:
            best = (aic, phi, sigma2)
    return best[1], best[2]


def ar_autocovariance(phi: np.ndarray, sample_gamma: np.ndarray, n: int) -> np.ndarray:
    """Autocovariance of the fitted AR model, lags 0..n-1: the sample values up to lag p (Yule-Walker
    matches them), then the AR recursion gamma_k = sum_j phi_j gamma_{k-j}."""
    p = len(phi)
    gamma = np.zeros(n)
    gamma[:min(p + 1, n)] = sample_gamma[:min(p + 1, n)]
    if p == 0 or n <= p + 1:
        return gamma
    # the recursion is the AR filter run on zero input from the state gamma_p, ..., gamma_1
    denominator = np.concatenate([[1.0], -phi])
    state = lfiltic([1.0], denominator, gamma[p:0:-1])
    gamma[p + 1:] = lfilter([1.0], denominator, np.zeros(n - p - 1), zi=state)[0]
    return gamma


def toeplitz_times(gamma: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Sigma @ matrix for the symmetric Toeplitz Sigma[s, t] = gamma[|s - t|], by FFT convolution
    (a dense n x n product is slow when BLAS threads compete for the cores)."""
    symmetric = np.concatenate([gamma[:0:-1], gamma])
    return fftconvolve(matrix, symmetric[:, None], mode="valid", axes=0)


def ar_sandwich_covariance(jac: np.ndarray, residuals: np.ndarray, offsets: np.ndarray,
                           order_max: int = AR_ORDER_MAX, rcond: float = 1e-12) -> tuple[np.ndarray, float]:
    """Sandwich covariance of the fit variables with a per-segment AR(p) noise model.

    cov = B (sum_i c_i J_i^T Sigma_i J_i) B, B = (J^T J)^-1. c_i = n_i / (n_i - h_i) corrects for the
    noise power the fit removed from segment i's residuals, h_i = tr(B J_i^T R_i J_i) with R_i the
    noise correlation (for white noise the h_i are the leverages and sum to p: the usual n / (n - p)).
    Returns (cov, factor): factor is the median over segments of the AR model's long-run variance over
    its variance (the sum of its autocorrelations over all lags; 1 for white noise), for the report.
    """
    p = jac.shape[1]
    bread = np.linalg.pinv(jac.T @ jac, rcond=rcond)
    meat = np.zeros((p, p))
    factors = []
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        seg, j_seg, n_seg = residuals[a:b], jac[a:b], b - a
        if n_seg < 2:
            meat += j_seg.T @ j_seg * float(seg @ seg)
            continue
        phi, _sigma2 = yule_walker(seg, order_max)
        sample = autocovariance(seg, len(phi))
        # the mean of the residuals (an offset the model could not absorb) counts as noise too
        sample[0] += seg.mean() ** 2
        gamma = ar_autocovariance(phi, sample, n_seg)
        if gamma[0] <= 0:
            continue
        part = j_seg.T @ toeplitz_times(gamma, j_seg)
        removed = float(np.trace(bread @ part)) / gamma[0]
        meat += part * n_seg / max(n_seg - removed, 0.5 * n_seg)
        factors.append(float((gamma[0] + 2 * gamma[1:].sum()) / gamma[0]))
    cov = bread @ meat @ bread
    return 0.5 * (cov + cov.T), float(np.median(factors)) if factors else 1.0
