"""The clock search: the offset between two recordings' signals on grids of one period.

:func:`align_signals` runs the method of :mod:`jou_lib.pipeline.clock` in named steps, each a
function here: which signals show motion (:func:`_moving_signals`), the coarse whole-sample search
(:func:`_coarse`), the fine stage's comparison points (:func:`_comparison`), each signal's own
offset (:func:`_own_offsets`), their precision (:func:`_precision`) and inverse-variance mean
(:func:`_combine`), the agreement at the result (:func:`_agreement`) and the acceptance checks
(:func:`_significance`, :func:`_accept`). :func:`estimate_clock_offset` is the same for two pose tracks.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal as _sig
from scipy.interpolate import CubicSpline
from scipy.special import ndtri, stdtrit

from ...errors import JouError
from .correlation import _acfs, _Correlations, _effective_n, _Fine, _hac, _jackknife_sd, _lag_roughness, _lagged_pearson, _refine
from .search import (
    DEFAULT_WEIGHTS,
    FINE_HALF_WIDTH,
    JACKKNIFE_BLOCKS,
    MIN_MOTION,
    ClockAlignment,
    ClockSearch,
    SignalAgreement,
)
from .signals import _NS, GridSignals, _check_times, _median_period_s, _spread, _window, pose_signals

__all__ = ["SIGNAL_ALPHA", "align_signals", "estimate_clock_offset"]

#: One-sided level at which each signal used must correlate positively at the accepted offset (its
#: Fisher z at least 1.64 over its effective samples): a signal that moves in both recordings but does
#: not correlate there says they do not show one rigid motion (a heading of the robot, positions of
#: something else). A single test at a given lag: the search's multiplicity is in the peak's test.
SIGNAL_ALPHA = 0.05


@dataclass(frozen=True)
class _Coarse:
    """The coarse stage's result: the best whole-sample lag and the runner-up (s beyond the prior)."""

    tau0: float
    runner_tau: float | None
    runner_c: float | None
    lags: int  # whole-sample lags searched (allowed)


@dataclass(frozen=True)
class _Bracket:
    """The fine stage's search interval ``[lo, hi]`` (s beyond the prior) and its tolerance."""

    lo: float
    hi: float
    xatol: float

    def at_edge(self, t: float | NDArray[np.float64]) -> bool:
        """An optimum on the bracket's edge is no optimum (the signal's peak lies elsewhere)."""
        return bool(np.any((np.asarray(t) - self.lo < 2 * self.xatol) | (self.hi - np.asarray(t) < 2 * self.xatol)))


@dataclass(frozen=True)
class _Offsets:
    """Each signal's own offset (s), its HAC (1σ, information time) and the chosen precision per signal."""

    own: dict[str, float]
    hac: dict[str, tuple[float, float]]
    prec: dict[str, float]
    loo: dict[str, NDArray[np.float64]]  # the block-deleted offsets (jackknife only)
    method: str


def _check_search(ref: GridSignals, odo: GridSignals, search: ClockSearch) -> float:
    """The common grid period ``h`` (s); a ValueError for grids of two periods or an unknown choice."""
    h = ref.period_s
    if not math.isclose(h, odo.period_s, rel_tol=1e-9):
        raise ValueError(f"the two grids must share one period, got {ref.period_s} and {odo.period_s}")
    if search.precision not in ("jackknife", "hac"):
        raise ValueError(f"precision must be 'jackknife' or 'hac', got {search.precision!r}")
    if search.objective not in ("pearson", "compensated"):
        raise ValueError(f"objective must be 'pearson' or 'compensated', got {search.objective!r}")
    return h


