"""The correlations the clock search maximises, and the precision of their optimum.

Steps 2–4 of the method (:mod:`jou_lib.pipeline.clock`) as pure functions: the exact per-lag
Pearson correlation of two masked grids (:func:`_lagged_pearson`, the coarse stage), the continuous
correlation of a reference spline with the odometry's samples (:class:`_Fine`, the fine stage), its
maximiser (:func:`_refine`), and the two precisions (:func:`_jackknife_sd`, :func:`_hac`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import fft as _sp_fft
from scipy import signal as _sig
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

__all__: list[str] = []  # package-private: the search's internals (jou_lib.pipeline.clock.align)


class _Correlations:
    """``scipy.signal.correlate(x, y, mode='full')`` of many x of one length with many y of another, each
    input transformed once: the same bits as scipy's, which transforms both inputs of every call.

    Written by hand because the coarse stage's six correlations per signal share their inputs (the two
    masks with every signal, each signal with its square's partner): scipy's FFT path (``fftconvolve``:
    ``irfftn(rfftn(x, L) · rfftn(y reversed, L), L)`` over the next fast length ``L``) is followed step for
    step, with its transforms kept. Where scipy would correlate directly (short inputs), each call is
    scipy's. Built on the two masks (``ma``, ``mb``), whose transforms and overlap count :meth:`masks`
    makes once. ``tests/test_clock_fine.py`` compares them."""

    def __init__(self, ma: NDArray[np.float64], mb: NDArray[np.float64]) -> None:
        self.n = len(ma) + len(mb) - 1
        self.fft = _sig.choose_conv_method(ma, mb[::-1], mode="full") == "fft"
        self.shape = [_sp_fft.next_fast_len(self.n, True)]
        self._ma, self._mb = ma, mb
        self._masks: tuple | None = None

    def first(self, x: NDArray[np.float64]):
        """``x`` ready as a first argument."""
        return _sp_fft.rfftn(x, self.shape, axes=[0]) if self.fft else x

    def second(self, y: NDArray[np.float64]):
        """``y`` ready as a second argument."""
        return _sp_fft.rfftn(y[::-1], self.shape, axes=[0]) if self.fft else y

    def correlate(self, fx, fy) -> NDArray[np.float64]:
        """The full correlation of the inputs of :meth:`first` and :meth:`second`."""
        if not self.fft:
            return _sig.correlate(fx, fy, mode="full")
        return _sp_fft.irfftn(fx * fy, self.shape, axes=[0])[: self.n].copy()

    def masks(self) -> tuple:
        """The masks ready as first and second arguments and their overlap count per lag (made once)."""
        if self._masks is None:
            fma, fmb = self.first(self._ma), self.second(self._mb)
            self._masks = (fma, fmb, np.rint(self.correlate(fma, fmb)))
        return self._masks


def _lagged_pearson(
    a: NDArray[np.float64], ma: NDArray[np.float64], b: NDArray[np.float64], mb: NDArray[np.float64],
    corr: _Correlations | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """Pearson correlation of ``a[n + k]`` with ``b[n]`` over the valid overlap, for every lag k.

    Returns (correlation, overlap count) per lag in :func:`scipy.signal.correlation_lags` order.
    Exact per-lag sums (not the usual normalisation by the whole records' norms), so the value at
    a lag with a short overlap is a true correlation. ``corr``: the correlations built on these masks,
    shared by the signals of one search (the masks' transforms and overlap count kept there).
    """
    # centre first: the FFT path then loses no digits in the variance terms
    a = (a - np.sum(a * ma) / max(ma.sum(), 1.0)) * ma
    b = (b - np.sum(b * mb) / max(mb.sum(), 1.0)) * mb
    c = _Correlations(ma, mb) if corr is None else corr
    fma, fmb, N = c.masks()
    fa, fb = c.first(a), c.second(b)
    Sa, Sb = c.correlate(fa, fmb), c.correlate(fma, fb)
    Saa, Sbb, Sab = c.correlate(c.first(a * a), fmb), c.correlate(fma, c.second(b * b)), c.correlate(fa, fb)
    with np.errstate(divide="ignore", invalid="ignore"):
        cov = Sab - Sa * Sb / N
        va = Saa - Sa * Sa / N
        vb = Sbb - Sb * Sb / N
        r = cov / np.sqrt(va * vb)
    r[~np.isfinite(r) | (N < 3) | (va <= 0) | (vb <= 0)] = np.nan
    return r, N


@dataclass(frozen=True)
class _Fine:
    """The fixed comparison points of the fine stage and the reference's splines.

    ``objective`` is the function of the offset that the fine stage maximises per signal:
    ``'pearson'``, Pearson's correlation of the odometry's signal with the reference's shifted by
    τ; or ``'compensated'``, the same with the reference's variance taken at whole-sample shifts
    only (interpolated linearly between them). A spline through a *noisy* signal, evaluated between
    its knots, averages neighbouring samples and so has less noise variance there; Pearson's r,
    divided by that smaller variance, then peaks up to half a sample away from the true offset
    (on a tracker with 0.5 mm jitter the error is ±h/2, always). The covariance in the numerator
    is unbiased (the reference's noise is independent of the odometry's signal), and the
    variance at whole-sample shifts carries the signal's own change with τ without the dip.
    """

    t_eval: NDArray[np.float64]  # odometry grid times (s, relative to the odometry's t0)
    a: dict[str, NDArray[np.float64]]  # odometry signals at t_eval
    splines: dict[str, CubicSpline]  # reference signals, time relative to the odometry's t0 + offset 0
    objective: str = "pearson"
    h: float = 0.0  # grid period (s)
    phase: float = 0.0  # τ at which the reference's knots meet the comparison points: phase + k h
    grid_index: NDArray[np.int64] | None = None  # each comparison point's index on its uniform grid of period h
    _var: dict = field(default_factory=dict, compare=False, repr=False)  # (signal, k) -> variance
    _pieces: dict = field(default_factory=dict, compare=False, repr=False)  # (signal, shift) -> _pieces_at
    _centred: dict = field(default_factory=dict, compare=False, repr=False)  # signal -> (a − ā, var a)
    _knot_values: dict = field(default_factory=dict, compare=False, repr=False)  # (signal, k) -> values at the knot
    _of: tuple | None = field(default=None, compare=False, repr=False)  # (whole comparison, kept points): a block's

    def values(self, name: str, tau: float) -> NDArray[np.float64]:
        """The reference's spline at ``t_eval − τ``: the values of ``splines[name](t_eval − tau)``, bit
        for bit (the same interval, the same offset within it, the same sums in the same order as
        scipy's piecewise-polynomial evaluation; ``tests/test_clock_fine.py`` compares them).

        Written by hand because it is what the search spends its time on: the comparison points lie on
        a grid of the knots' period, so at any τ every point sits the same number of knots away from
        its grid index, and the polynomial pieces it needs are the coefficients at ``grid_index +
        shift`` — a slice of them where the points are consecutive — instead of a search of every
        point's interval (about 9× faster). A point that rounding puts in the piece before or after
        (τ on a knot) is evaluated in that one; beyond the spline's ends scipy evaluates."""
        if self._of is not None:  # a jackknife block: the whole comparison's values at its points (the same bits)
            whole, keep = self._of
            return whole.values(name, tau)[keep]
        spline = self.splines[name]
        tq = self.t_eval - tau
        if self.grid_index is None or len(tq) == 0:
            return spline(tq)
        x = spline.x
        shift = int(np.searchsorted(x, tq[0], side="right")) - 1 - int(self.grid_index[0])
        got = self._piece(name, shift)
        if got is None:
            return spline(tq)
        x0, x1 = got[0], got[1]
        below, above = tq < x0, tq >= x1
        if not (below.any() or above.any()):
            return _power_sum(tq - x0, got)
        # τ on a knot: rounding puts some points in the piece before or after; each is evaluated in its own
        out = np.where(below | above, np.nan, _power_sum(tq - x0, got))
        for side, d in ((below, -1), (above, 1)):
            if side.any():
                nb = self._piece(name, shift + d)
                if nb is None or not (np.all(tq[side] >= nb[0][side]) and np.all(tq[side] < nb[1][side])):
                    return spline(tq)
                out = np.where(side, _power_sum(tq - nb[0], nb), out)
        return out

    def _piece(self, name: str, shift: int) -> tuple[NDArray[np.float64], ...] | None:
        key = (name, shift)
        if key not in self._pieces:
            self._pieces[key] = _pieces_at(self.splines[name], self.grid_index + shift)
        return self._pieces[key]

    def pearson(self, name: str, tau: float) -> float:
        b = self.values(name, tau)
        return float(np.corrcoef(self.a[name], b)[0, 1])

    def _knot_var(self, name: str, k: int) -> float:
        key = (name, k)
        if key not in self._var:
            self._var[key] = float(np.var(self._at_knot(name, k)))
        return self._var[key]

    def _at_knot(self, name: str, k: int) -> NDArray[np.float64]:
        """The values at the reference's knot ``k`` (``phase + k h``), kept by the whole comparison for its
        blocks: at a knot the points fall on both sides of it, the costly case of :meth:`values`."""
        if self._of is not None:
            whole, keep = self._of
            return whole._at_knot(name, k)[keep]
        key = (name, k)
        if key not in self._knot_values:
            self._knot_values[key] = self.values(name, self.phase + k * self.h)
        return self._knot_values[key]

    def compensated(self, name: str, tau: float) -> float:
        if name not in self._centred:
            a = self.a[name]
            self._centred[name] = (a - a.mean(), float(np.var(a)))
        a_c, va = self._centred[name]
        b = self.values(name, tau)
        x = (tau - self.phase) / self.h
        k = math.floor(x)
        f = x - k
        vb = (1.0 - f) * self._knot_var(name, k) + f * self._knot_var(name, k + 1)
        cov = float(np.mean(a_c * (b - b.mean())))
        return cov / math.sqrt(va * vb) if va > 0 and vb > 0 else math.nan

    def score(self, name: str, tau: float) -> float:
        """The objective maximised (``objective``)."""
        return self.compensated(name, tau) if self.objective == "compensated" else self.pearson(name, tau)

    def without(self, drop: NDArray[np.bool_]) -> _Fine:
        """The same comparison without the points where ``drop`` is True (a jackknife block). Its values
        are this comparison's at the points it keeps: a spline's value at a point does not depend on the
        other points, so they are the same bits, and the blocks share the pieces and the knots' values."""
        keep = ~drop
        whole, kept = self._of if self._of is not None else (self, np.arange(len(keep)))
        return _Fine(self.t_eval[keep], {k: v[keep] for k, v in self.a.items()}, self.splines, self.objective,
                     self.h, self.phase, None if self.grid_index is None else self.grid_index[keep],
                     _of=(whole, kept[keep]))  # fmt: skip


def _power_sum(s: NDArray[np.float64], piece: tuple[NDArray[np.float64], ...]) -> NDArray[np.float64]:
    """A cubic's value ``s`` after its piece's knot in scipy's order (``evaluate_poly1``):
    c3 + c2 s + c1 s² + c0 s³, the powers built by repeated products."""
    c0, c1, c2, c3 = piece[2:]
    out = c3 + c2 * s
    z = s * s
    out += c1 * z
    z *= s
    out += c0 * z
    return out


def _pieces_at(spline: CubicSpline, i: NDArray[np.int64]) -> tuple[NDArray[np.float64], ...] | None:
    """The knots either side of pieces ``i`` and their four coefficients (views where ``i`` is a run of
    consecutive pieces), or None where a piece lies outside the spline."""
    if i[0] < 0 or i[-1] > len(spline.x) - 2:
        return None
    c = spline.c
    if i[-1] - i[0] == len(i) - 1:  # consecutive: slices, no copy
        sl, sl1 = slice(int(i[0]), int(i[-1]) + 1), slice(int(i[0]) + 1, int(i[-1]) + 2)
        return spline.x[sl], spline.x[sl1], c[0, sl], c[1, sl], c[2, sl], c[3, sl]
    return spline.x[i], spline.x[i + 1], c[0, i], c[1, i], c[2, i], c[3, i]


def _jackknife_sd(estimates: NDArray[np.float64]) -> float:
    """Delete-one jackknife standard error of an estimate from its K leave-one-block-out values."""
    K = len(estimates)
    return math.sqrt((K - 1) / K * float(np.sum((estimates - estimates.mean()) ** 2)))


def _hac(fine: _Fine, name: str, tau: float, bandwidth: int) -> tuple[float, float]:
    """1σ of one signal's offset by a HAC sandwich, and the information-weighted time (s).

    τ̂ maximises the objective ``f(τ)`` (:class:`_Fine`), ``f ∝ Σ ã b(t − τ)`` (ã the centred
    odometry signal) up to a smooth normalisation, so ``τ̂ − τ ≈ −f'(τ)/f''`` and
    ``Var τ̂ = Var f'(τ̂) / f''²``. The curvature ``f''`` is taken from the objective itself (a
    central second difference over one sample: the reference's noise enters it linearly, so it does
    not inflate it, as the squared slope of a noisy spline would); ``Var f'`` is the Newey–West
    estimate (Bartlett weights over ``bandwidth`` lags, since smoothing correlates neighbouring
    samples) of the sum of ``ε_i b'(t_i − τ)``, ``ε`` the residuals of ``ã`` on ``β b̃`` (its random
    part: ``β Σ b̃ b'`` is a boundary term). Written by hand: statsmodels would be a new
    dependency for two sums. Unlike the jackknife it needs only one place where the signals change
    (a start, a stop). The time is the mean of the comparison times weighted by the squared slope
    of the odometry's signal: where along the record the offset is determined.
    """
    t = fine.t_eval
    a = fine.a[name]
    at = a - a.mean()
    va = float(np.var(a))
    spline = fine.splines[name]
    b = fine.values(name, tau)
    vb = float(np.var(b))
    d = fine.h if fine.h > 0 else float(np.median(np.diff(t)))
    curv = (fine.score(name, tau + d) - 2.0 * fine.score(name, tau) + fine.score(name, tau - d)) / d**2
    if not (curv < 0 and va > 0 and vb > 0 and math.isfinite(curv)):
        return math.inf, math.nan
    # f'(τ) = −Σ ã_i b'_i / (n σ_a σ_b); with ã = β b̃ + ε its random part is Σ ε_i b'_i (the part
    # β Σ b̃ b' is a boundary term), so the residuals, not ã, carry its variance
    bt = b - b.mean()
    eps = at - (float(at @ bt) / float(bt @ bt)) * bt
    u = eps * spline(t - tau, 1) / (len(t) * math.sqrt(va * vb))
    u = u - u.mean()
    V = float(u @ u)
    for lag in range(1, min(bandwidth, len(u) - 1) + 1):
        V += 2.0 * (1.0 - lag / (bandwidth + 1)) * float(u[lag:] @ u[:-lag])
    wgt = np.gradient(a) ** 2
    t_info = float(wgt @ t / wgt.sum()) if wgt.sum() > 0 else float(np.mean(t))
    return math.sqrt(max(V, 0.0)) / -curv, t_info


def _refine(fine: _Fine, names: list[str], weights: dict[str, float], lo: float, hi: float, xatol: float) -> float:
    wsum = sum(weights[k] for k in names)

    def cost(tau: float) -> float:
        return -sum(weights[k] * fine.score(k, tau) for k in names) / wsum

    res = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": xatol})
    return float(res.x)


def _acf(x: NDArray[np.float64], J: int) -> NDArray[np.float64]:
    """Sample autocorrelation of ``x`` at lags 0 … J (FFT)."""
    n = len(x)
    x = x - x.mean()
    c = _sig.correlate(x, x, mode="full", method="fft")[n - 1 : n + J]
    return c / c[0] if c[0] > 0 else np.r_[1.0, np.zeros(J)]


def _acfs(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Both series' autocorrelations at lags 0 … n/5 (None below 8 samples): what :func:`_effective_n`
    and :func:`_lag_roughness` of one pair share."""
    n = len(a)
    return None if n < 8 else (_acf(a, n // 5), _acf(b, n // 5))


def _effective_n(a: NDArray[np.float64], b: NDArray[np.float64], acfs: tuple | None = None) -> float:
    """The effective number of independent pairs of two autocorrelated series, for their correlation.

    Bartlett's large-sample variance of the correlation of two *independent* series,
    ``Var r ≈ (1/n) Σ_j ρ_a(j) ρ_b(j)`` over all lags j, in the form of Pyper & Peterman (1998,
    Can. J. Fish. Aquat. Sci. 55, eq. 1): ``1/n_eff = 1/n + (2/n) Σ_{j=1}^{n/5} ((n − j)/n) ρ_a(j) ρ_b(j)``,
    ρ the sample autocorrelations (lags up to n/5: further ones are mostly noise). Smoothing and slow
    motion make neighbouring samples alike, so ``n_eff`` is far below ``n``: a speed profile with three
    stops has a few tens of independent samples, not thousands. Clipped to ``[1, n]``. ``acfs``: the
    pair's :func:`_acfs`, when already made.
    """
    n = len(a)
    if n < 8:
        return float(max(n, 1))
    J = n // 5
    j = np.arange(1, J + 1)
    ra, rb = _acfs(a, b) if acfs is None else acfs
    s = float(np.sum((n - j) / n * ra[1:] * rb[1:]))
    inv = 1.0 / n + 2.0 / n * s
    return float(min(max(1.0 / inv, 1.0), n)) if inv > 0 else float(n)


def _lag_roughness(a: NDArray[np.float64], b: NDArray[np.float64], acfs: tuple | None = None) -> float:
    """How fast the correlation of two *independent* series changes with the lag: ``√λ₂`` per sample.

    Under the null, Bartlett's covariance of the correlations at lags ℓ and ℓ + d is proportional to
    ``C(d) = Σ_j ρ_a(j) ρ_b(j + d)``; the second spectral moment of that process is
    ``λ₂ = −C''(0)/C(0) = 2 (C(0) − C(1)) / C(0)`` (one-sample differences, C symmetric), which
    sets the rate at which the correlation, searched over lags, crosses a high level (Rice's
    formula): :func:`~jou_lib.pipeline.clock.align._significance` uses it for the search's
    multiplicity (Davies 1987, Biometrika 74, 33–43). ``acfs``: the pair's :func:`_acfs`, when already made.
    """
    n = len(a)
    if n < 8:
        return 1.0
    ra, rb = _acfs(a, b) if acfs is None else acfs
    full_a = np.r_[ra[:0:-1], ra]  # lags −J … J
    full_b = np.r_[rb[:0:-1], rb]
    c0 = float(full_a @ full_b)
    c1 = float(full_a[1:] @ full_b[:-1])
    if not c0 > 0:
        return 1.0
    return math.sqrt(max(2.0 * (c0 - c1) / c0, 0.0))
