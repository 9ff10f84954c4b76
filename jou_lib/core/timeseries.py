"""The standard error of the mean of an autocorrelated series (e.g. a gyro at standstill).

Consecutive samples of a prefiltered IMU are correlated, so ``s/√n`` understates the uncertainty
of their mean. With the normalised autocorrelation ρ_k, the variance of the mean of n samples
is ``σ² τ / n`` for large n, τ = 1 + 2 Σ_{k≥1} ρ_k the integrated autocorrelation time (n/τ the
effective sample size). τ is estimated with Geyer's (1992) initial monotone sequence: the sums
Γ_m = ρ_{2m} + ρ_{2m+1} of adjacent lags are positive and decreasing for a reversible process;
the sum is cut at the first Γ_m ≤ 0 and each Γ_m is capped by the one before (C. J. Geyer 1992,
"Practical Markov chain Monte Carlo", *Statistical Science* 7(4), 473–483, §3.3; the estimator of
Stan's and ArviZ's effective sample size).

A series may consist of several *segments* (e.g. separate standstills): the autocovariances are
pooled over the pairs of samples within one segment, about the mean of all samples.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["MeanSE", "contiguous_segments", "autocorrelation", "integrated_autocorrelation_time", "mean_standard_error"]


class MeanSE(NamedTuple):
    """The mean of a series and its standard errors (:func:`mean_standard_error`)."""

    mean: float
    se: float  # the standard error with the autocorrelation accounted for, s·√(τ/n)
    se_white: float  # s/√n, as if the samples were independent
    n: int  # samples
    tau: float  # integrated autocorrelation time (samples)
    n_eff: float  # n/τ
    segments: int


def contiguous_segments(mask: ArrayLike) -> NDArray[np.int64]:
    """Segment label (0, 1, …) of each True entry of a boolean mask: runs of consecutive Trues.

    Example: ``[T, T, F, T] → [0, 0, 1]``.
    """
    m = np.asarray(mask, dtype=bool)
    idx = np.flatnonzero(m)
    if len(idx) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([[0], np.cumsum(np.diff(idx) > 1)]).astype(np.int64)


def _segments(n: int, segments: ArrayLike | None) -> list[slice]:
    if segments is None:
        return [slice(0, n)]
    lab = np.asarray(segments)
    if lab.shape != (n,):
        raise ValueError(f"segments must have one label per sample ({n}), got shape {lab.shape}")
    cut = np.flatnonzero(lab[1:] != lab[:-1]) + 1
    edges = np.concatenate([[0], cut, [n]])
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def autocorrelation(x: ArrayLike, segments: ArrayLike | None = None, max_lag: int | None = None) -> NDArray[np.float64]:
    """Normalised autocorrelation ρ_0 … ρ_K of a series, pooled over its segments.

    ``γ_k = (1/n) Σ (x_t − x̄)(x_{t+k} − x̄)`` over the pairs t, t + k within one segment (the
    biased estimator, which keeps the sequence positive definite); ``ρ_k = γ_k / γ_0``.
    ``segments``: a label per sample, equal within a segment (consecutive runs); ``max_lag``:
    default the longest segment's length − 1.
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    segs = _segments(n, segments)
    longest = max(s.stop - s.start for s in segs)
    K = longest - 1 if max_lag is None else min(int(max_lag), longest - 1)
    d = x - x.mean()
    gamma = np.zeros(K + 1)
    for s in segs:
        y = d[s]
        m = len(y)
        if m == 0:
            continue
        # all lags of one segment at once through the FFT (zero-padded: no wrap-around)
        f = np.fft.rfft(y, 2 * m)
        ac = np.fft.irfft(f * np.conj(f), 2 * m)[: min(m, K + 1)]
        gamma[: len(ac)] += ac
    gamma /= n
    if gamma[0] <= 0:
        raise ValueError("the series is constant: no autocorrelation")
    return gamma / gamma[0]


def integrated_autocorrelation_time(x: ArrayLike, segments: ArrayLike | None = None) -> float:
    """τ = 1 + 2 Σ ρ_k by Geyer's initial monotone sequence (module docstring); samples.

    Independent samples give τ ≈ 1; an AR(1) process with coefficient φ has τ = (1 + φ)/(1 − φ).
    """
    rho = autocorrelation(x, segments)
    if len(rho) % 2:
        rho = np.append(rho, 0.0)
    pairs = rho[0::2] + rho[1::2]  # Γ_m = ρ_2m + ρ_2m+1
    total, prev = 0.0, np.inf
    for g in pairs:
        if g <= 0:
            break
        prev = min(prev, g)  # the monotone cap
        total += prev
    return float(max(2.0 * total - 1.0, 1.0 / len(np.asarray(x))))


def mean_standard_error(x: ArrayLike, segments: ArrayLike | None = None) -> MeanSE:
    """The mean of a (possibly autocorrelated, segmented) series and its standard error.

    ``se = s √(τ/n)`` with s the sample standard deviation (ddof 1) and τ from
    :func:`integrated_autocorrelation_time`; ``se_white = s/√n``.

    Example
    -------
    >>> r = mean_standard_error(np.random.default_rng(0).standard_normal(10000))
    >>> round(r.tau, 1), round(r.se * 100, 1)
    (1.0, 1.0)
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n < 3:
        raise ValueError(f"need at least 3 samples, got {n}")
    s = float(np.std(x, ddof=1))
    tau = integrated_autocorrelation_time(x, segments)
    nseg = len(_segments(n, segments))
    return MeanSE(float(x.mean()), s * float(np.sqrt(tau / n)), s / float(np.sqrt(n)), n, tau, n / tau, nseg)