def _moving_signals(ref: GridSignals, odo: GridSignals, search: ClockSearch, where: str) -> dict[str, float]:
    """The shared signals that show motion in both recordings, with their weights (in ``odo``'s order)."""
    weights, min_motion, min_snr = search.weights, search.min_motion, search.min_snr
    wts = dict(DEFAULT_WEIGHTS if weights is None else weights)
    motion = dict((MIN_MOTION if min_snr is None else {}) if min_motion is None else min_motion)
    shared = [k for k in odo.values if k in ref.values and wts.get(k, 1.0) > 0]
    if not shared:
        raise JouError(where, "the reference and the odometry share no motion signal")
    names: list[str] = []
    still: list[str] = []
    for k in shared:
        thr = motion.get(k, 0.0)
        sr, so = _spread(ref, k), _spread(odo, k)
        if min_snr is not None:  # relative: the run's own motion against its own noise
            nr, no = (float(g.noise.get(k, 0.0)) for g in (ref, odo))
            nr, no = (0.0 if not math.isfinite(v) else v for v in (nr, no))
            ok = sr >= max(thr, min_snr * nr) and so >= max(thr, min_snr * no) and sr > 0 and so > 0
            if not ok:
                still.append(f"{k} spread {sr:.3g} / noise {nr:.2g} (reference), {so:.3g} / {no:.2g} (odometry), "
                             f"below {min_snr:g} x the noise")  # fmt: skip
        else:
            ok = sr >= thr and so >= thr and sr > 0 and so > 0
            if not ok:
                still.append(f"{k} spread {sr:.3g} (reference) / {so:.3g} (odometry) < {thr:g}")
        if ok:
            names.append(k)
    if not names:
        raise JouError(where, f"no motion to align the clocks on: {'; '.join(still)}; give the clock offset in seconds")
    return {k: float(wts.get(k, 1.0)) for k in names}


def _coarse(
    ref: GridSignals, odo: GridSignals, wts: dict[str, float], search: ClockSearch, initial_offset_ns: int, where: str
) -> _Coarse:
    """Step 2: the best whole-sample lag of the weighted mean correlation on the shared grid, and the runner-up."""
    h, names, wsum = ref.period_s, list(wts), sum(wts.values())
    max_offset_s, min_overlap_s = search.max_offset_s, search.min_overlap_s
    # odometry sample i is at odo.t0 + i h; reference sample j at ref.t0 + j h (its clock), i.e. at
    # ref.t0 + initial + j h on the odometry's clock. Lag k pairs j with i = j + k, so the offset
    # is   tau = (odo.t0 - ref.t0 - initial) + k h   beyond the prior.
    base_s = (odo.t0_ns - ref.t0_ns - initial_offset_ns) * 1e-9
    ma = odo.valid.astype(float)
    mb = ref.valid.astype(float)
    lags = _sig.correlation_lags(odo.n, ref.n, mode="full")
    tau_lag = base_s + lags * h
    combined = np.zeros(len(lags))
    count = None
    corr = _Correlations(ma, mb)  # the masks' transforms and overlap count, shared by the signals
    for k in names:
        r, N = _lagged_pearson(np.where(odo.valid, odo.values[k], 0.0), ma, np.where(ref.valid, ref.values[k], 0.0), mb,
                               corr)  # fmt: skip
        combined += wts[k] * r
        count = N
    combined /= wsum
    assert count is not None
    overlap = count * h
    allowed = (np.abs(tau_lag) <= max_offset_s + 1e-9) & (overlap >= min_overlap_s) & np.isfinite(combined)
    if not np.any(allowed):
        best_overlap = float(np.max(np.where(np.abs(tau_lag) <= max_offset_s + 1e-9, overlap, 0.0), initial=0.0))
        raise JouError(
            where,
            f"the reference and the odometry overlap at most {best_overlap:.1f} s for clock offsets within "
            f"±{max_offset_s:g} s of {initial_offset_ns * 1e-9:+.3f} s; at least {min_overlap_s:g} s are needed",
        )
    c_allowed = np.where(allowed, combined, -np.inf)
    i0 = int(np.argmax(c_allowed))
    idx = np.flatnonzero(allowed)
    edge = i0 in (idx[0], idx[-1]) or not (allowed[max(i0 - 1, 0)] and allowed[min(i0 + 1, len(lags) - 1)])
    if edge and len(idx) > 2:
        raise JouError(
            where,
            f"the best agreement (correlation {combined[i0]:.3f}) lies at the edge of the search range, "
            f"offset {tau_lag[i0]:+.3f} s from the prior {initial_offset_ns * 1e-9:+.3f} s: the offset may lie outside "
            f"±{max_offset_s:g} s (or the overlap limit of {min_overlap_s:g} s cuts it off); widen the search "
            f"(reference.clock_search)",
        )
    tau0 = float(tau_lag[i0])

    # runner-up: the best other local maximum further than the smoothing window away
    runner_tau = runner_c = None
    peaks, _ = _sig.find_peaks(np.where(allowed, combined, -1.0))
    far = [p for p in peaks if abs(tau_lag[p] - tau0) > max(search.smooth_s, 2 * h)]
    if far:
        p = max(far, key=lambda q: combined[q])
        runner_tau, runner_c = float(tau_lag[p]), float(combined[p])
    return _Coarse(tau0, runner_tau, runner_c, int(np.count_nonzero(allowed)))


def _comparison(
    ref: GridSignals, odo: GridSignals, names: list[str], tau0: float, search: ClockSearch, initial_offset_ns: int,
    where: str,
) -> tuple[_Fine, _Bracket, float]:  # fmt: skip
    """Step 3's fixed comparison points within :data:`FINE_HALF_WIDTH` samples of the coarse peak:
    the fine stage, its bracket, and the seconds of overlap it compares."""
    h = ref.period_s
    # reference splines on the odometry's time axis (s relative to odo.t0), before the shift tau
    t_ref = (ref.t0_ns + initial_offset_ns - odo.t0_ns) * 1e-9 + np.arange(ref.n) * h
    t_odo = np.arange(odo.n) * h
    lo, hi = tau0 - FINE_HALF_WIDTH * h, tau0 + FINE_HALF_WIDTH * h
    # comparison points: odometry valid, and every reference sample that the spline uses for
    # t - tau, tau in [lo, hi] (one sample of margin each side), valid
    bad = np.concatenate([[0], np.cumsum(~ref.valid)])  # bad[j] = invalid samples among 0 .. j-1
    j_lo = np.floor((t_odo - hi - t_ref[0]) / h).astype(np.int64) - 1
    j_hi = np.ceil((t_odo - lo - t_ref[0]) / h).astype(np.int64) + 1
    inside = (j_lo >= 0) & (j_hi < ref.n)
    okr = np.zeros(odo.n, dtype=bool)
    okr[inside] = (bad[j_hi[inside] + 1] - bad[j_lo[inside]]) == 0
    sel = odo.valid & inside & okr
    min_overlap_s = search.min_overlap_s
    if sel.sum() * h < min_overlap_s:
        raise JouError(where, f"only {sel.sum() * h:.1f} s of valid overlapping data at the best offset; at least {min_overlap_s:g} s are needed")
    fine = _Fine(
        t_eval=t_odo[sel],
        a={k: odo.values[k][sel] for k in names},
        splines={k: CubicSpline(t_ref, np.where(ref.valid, ref.values[k], 0.0)) for k in names},
        objective=search.objective, h=h, phase=float(t_odo[0] - t_ref[0]) % h, grid_index=np.flatnonzero(sel),
    )
    return fine, _Bracket(lo, hi, 1e-4 * h), float(sel.sum() * h)


def _own_offsets(
    fine: _Fine, wts: dict[str, float], br: _Bracket, smooth_s: float
) -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """Step 3: each signal's own offset (s beyond the prior) and its HAC (1σ, information time)."""
    h = fine.h
    own: dict[str, float] = {}
    hac: dict[str, tuple[float, float]] = {}
    floor = 1e-6 * h  # a noise-free record gives identical block estimates
    bandwidth = 2 * _window(smooth_s, h)  # the residuals are correlated over the smoothing window
    for k in wts:
        own[k] = _refine(fine, [k], wts, br.lo, br.hi, br.xatol)
        # an optimum on the bracket's edge is no optimum: that signal's peak is elsewhere (it
        # disagrees with the others by more than FINE_HALF_WIDTH samples) and it is left out
        sd_hac, t_info = _hac(fine, k, own[k], bandwidth)
        hac[k] = (math.inf if br.at_edge(own[k]) else max(sd_hac, floor), t_info)
    return own, hac


def _precision(fine: _Fine, wts: dict[str, float], br: _Bracket, smooth_s: float, precision: str) -> _Offsets:
    """Step 4: each signal's own offset and its precision, by a delete-a-block jackknife over
    :data:`JACKKNIFE_BLOCKS` consecutive blocks of the compared points (it sees coloured noise and
    slowly varying mismatch, which a white-noise curvature formula does not), or the HAC sandwich."""
    own, hac = _own_offsets(fine, wts, br, smooth_s)
    K = JACKKNIFE_BLOCKS
    loo: dict[str, NDArray[np.float64]] = {}
    prec: dict[str, float] = {}
    floor = 1e-6 * fine.h  # a noise-free record gives identical block estimates
    method = precision
    if precision == "jackknife":
        block = np.minimum((np.arange(len(fine.t_eval)) * K) // len(fine.t_eval), K - 1)
        subsets = [fine.without(block == i) for i in range(K)]
        for k in wts:
            loo[k] = np.array([_refine(f, [k], wts, br.lo, br.hi, br.xatol) for f in subsets])
            prec[k] = math.inf if br.at_edge(own[k]) or br.at_edge(loo[k]) else max(_jackknife_sd(loo[k]), floor)
        if not any(math.isfinite(v) for v in prec.values()):
            method = "hac"  # no block-deleted estimate for any signal: the sandwich instead
    if method == "hac":
        prec = {k: hac[k][0] for k in wts}
    return _Offsets(own, hac, prec, loo, method)


def _combine(fine: _Fine, wts: dict[str, float], br: _Bracket, est: _Offsets, student: bool = False) -> tuple[float, float, float]:
    """The signals' inverse-variance mean offset, its 1σ and its information time (s), so that a signal
    that agrees badly (the speed of a body off the rotation centre on turns, a yaw rate that is mostly
    noise on a straight run) pulls it little; without any finite precision, the weighted optimum.
    ``student``: a jackknife 1σ widened by ``t(0.975, K − 1) / z(0.975)`` (:attr:`ClockSearch.jackknife_t`)."""
    names, own, loo, prec, hac = list(wts), est.own, est.loo, est.prec, est.hac
    floor = 1e-6 * fine.h  # a noise-free record gives identical block estimates
    inv = {k: 1.0 / prec[k] ** 2 for k in names if math.isfinite(prec[k]) and prec[k] > 0}
    if not inv:  # no signal has an interior optimum: the weighted one, to report how well they agree
        tau = _refine(fine, names, wts, br.lo, br.hi, br.xatol)
        precision_s = t_info_s = math.inf
    else:
        tau = sum(own[k] * v for k, v in inv.items()) / sum(inv.values())
        if est.method == "jackknife":
            combined_loo = sum(loo[k] * v for k, v in inv.items()) / sum(inv.values())
            precision_s = max(_jackknife_sd(combined_loo), floor)
            if student:
                precision_s *= float(stdtrit(len(combined_loo) - 1, 0.975) / ndtri(0.975))
        else:  # independent noise in the signals: the inverse-variance mean's 1σ
            precision_s = max(1.0 / math.sqrt(sum(inv.values())), floor)
        t_info_s = sum(hac[k][1] * v for k, v in inv.items()) / sum(inv.values())
    return tau, precision_s, t_info_s


def _scale(b: NDArray[np.float64], a: NDArray[np.float64]) -> float:
    """Least-squares slope of ``a`` on ``b``; nan when ``b`` does not vary, or varies by rounding
    only (a robot turning on the spot at a steady rate): there the slope is not determined, and
    :func:`numpy.polyfit` would warn that it is poorly conditioned."""
    if not np.std(b) > 0:
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error", np.exceptions.RankWarning)
        try:
            return float(np.polyfit(b, a, 1)[0])
        except np.exceptions.RankWarning:
            return math.nan


def _agreement(
    fine: _Fine, wts: dict[str, float], tau: float, est: _Offsets, initial_offset_ns: int
) -> tuple[SignalAgreement, ...]:
    """How each signal agrees at the offset ``tau`` (s beyond the prior): correlation, own offset, scale."""
    scale = {}
    for k in wts:
        b = fine.values(k, tau)
        scale[k] = _scale(b, fine.a[k])
    return tuple(
        SignalAgreement(
            name=k, weight=wts[k], correlation=fine.pearson(k, tau),
            offset_ns=int(initial_offset_ns + round(est.own[k] * _NS)), precision_s=est.prec[k], scale=scale[k],
        )  # fmt: skip
        for k in wts
    )


@dataclass(frozen=True)
class _Peak:
    """The significance of the chosen peak against chance (:func:`_significance`).

    ``z``, ``n_eff`` and ``roughness`` per signal: Fisher's ``atanh r · √(n_eff − 3)``, Bartlett's
    effective number of pairs (:func:`~jou_lib.pipeline.clock.correlation._effective_n`) and how fast
    the null correlation changes with the lag
    (:func:`~jou_lib.pipeline.clock.correlation._lag_roughness`); ``best`` the most significant
    signal; ``p`` the probability that chance gives a peak as significant anywhere in the search
    (:func:`_chance`); ``z_needed`` what ``best`` would need for ``p = alpha``.
    """

    z: dict[str, float]
    n_eff: dict[str, float]
    roughness: dict[str, float]
    best: str
    p: float
    lags: int
    alpha: float
    z_needed: float

    def r_needed(self, name: str) -> float:
        """The correlation ``name`` would need over its effective samples for ``p = alpha``."""
        m = self.n_eff[name] - 3.0
        return math.tanh(self.z_needed / math.sqrt(m)) if m > 0 else math.nan


def _chance(z: float, lags: int, roughness: float, signals: int) -> float:
    """Davies' (1987) bound on the probability that a unit-variance Gaussian process searched over
    ``lags`` samples exceeds ``z`` somewhere, ``Φ(−z) + lags · √λ₂ · exp(−z²/2) / (2π)`` (Rice's count
    of upcrossings), times the number of signals tried (the union bound over them); at most 1."""
    one = 0.5 * math.erfc(z / math.sqrt(2.0)) + max(lags - 1, 0) * roughness * math.exp(-0.5 * z * z) / (2.0 * math.pi)
    return min(1.0, signals * one)


def _significance(fine: _Fine, per: tuple[SignalAgreement, ...], tau: float, lags: int, alpha: float) -> _Peak:
    """Is the peak chance? Each signal's correlation at ``tau`` against the null of two unrelated
    autocorrelated series: Fisher's z with Bartlett's effective sample size ``n_eff`` (one-sided: the
    same motion correlates positively). The search took the best of ``lags`` lags and ``len(per)``
    signals: the probability of a peak as significant anywhere in it is Davies' bound (:func:`_chance`),
    with the rate at which the null correlation changes with the lag estimated from both signals'
    autocorrelations."""
    z: dict[str, float] = {}
    n_eff: dict[str, float] = {}
    rough: dict[str, float] = {}
    for s in per:
        b = fine.values(s.name, tau)
        acfs = _acfs(fine.a[s.name], b)
        n_eff[s.name] = _effective_n(fine.a[s.name], b, acfs)
        rough[s.name] = _lag_roughness(fine.a[s.name], b, acfs)
        r = min(max(s.correlation, -0.999999), 0.999999) if math.isfinite(s.correlation) else 0.0
        z[s.name] = math.atanh(r) * math.sqrt(max(n_eff[s.name] - 3.0, 0.0))
    S, L = len(per), max(lags, 1)
    p_of = {k: _chance(z[k], L, rough[k], S) for k in z}
    best = min(p_of, key=lambda k: (p_of[k], -z[k]))
    lo, hi = 0.0, 40.0  # the z for p = alpha: _chance decreases in z
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _chance(mid, L, rough[best], S) > alpha else (lo, mid)
    return _Peak(z, n_eff, rough, best, p_of[best], L, alpha, hi)


def _peak_r(per: tuple[SignalAgreement, ...], name: str) -> float:
    """The correlation of the signal ``name`` at the offset."""
    return next(s.correlation for s in per if s.name == name)


def _accept(
    per: tuple[SignalAgreement, ...], wts: dict[str, float], tau: float, precision_s: float, peak: _Peak,
    where: str,
) -> float:  # fmt: skip
    """The combined correlation, if its peak is not chance (:func:`_significance`), no signal that moves in
    both recordings contradicts it (at the true offset of one rigid motion every such signal correlates
    positively, a noisy one weakly: each must, at the one-sided level :data:`SIGNAL_ALPHA` at that
    offset), and the offset has a finite precision; else a JouError saying the significance and
    precision reached, and what was needed."""
    corr = sum(s.weight * s.correlation for s in per) / sum(wts.values())
    reached = f"±{precision_s * 1e3:.1f} ms" if math.isfinite(precision_s) else "none"
    if not peak.p <= peak.alpha:
        detail = ", ".join(f"{s.name} {s.correlation:.3f} over {peak.n_eff[s.name]:.0f} effective samples" for s in per)
        k = peak.best
        need = peak.r_needed(k)
        needs = (f"{k} would need a correlation of {need:.3f} over its {peak.n_eff[k]:.0f} effective samples, or a "
                 "longer run with more motion" if math.isfinite(need) else
                 f"{k} has too few effective samples ({peak.n_eff[k]:.1f}): a longer run with more motion")  # fmt: skip
        raise JouError(
            where,
            f"the reference's motion does not agree with the odometry's: the best peak, correlation {corr:.3f} "
            f"({detail}) at offset {tau:+.3f} s, may be chance: z = {peak.z[k]:.1f} for {k}, a false alignment "
            f"as good has a probability up to {peak.p:.2g} over the {peak.lags} lags and {len(per)} signal(s) searched "
            "(Davies' bound), "
            f"at most {peak.alpha:g} is accepted (z {peak.z_needed:.1f}): {needs}; precision reached {reached}; "
            "give the clock offset in seconds",
        )
    z_signal = float(-ndtri(SIGNAL_ALPHA))
    against = [s for s in per if not peak.z[s.name] >= z_signal]
    if against:  # a signal that moves in both recordings correlates positively at the true offset
        k = peak.best
        raise JouError(
            where,
            f"the reference's motion does not agree with the odometry's: at offset {tau:+.3f} s, where {k} agrees "
            f"(correlation {_peak_r(per, k):.3f}, z = {peak.z[k]:.1f}), "
            + ", ".join(f"{s.name} moves in both but does not correlate ({s.correlation:.3f}, z = {peak.z[s.name]:.1f} "
                        f"< {z_signal:.2f})" for s in against)
            + ": the two do not show one rigid motion (another body, positions from another source); precision "
            f"reached {reached}; give the clock offset in seconds",
        )
    if not math.isfinite(precision_s):  # an estimate is never returned without a precision
        raise JouError(
            where,
            f"the offset has no finite precision: no signal's correlation (best {corr:.3f}) has a clear maximum "
            f"near the best lag ({', '.join(wts)}); the motions cannot be told apart in time: give the clock "
            "offset in seconds",
        )
    return corr


def align_signals(
    ref: GridSignals,
    odo: GridSignals,
    search: ClockSearch | None = None,
    *,
    initial_offset_ns: int = 0,
    where: str = "reference",
) -> ClockAlignment:
    """The clock offset between two recordings' signals on grids of one period (method: :mod:`jou_lib.pipeline.clock`).

    Parameters
    ----------
    ref, odo : GridSignals
        The reference's and the odometry's signals, same ``period_s``; the signals they share (and
        that have a weight) are compared. ``ref``'s grid is on the reference's own clock.
    search : ClockSearch, optional
        The search's choices: weights, half-width, least overlap and correlation, motion tests,
        precision and objective (default ``ClockSearch()``, whose defaults are the setup's).
    initial_offset_ns : int
        Prior offset: the search covers ``initial_offset_ns ± search.max_offset_s``. Use it when the
        two clocks have different epochs (an FPGA clock against Unix time).
    where : str
        Names the reference in errors and in the summary.

    Returns
    -------
    ClockAlignment

    Raises
    ------
    JouError
        One line naming ``where``: no shared signal shows motion in both recordings; no lag within
        the search range overlaps ``min_overlap_s``; the best agreement lies at the edge of the
        search range (the true offset may lie outside it); the peak may be chance (a false alignment
        as significant is more probable than ``max_false_alignment``: :func:`_significance`); a signal
        that moves in both recordings does not correlate at the peak (:data:`SIGNAL_ALPHA`); no finite
        precision (an estimate is never returned without one). Each says the precision reached.
    ValueError
        Grids of two periods, or an unknown ``precision`` or ``objective``.
    """
    s = ClockSearch() if search is None else search
    h = _check_search(ref, odo, s)
    wts = _moving_signals(ref, odo, s, where)
    coarse = _coarse(ref, odo, wts, s, initial_offset_ns, where)
    fine, br, overlap_s = _comparison(ref, odo, list(wts), coarse.tau0, s, initial_offset_ns, where)
    est = _precision(fine, wts, br, s.smooth_s, s.precision)
    tau, precision_s, t_info_s = _combine(fine, wts, br, est, s.jackknife_t)
    per = _agreement(fine, wts, tau, est, initial_offset_ns)
    peak = _significance(fine, per, tau, coarse.lags, s.max_false_alignment)
    corr = _accept(per, wts, tau, precision_s, peak, where)
    return ClockAlignment(
        offset_ns=int(initial_offset_ns + round(tau * _NS)),
        correlation=float(corr),
        overlap_s=overlap_s,
        period_s=float(h),
        precision_s=precision_s,
        coarse_offset_ns=int(initial_offset_ns + round(coarse.tau0 * _NS)),
        signals=per,
        runner_up_offset_ns=None if coarse.runner_tau is None else int(initial_offset_ns + round(coarse.runner_tau * _NS)),
        runner_up_correlation=coarse.runner_c,
        initial_offset_ns=int(initial_offset_ns),
        max_offset_s=float(s.max_offset_s),
        where=where,
        precision_method=est.method,
        info_time_ns=int(odo.t0_ns + round(t_info_s * _NS)) if math.isfinite(t_info_s) else None,
        peak_z=float(peak.z[peak.best]),
        false_alignment_p=float(peak.p),
    )


def estimate_clock_offset(
    ref_t_ns: ArrayLike,
    ref_pose: ArrayLike,
    odo_t_ns: ArrayLike,
    odo_pose: ArrayLike,
    search: ClockSearch | None = None,
    *,
    initial_offset_ns: int = 0,
    period_s: float | None = None,
    where: str = "reference",
) -> ClockAlignment:
    """The offset to add to a reference trajectory's stamps to put them on the odometry's clock.

    Yaw rate and speed of both pose tracks (:func:`~jou_lib.pipeline.clock.signals.pose_signals`,
    smoothed over ``search.smooth_s``) on one grid, aligned by :func:`align_signals`.

    Parameters
    ----------
    ref_t_ns : int array, shape (m,)
        The reference's stamps on its own clock (ns), strictly increasing.
    ref_pose : array, shape (m, 3)
        ``[x, y, yaw]`` of the tracked body (m, m, rad) in the reference's frame.
    odo_t_ns : int array, shape (n,)
        The odometry's stamps (ns), strictly increasing.
    odo_pose : array, shape (n, 3)
        ``[x, y, yaw]`` of base_link in the odometry's frame.
    search : ClockSearch, optional
        The search's choices (default ``ClockSearch()``): ``max_offset_s`` around
        ``initial_offset_ns``, ``min_overlap_s``, ``max_false_alignment``, the ``weights`` of
        ``yaw_rate`` and ``speed``, the Savitzky–Golay window ``smooth_s``, ….
    initial_offset_ns : int
        Prior offset (ns), default 0.
    period_s : float, optional
        Common grid period (default: the larger of the two median sample periods).
    where : str
        Names the reference in errors.

    Returns
    -------
    ClockAlignment
        ``t_odo = t_ref + offset_ns``.

    Raises
    ------
    JouError
        Malformed input, no motion, too little overlap, no agreement (see :func:`align_signals`).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0, 60_000_000_000, 20_000_000)            # 50 Hz, 60 s
    >>> s = t * 1e-9
    >>> yaw = 0.5 * np.sin(0.7 * s) + 0.3 * np.sin(1.9 * s)
    >>> pose = np.c_[np.cos(0.4 * s), np.sin(0.3 * s), yaw]
    >>> a = estimate_clock_offset(t - 123_000_000, pose, t, pose)   # reference stamped 123 ms early
    >>> round(a.offset_ns / 1e6)
    123
    """
    s = ClockSearch() if search is None else search
    R = np.asarray(ref_pose, dtype=float)
    O = np.asarray(odo_pose, dtype=float)
    tr = _check_times(ref_t_ns, len(R), where, "reference poses")
    to = _check_times(odo_t_ns, len(O), where, "odometry poses")
    h = period_s if period_s is not None else max(_median_period_s(tr), _median_period_s(to))
    ref = pose_signals(tr, R, h, smooth_s=s.smooth_s, where=where)
    odo = pose_signals(to, O, h, smooth_s=s.smooth_s, where=where)
    return align_signals(ref, odo, s, initial_offset_ns=initial_offset_ns, where=where)
