"""Clock alignment of two recordings of one rigid body's motion, from the motion itself.

A reference tracker (Vicon, RTK, a laser tracker) and the robot's odometry often run on different
clocks, and the offset between them is unknown (a mocap export has frame numbers only) or known
only roughly (two computers' logs started by hand). A 20 ms error already inflates the error
variances of fast legs several times, so the offset is estimated from the data to well under one
sample.

The signals compared do not depend on the unknown placement of the two frames:

``yaw_rate``
    dθ/dt (rad/s) — the same for every point of a rigid body, and for every frame fixed to it, so
    it is the primary signal;
``speed``
    ``|v|`` (m/s) of the frame's origin — frame-independent in orientation, but the speed of a
    tracked body that sits off the base's centre of rotation differs from the base's on turns
    (``|v_B| = |v + ω × r|``), so it gets a lower weight by default.

Convention (SPEC §5, ``clock_offset``): the offset is the time **added to the reference's stamps to
put them on the odometry's clock**, ``t_odo = t_ref + offset``.

Method (:func:`align_signals`):

1. each signal is put on a uniform grid of period ``h`` (the coarser of the two median sample
   periods) by linear interpolation, then smoothed — or differentiated, for poses — by a
   Savitzky–Golay filter of ``smooth_s`` seconds (:func:`scipy.signal.savgol_filter`); the same
   symmetric filter on both sides leaves the delay between them unchanged;
2. coarse: the Pearson correlation of every signal pair at every whole-sample lag, exactly over
   each lag's overlap (six :func:`scipy.signal.correlate` sums, lags from
   :func:`scipy.signal.correlation_lags`), combined as a weighted mean over the signals; the best
   lag within ``±max_offset_s`` with at least ``min_overlap_s`` of overlap;
3. fine: each signal's correlation as a continuous function of the offset (the reference's
   signal as a cubic spline, evaluated at the odometry's grid shifted by the offset, on a fixed
   set of points) maximised within ±3 samples of the coarse peak
   (:func:`scipy.optimize.minimize_scalar`, bounded) — to a small fraction of a sample;
4. precision: a delete-a-block jackknife (8 consecutive blocks of the compared points) of each
   signal's offset; the result is the signals' inverse-variance mean, so that a signal that agrees
   less well (the speed of a body off the rotation centre, a yaw rate that is mostly noise on a
   straight run) pulls it little. The weights of step 2 only choose the coarse peak and combine
   the reported correlation.

Limits: a motion that repeats itself (the same loop driven twice) has several peaks — the
runner-up is reported; a systematic lag between the signals (wheels that slip as the robot
accelerates) is not noise and is not in the precision: compare the signals' own offsets.

Pearson's correlation is insensitive to a scale error of either signal (wheel odometry turning
5 % too much, a speed scale): only the shape of the motion in time matters.

Everything here is pure numpy/scipy, no I/O. Times are int64 ns at the boundary; poses are
``(n, 3)`` arrays ``[x, y, yaw]`` in m, m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal as _sig
from scipy.interpolate import CubicSpline
from scipy.ndimage import minimum_filter1d
from scipy.optimize import minimize_scalar

from ..errors import JouError

__all__ = [
    "SIGNALS",
    "DEFAULT_WEIGHTS",
    "MIN_MOTION",
    "DEFAULT_MAX_OFFSET_S",
    "DEFAULT_MIN_OVERLAP_S",
    "DEFAULT_MIN_CORRELATION",
    "DEFAULT_SMOOTH_S",
    "FINE_HALF_WIDTH",
    "JACKKNIFE_BLOCKS",
    "GridSignals",
    "SignalAgreement",
    "ClockAlignment",
    "pose_signals",
    "rate_signals",
    "align_signals",
    "estimate_clock_offset",
    "MIN_SNR",
    "PartOffset",
    "ClockModel",
    "apply_clock",
    "noise_sd",
    "estimate_clock",
]

#: The motion signals of a planar pose track, in the order they are reported.
SIGNALS = ("yaw_rate", "speed")

#: Default weights of the signals in the combined correlation: yaw rate is the same for every
#: point of a rigid body, the speed of a body off the rotation centre is not (module docstring).
DEFAULT_WEIGHTS: dict[str, float] = {"yaw_rate": 2.0, "speed": 1.0}

#: A signal whose spread (standard deviation over the record) is below this shows no motion and is
#: not used (rad/s for yaw rate, m/s for speed). Chosen above the spread that mm / mrad tracker
#: noise gives after the default smoothing (≈ 0.01 rad/s, ≈ 0.005 m/s) and far below a driven
#: robot's (≈ 0.2–1 rad/s, ≈ 0.1–0.3 m/s).
MIN_MOTION: dict[str, float] = {"yaw_rate": 0.05, "speed": 0.02}

DEFAULT_MAX_OFFSET_S = 5.0
DEFAULT_MIN_OVERLAP_S = 10.0
#: Below this combined correlation the two motions are taken not to be the same motion.
DEFAULT_MIN_CORRELATION = 0.7
#: Savitzky–Golay window (s): short against the robot's accelerations (≈ 0.5–1 s), long against
#: the tracker's and the encoders' sample noise.
DEFAULT_SMOOTH_S = 0.2

#: Half-width of the fine search around the coarse peak, in grid samples: wide enough for a
#: signal whose own peak lies a sample or two from the combined one, narrow enough that the
#: correlation (smoothed over ``smooth_s``) has one maximum inside.
FINE_HALF_WIDTH = 3

#: Blocks of the delete-a-block jackknife that gives the precision of the offset.
JACKKNIFE_BLOCKS = 8

_NS = 1_000_000_000


@dataclass(frozen=True)
class GridSignals:
    """Signals of one recording on a uniform grid ``t_k = t0_ns + k · period_s`` (k = 0 … n − 1).

    Attributes
    ----------
    t0_ns : int
        Time of sample 0 on the recording's own clock (ns).
    period_s : float
        Grid period ``h`` (s).
    values : dict of str to ndarray, shape (n,)
        Each signal's values (``yaw_rate`` in rad/s, ``speed`` in m/s, …).
    valid : ndarray of bool, shape (n,)
        False where the grid sample is not backed by data (a gap in the recording, or within
        half a smoothing window of one).
    noise : dict of str to float
        Each signal's noise level (1σ of one grid sample, same units), from the raw samples'
        own scatter (:func:`noise_sd`) through the smoothing filter; empty when not known.
    """

    t0_ns: int
    period_s: float
    values: dict[str, NDArray[np.float64]]
    valid: NDArray[np.bool_]
    noise: dict[str, float] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.valid)

    def crop(self, i0: int, i1: int) -> GridSignals:
        """Samples ``i0 … i1 − 1`` only (a part of the record; smoothed on the whole record)."""
        i0, i1 = max(0, int(i0)), min(self.n, int(i1))
        return GridSignals(int(self.t0_ns + round(i0 * self.period_s * _NS)), self.period_s,
                           {k: v[i0:i1] for k, v in self.values.items()}, self.valid[i0:i1], self.noise)  # fmt: skip

    def index(self, t_ns: float) -> int:
        """The grid index nearest to ``t_ns`` (not clipped)."""
        return int(round((t_ns - self.t0_ns) * 1e-9 / self.period_s))


@dataclass(frozen=True)
class SignalAgreement:
    """How one signal agrees between the two recordings at the chosen offset.

    Attributes
    ----------
    name : str
    weight : float
        Its weight in the combined correlation.
    correlation : float
        Pearson correlation of the odometry's signal with the reference's, shifted by the chosen
        offset, over the overlap.
    offset_ns : int
        The offset this signal alone gives (refined the same way): the agreement between signals
        is a check of the result.
    precision_s : float
        Jackknife 1σ of ``offset_ns`` (``inf`` when the signal's own optimum lies on the edge of
        the fine search: it disagrees with the others and is left out of the result).
    scale : float
        Least-squares slope of the odometry's signal on the reference's (1 for a perfect odometry;
        a wheel odometry turning 5 % too much gives 1.05 for ``yaw_rate``).
    """

    name: str
    weight: float
    correlation: float
    offset_ns: int
    precision_s: float
    scale: float


@dataclass(frozen=True)
class ClockAlignment:
    """The estimated clock offset and how well the two motions agree.

    Attributes
    ----------
    offset_ns : int
        Add to the reference's stamps to put them on the odometry's clock (SPEC §5).
    correlation : float
        Weighted mean over :attr:`signals` of the Pearson correlations at ``offset_ns`` (1: the
        same motion, 0: unrelated).
    overlap_s : float
        Seconds of overlapping data the fine estimate used.
    period_s : float
        The common grid period ``h`` (s).
    precision_s : float
        Approximate 1σ of the offset: delete-a-block jackknife (:data:`JACKKNIFE_BLOCKS` blocks) of
        the inverse-variance mean of the signals' offsets. It captures noise and mismatch that vary
        along the record; a mismatch that is the same all along (a constant lag of one signal) is
        not in it — the spread of :attr:`SignalAgreement.offset_ns` over the signals shows it.
    coarse_offset_ns : int
        The best whole-sample lag (step 2 of the method).
    signals : tuple of SignalAgreement
        One per signal used.
    runner_up_offset_ns, runner_up_correlation : int or None, float or None
        The next-best local maximum of the coarse combined correlation more than ``smooth_s`` away
        (a repetitive motion gives a close runner-up: the alignment is then ambiguous).
    initial_offset_ns : int
        The prior the search was centred on.
    max_offset_s : float
        Half-width of the search around the prior.
    where : str
        What was aligned (for reports).
    precision_method : {'jackknife', 'hac'}
        How :attr:`precision_s` was estimated (``hac``: the sandwich of :func:`_hac`, used where
        the jackknife has no block estimate, or asked for).
    info_time_ns : int or None
        The odometry-clock time at which the offset is determined: the mean time of the comparison
        points weighted by their information (the squared slope of the signal), e.g. the moment a
        robot that drives at a constant speed starts and stops.
    """

    offset_ns: int
    correlation: float
    overlap_s: float
    period_s: float
    precision_s: float
    coarse_offset_ns: int
    signals: tuple[SignalAgreement, ...]
    runner_up_offset_ns: int | None
    runner_up_correlation: float | None
    initial_offset_ns: int
    max_offset_s: float
    where: str
    precision_method: str = "jackknife"
    info_time_ns: int | None = None

    @property
    def offset_s(self) -> float:
        """:attr:`offset_ns` in seconds."""
        return self.offset_ns * 1e-9

    def summary(self) -> str:
        """One line for a stderr report."""
        per = ", ".join(
            f"{s.name} r={s.correlation:.3f} alone {s.offset_ns * 1e-9 - self.initial_offset_ns * 1e-9:+.4f} s"
            for s in self.signals
        )
        prior = f" after a prior of {self.initial_offset_ns * 1e-9:+.3f} s" if self.initial_offset_ns else ""
        rel = (self.offset_ns - self.initial_offset_ns) * 1e-9
        runner = ""
        if self.runner_up_correlation is not None and self.runner_up_offset_ns is not None:
            runner = (
                f"; runner-up r={self.runner_up_correlation:.3f} at "
                f"{(self.runner_up_offset_ns - self.initial_offset_ns) * 1e-9:+.3f} s"
            )
        how = " HAC" if self.precision_method == "hac" else ""
        return (
            f"{self.where}: clock offset {rel:+.4f} s{prior} (±{self.precision_s * 1e3:.1f} ms{how}, "
            f"{self.precision_s / self.period_s:.2f} of a {self.period_s * 1e3:.1f} ms sample), "
            f"correlation {self.correlation:.3f} over {self.overlap_s:.1f} s ({per}){runner}"
        )


# ---------------------------------------------------------------------------------------------
# signals on a uniform grid
# ---------------------------------------------------------------------------------------------


def _median_period_s(t_ns: NDArray[np.int64]) -> float:
    d = np.diff(t_ns)
    d = d[d > 0]
    return float(np.median(d)) * 1e-9 if len(d) else math.nan


def _check_times(t_ns: ArrayLike, n: int, where: str, what: str) -> NDArray[np.int64]:
    t = np.asarray(t_ns)
    if t.ndim != 1 or len(t) != n:
        raise JouError(where, f"{what}: {len(t) if t.ndim == 1 else t.shape} stamps for {n} samples")
    if t.dtype.kind not in "iu":
        raise JouError(where, f"{what}: stamps must be integer nanoseconds, not {t.dtype}")
    t = t.astype(np.int64)
    if n < 2 or np.any(np.diff(t) <= 0):
        raise JouError(where, f"{what}: stamps must be strictly increasing (at least 2 samples)")
    return t


def _window(smooth_s: float, h: float) -> int:
    w = int(round(smooth_s / h))
    w = max(w, 5)
    return w if w % 2 else w + 1


def _grid(
    t_ns: NDArray[np.int64], period_s: float, origin_ns: int, max_gap_s: float | None
) -> tuple[int, NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Grid points ``origin + k h`` inside the record: (t0_ns, grid times rel. to t_ns[0] (s), raw times (s), covered)."""
    h = period_s
    k0 = math.ceil((t_ns[0] - origin_ns) * 1e-9 / h - 1e-9)
    k1 = math.floor((t_ns[-1] - origin_ns) * 1e-9 / h + 1e-9)
    k = np.arange(k0, k1 + 1)
    t_raw = (t_ns - t_ns[0]) * 1e-9
    tg = (origin_ns - t_ns[0]) * 1e-9 + k * h
    tg = np.clip(tg, 0.0, t_raw[-1])
    t0_ns = int(origin_ns + round(k0 * h * _NS)) if len(k) else int(t_ns[0])
    gap = max_gap_s if max_gap_s is not None else 3.0 * max(_median_period_s(t_ns), h)
    # a grid point is covered when the raw samples around it are at most `gap` apart
    j = np.clip(np.searchsorted(t_raw, tg, side="right"), 1, len(t_raw) - 1)
    covered = (t_raw[j] - t_raw[j - 1]) <= gap
    return t0_ns, tg, t_raw, covered


def _finish(covered: NDArray[np.bool_], w: int) -> NDArray[np.bool_]:
    # a grid point within half a window of an uncovered one (or of the record's ends) is not valid
    if len(covered) < w:
        return np.zeros(len(covered), dtype=bool)
    valid = minimum_filter1d(covered.astype(np.uint8), size=w, mode="constant", cval=0).astype(bool)
    return valid


def noise_sd(x: ArrayLike) -> float:
    """Robust 1σ of the white noise on a smoothly varying sampled series.

    From the third differences ``Δ³x`` (white noise of variance σ² gives variance 20 σ²; a motion
    with bounded jerk contributes ``jerk · h³``, negligible at tracker rates), by the normalised
    median absolute deviation (1.4826 · MAD), so that a few glitches or fast manoeuvres do not raise
    it. Noise correlated over several samples is underestimated.

    >>> rng = np.random.default_rng(0)
    >>> t = np.linspace(0, 10, 2001)
    >>> round(noise_sd(np.sin(t) + rng.normal(0, 1e-3, t.size)) * 1e3, 1)
    1.0
    """
    d = np.diff(np.asarray(x, dtype=float), n=3)
    d = d[np.isfinite(d)]
    if len(d) < 5:
        return math.nan
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(20.0))


def _filter_gain(w: int, deriv: int, h: float) -> float:
    """Noise gain of the Savitzky–Golay filter (quadratic, window w): 1σ out per 1σ of white noise in."""
    return float(np.linalg.norm(_sig.savgol_coeffs(w, 2, deriv=deriv, delta=h)))


def pose_signals(
    t_ns: ArrayLike,
    pose: ArrayLike,
    period_s: float,
    origin_ns: int | None = None,
    smooth_s: float = DEFAULT_SMOOTH_S,
    max_gap_s: float | None = None,
    where: str = "poses",
    squared_speed: bool = False,
) -> GridSignals:
    """Yaw rate and speed of a planar pose track on a uniform grid.

    The pose (x, y and the unwrapped yaw) is interpolated linearly onto the grid
    ``origin_ns + k · period_s`` and differentiated by a Savitzky–Golay filter (quadratic,
    ``smooth_s`` seconds, :func:`scipy.signal.savgol_filter` with ``deriv=1``).

    Parameters
    ----------
    t_ns : int array, shape (n,)
        Strictly increasing stamps (ns).
    pose : array, shape (n, 3)
        ``[x, y, yaw]`` (m, m, rad); yaw may be wrapped (it is unwrapped here).
    period_s : float
        Grid period (s).
    origin_ns : int, optional
        A time the grid passes through (default ``t_ns[0]``): two recordings given the same origin
        share one grid.
    smooth_s : float
        Smoothing window (s); at least 5 samples.
    max_gap_s : float, optional
        Stamps further apart than this are a gap: no signal there (default 3 × the larger of the
        median sample period and ``period_s``).
    squared_speed : bool
        Give ``speed2`` = |v|² (m²/s²) instead of ``speed``. A tracker's noise n adds to |v + n|
        a bias that is large where the robot is slow (the rectified noise), so a start and a stop
        look shifted in opposite directions — a false clock rate; ``E|v + n|² = |v|² + 2σ²`` is the
        true signal plus a constant, to which a correlation is blind.

    Returns
    -------
    GridSignals
        ``yaw_rate`` (rad/s) and ``speed`` (m/s) or ``speed2``.
    """
    P = np.asarray(pose, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise JouError(where, f"poses must have shape (n, 3) [x, y, yaw], got {P.shape}")
    t = _check_times(t_ns, len(P), where, "poses")
    if not np.all(np.isfinite(P)):
        raise JouError(where, f"poses: {int(np.sum(~np.all(np.isfinite(P), axis=1)))} non-finite samples")
    origin = int(t[0]) if origin_ns is None else int(origin_ns)
    t0_ns, tg, t_raw, covered = _grid(t, period_s, origin, max_gap_s)
    w = _window(smooth_s, period_s)
    if len(tg) < w:
        raise JouError(where, f"poses: {len(tg)} grid samples, fewer than the {w} of one smoothing window")
    yaw = np.unwrap(P[:, 2])
    x, y, th = (np.interp(tg, t_raw, c) for c in (P[:, 0], P[:, 1], yaw))
    dx, dy, dth = (_sig.savgol_filter(c, w, 2, deriv=1, delta=period_s) for c in (x, y, th))
    # noise per grid sample: the raw samples' own scatter through the derivative filter (a grid
    # coarser than the raw samples takes about one raw sample per point)
    gain = _filter_gain(w, 1, period_s)
    sv = math.sqrt(0.5 * (noise_sd(P[:, 0]) ** 2 + noise_sd(P[:, 1]) ** 2)) * gain
    values = {"yaw_rate": dth}
    noise = {"yaw_rate": noise_sd(yaw) * gain}
    if squared_speed:
        values["speed2"] = dx * dx + dy * dy
        noise["speed2"] = 2.0 * sv * math.sqrt(float(np.mean(values["speed2"]))) + 2.0 * sv * sv
    else:
        values["speed"] = np.hypot(dx, dy)
        noise["speed"] = sv
    return GridSignals(t0_ns, float(period_s), values, _finish(covered, w), noise)


def rate_signals(
    t_ns: ArrayLike,
    rates: Mapping[str, ArrayLike],
    period_s: float,
    origin_ns: int | None = None,
    smooth_s: float = DEFAULT_SMOOTH_S,
    max_gap_s: float | None = None,
    where: str = "rates",
) -> GridSignals:
    """Measured rates (e.g. a gyro's yaw rate, rad/s) on a uniform grid, smoothed.

    Linear interpolation onto the grid, then the same Savitzky–Golay window as
    :func:`pose_signals` (``deriv=0``), so that a rate and a differentiated pose are filtered alike.

    Parameters
    ----------
    t_ns : int array, shape (n,)
    rates : mapping of signal name to array, shape (n,)
        E.g. ``{"yaw_rate": gyro_z}``.
    period_s, origin_ns, smooth_s, max_gap_s : as in :func:`pose_signals`.
    """
    names = list(rates)
    if not names:
        raise JouError(where, "no signal given")
    arrays = {k: np.asarray(v, dtype=float) for k, v in rates.items()}
    n = len(next(iter(arrays.values())))
    for k, a in arrays.items():
        if a.shape != (n,):
            raise JouError(where, f"{k}: shape {a.shape}, expected ({n},)")
        if not np.all(np.isfinite(a)):
            raise JouError(where, f"{k}: {int(np.sum(~np.isfinite(a)))} non-finite samples")
    t = _check_times(t_ns, n, where, "rates")
    origin = int(t[0]) if origin_ns is None else int(origin_ns)
    t0_ns, tg, t_raw, covered = _grid(t, period_s, origin, max_gap_s)
    w = _window(smooth_s, period_s)
    if len(tg) < w:
        raise JouError(where, f"rates: {len(tg)} grid samples, fewer than the {w} of one smoothing window")
    values = {k: _sig.savgol_filter(np.interp(tg, t_raw, a), w, 2, deriv=0) for k, a in arrays.items()}
    # a rate's noise from its first differences (white noise: variance 2σ²), through the smoothing
    gain = _filter_gain(w, 0, period_s)
    noise = {k: float(1.4826 * np.median(np.abs(np.diff(a) - np.median(np.diff(a))))) / math.sqrt(2.0) * gain
             for k, a in arrays.items()}  # fmt: skip
    return GridSignals(t0_ns, float(period_s), values, _finish(covered, w), noise)


# ---------------------------------------------------------------------------------------------
# alignment
# ---------------------------------------------------------------------------------------------


def _spread(g: GridSignals, name: str) -> float:
    v = g.values[name][g.valid]
    return float(np.std(v)) if len(v) > 1 else 0.0


def _lagged_pearson(
    a: NDArray[np.float64], ma: NDArray[np.float64], b: NDArray[np.float64], mb: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pearson correlation of ``a[n + k]`` with ``b[n]`` over the valid overlap, for every lag k.

    Returns (correlation, overlap count) per lag in :func:`scipy.signal.correlation_lags` order.
    Exact per-lag sums (not the usual normalisation by the whole records' norms), so the value at
    a lag with a short overlap is a true correlation.
    """
    # centre first: the FFT path then loses no digits in the variance terms
    a = (a - np.sum(a * ma) / max(ma.sum(), 1.0)) * ma
    b = (b - np.sum(b * mb) / max(mb.sum(), 1.0)) * mb

    def corr(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        return _sig.correlate(x, y, mode="full")

    N = np.rint(corr(ma, mb))
    Sa, Sb = corr(a, mb), corr(ma, b)
    Saa, Sbb, Sab = corr(a * a, mb), corr(ma, b * b), corr(a, b)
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
    _var: dict = field(default_factory=dict, compare=False, repr=False)  # (signal, k) -> variance

    def pearson(self, name: str, tau: float) -> float:
        b = self.splines[name](self.t_eval - tau)
        return float(np.corrcoef(self.a[name], b)[0, 1])

    def _knot_var(self, name: str, k: int) -> float:
        key = (name, k)
        if key not in self._var:
            self._var[key] = float(np.var(self.splines[name](self.t_eval - (self.phase + k * self.h))))
        return self._var[key]

    def compensated(self, name: str, tau: float) -> float:
        a = self.a[name]
        b = self.splines[name](self.t_eval - tau)
        x = (tau - self.phase) / self.h
        k = math.floor(x)
        f = x - k
        vb = (1.0 - f) * self._knot_var(name, k) + f * self._knot_var(name, k + 1)
        cov = float(np.mean((a - a.mean()) * (b - b.mean())))
        va = float(np.var(a))
        return cov / math.sqrt(va * vb) if va > 0 and vb > 0 else math.nan

    def score(self, name: str, tau: float) -> float:
        """The objective maximised (``objective``)."""
        return self.compensated(name, tau) if self.objective == "compensated" else self.pearson(name, tau)

    def without(self, drop: NDArray[np.bool_]) -> _Fine:
        """The same comparison without the points where ``drop`` is True (a jackknife block)."""
        keep = ~drop
        return _Fine(self.t_eval[keep], {k: v[keep] for k, v in self.a.items()}, self.splines, self.objective,
                     self.h, self.phase)  # fmt: skip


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
    b = spline(t - tau)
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


def align_signals(
    ref: GridSignals,
    odo: GridSignals,
    *,
    weights: Mapping[str, float] | None = None,
    initial_offset_ns: int = 0,
    max_offset_s: float = DEFAULT_MAX_OFFSET_S,
    min_overlap_s: float = DEFAULT_MIN_OVERLAP_S,
    min_correlation: float = DEFAULT_MIN_CORRELATION,
    min_motion: Mapping[str, float] | None = None,
    smooth_s: float = DEFAULT_SMOOTH_S,
    where: str = "reference",
    min_snr: float | None = None,
    precision: str = "jackknife",
    objective: str = "pearson",
) -> ClockAlignment:
    """The clock offset between two recordings' signals on grids of one period (method: module docstring).

    Parameters
    ----------
    ref, odo : GridSignals
        The reference's and the odometry's signals, same ``period_s``; the signals they share (and
        that have a weight) are compared. ``ref``'s grid is on the reference's own clock.
    weights : mapping, optional
        Weight per signal in the combined correlation (default :data:`DEFAULT_WEIGHTS`; a signal
        absent from it gets weight 1).
    initial_offset_ns : int
        Prior offset: the search covers ``initial_offset_ns ± max_offset_s``. Use it when the two
        clocks have different epochs (an FPGA clock against Unix time).
    max_offset_s : float
        Half-width of the search (s).
    min_overlap_s : float
        Lags whose overlap of valid data is shorter than this are not considered (s).
    min_correlation : float
        The combined correlation must reach this, else the motions are taken not to agree.
    min_motion : mapping, optional
        Spread below which a signal shows no motion (absolute; default :data:`MIN_MOTION` when
        ``min_snr`` is None, none otherwise).
    smooth_s : float
        The smoothing window the signals were made with (s): the runner-up must lie further away.
    where : str
        Names the reference in errors and in the summary.
    min_snr : float, optional
        Relative motion test: a signal is used when its spread is at least ``min_snr`` times its
        noise level (:attr:`GridSignals.noise`) in both recordings, so that a slow robot's motion
        counts as much as a fast one's (:data:`MIN_SNR` in :func:`estimate_clock`).
    precision : {'jackknife', 'hac'}
        How the precision is estimated: the delete-a-block jackknife (module docstring), with the
        HAC sandwich (:func:`_hac`) where no signal has a jackknife precision (a record whose
        motion changes in one or two places only: deleting that block leaves nothing to align on);
        or the HAC sandwich alone (cheaper; what the parts of a run in :func:`estimate_clock` use).
    objective : {'pearson', 'compensated'}
        What the fine stage maximises (:class:`_Fine`): Pearson's correlation, or the correlation
        with the reference's variance taken at whole-sample shifts, which has no half-sample bias on
        a noisy reference (what :func:`estimate_clock` uses).

    Returns
    -------
    ClockAlignment

    Raises
    ------
    JouError
        One line naming ``where``: no shared signal shows motion in both recordings; no lag within
        the search range overlaps ``min_overlap_s``; the best agreement lies at the edge of the
        search range (the true offset may lie outside it); the combined correlation is below
        ``min_correlation``; no finite precision (an estimate is never returned without one).
    """
    h = ref.period_s
    if not math.isclose(h, odo.period_s, rel_tol=1e-9):
        raise ValueError(f"the two grids must share one period, got {ref.period_s} and {odo.period_s}")
    if precision not in ("jackknife", "hac"):
        raise ValueError(f"precision must be 'jackknife' or 'hac', got {precision!r}")
    if objective not in ("pearson", "compensated"):
        raise ValueError(f"objective must be 'pearson' or 'compensated', got {objective!r}")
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
    wts = {k: float(wts.get(k, 1.0)) for k in names}
    wsum = sum(wts.values())

    # ---- coarse: whole-sample lags on the shared grid -----------------------------------------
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
    for k in names:
        r, N = _lagged_pearson(np.where(odo.valid, odo.values[k], 0.0), ma, np.where(ref.valid, ref.values[k], 0.0), mb)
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
    far = [p for p in peaks if abs(tau_lag[p] - tau0) > max(smooth_s, 2 * h)]
    if far:
        p = max(far, key=lambda q: combined[q])
        runner_tau, runner_c = float(tau_lag[p]), float(combined[p])

    # ---- fine: continuous offset within FINE_HALF_WIDTH samples of the coarse peak -------------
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
    if sel.sum() * h < min_overlap_s:
        raise JouError(where, f"only {sel.sum() * h:.1f} s of valid overlapping data at the best offset; at least {min_overlap_s:g} s are needed")
    fine = _Fine(
        t_eval=t_odo[sel],
        a={k: odo.values[k][sel] for k in names},
        splines={k: CubicSpline(t_ref, np.where(ref.valid, ref.values[k], 0.0)) for k in names},
        objective=objective, h=h, phase=float(t_odo[0] - t_ref[0]) % h,
    )
    xatol = 1e-4 * h
    # each signal's own offset, and its precision by a delete-a-block jackknife over JACKKNIFE_BLOCKS
    # consecutive blocks of the compared points (it sees coloured noise and slowly varying
    # mismatch, which a white-noise curvature formula does not); the result is the signals'
    # inverse-variance mean, so a signal that agrees badly (the speed of a body off the rotation
    # centre on turns, a yaw rate that is mostly noise on a straight run) pulls it little
    K = JACKKNIFE_BLOCKS
    own: dict[str, float] = {}
    loo: dict[str, NDArray[np.float64]] = {}
    prec: dict[str, float] = {}
    hac: dict[str, tuple[float, float]] = {}
    floor = 1e-6 * h  # a noise-free record gives identical block estimates
    bandwidth = 2 * _window(smooth_s, h)  # the residuals are correlated over the smoothing window

    def at_edge(t: float | NDArray[np.float64]) -> bool:
        return bool(np.any((np.asarray(t) - lo < 2 * xatol) | (hi - np.asarray(t) < 2 * xatol)))

    for k in names:
        own[k] = _refine(fine, [k], wts, lo, hi, xatol)
        # an optimum on the bracket's edge is no optimum: that signal's peak is elsewhere (it
        # disagrees with the others by more than FINE_HALF_WIDTH samples) and it is left out
        sd_hac, t_info = _hac(fine, k, own[k], bandwidth)
        hac[k] = (math.inf if at_edge(own[k]) else max(sd_hac, floor), t_info)
    method = precision
    if precision == "jackknife":
        block = np.minimum((np.arange(len(fine.t_eval)) * K) // len(fine.t_eval), K - 1)
        subsets = [fine.without(block == i) for i in range(K)]
        for k in names:
            loo[k] = np.array([_refine(f, [k], wts, lo, hi, xatol) for f in subsets])
            prec[k] = math.inf if at_edge(own[k]) or at_edge(loo[k]) else max(_jackknife_sd(loo[k]), floor)
        if not any(math.isfinite(v) for v in prec.values()):
            method = "hac"  # no block-deleted estimate for any signal: the sandwich instead
    if method == "hac":
        prec = {k: hac[k][0] for k in names}
    inv = {k: 1.0 / prec[k] ** 2 for k in names if math.isfinite(prec[k]) and prec[k] > 0}
    if not inv:  # no signal has an interior optimum: the weighted one, to report how well they agree
        tau = _refine(fine, names, wts, lo, hi, xatol)
        precision_s = t_info_s = math.inf
    else:
        tau = sum(own[k] * v for k, v in inv.items()) / sum(inv.values())
        if method == "jackknife":
            combined_loo = sum(loo[k] * v for k, v in inv.items()) / sum(inv.values())
            precision_s = max(_jackknife_sd(combined_loo), floor)
        else:  # independent noise in the signals: the inverse-variance mean's 1σ
            precision_s = max(1.0 / math.sqrt(sum(inv.values())), floor)
        t_info_s = sum(hac[k][1] * v for k, v in inv.items()) / sum(inv.values())
    scale = {}
    for k in names:
        b = fine.splines[k](fine.t_eval - tau)
        scale[k] = float(np.polyfit(b, fine.a[k], 1)[0]) if np.std(b) > 0 else math.nan
    per = [
        SignalAgreement(
            name=k, weight=wts[k], correlation=fine.pearson(k, tau),
            offset_ns=int(initial_offset_ns + round(own[k] * _NS)), precision_s=prec[k], scale=scale[k],
        )  # fmt: skip
        for k in names
    ]
    corr = sum(s.weight * s.correlation for s in per) / wsum
    if not corr >= min_correlation:
        detail = ", ".join(f"{s.name} {s.correlation:.3f}" for s in per)
        raise JouError(
            where,
            f"the reference's motion does not agree with the odometry's: best correlation {corr:.3f} "
            f"({detail}) at offset {tau:+.3f} s, below the threshold {min_correlation:g}",
        )
    if not math.isfinite(precision_s):  # an estimate is never returned without a precision
        raise JouError(
            where,
            f"the offset has no finite precision: no signal's correlation (best {corr:.3f}) has a clear maximum "
            f"near the best lag ({', '.join(names)}); the motions cannot be told apart in time: give the clock "
            "offset in seconds",
        )
    return ClockAlignment(
        offset_ns=int(initial_offset_ns + round(tau * _NS)),
        correlation=float(corr),
        overlap_s=float(sel.sum() * h),
        period_s=float(h),
        precision_s=precision_s,
        coarse_offset_ns=int(initial_offset_ns + round(tau0 * _NS)),
        signals=tuple(per),
        runner_up_offset_ns=None if runner_tau is None else int(initial_offset_ns + round(runner_tau * _NS)),
        runner_up_correlation=runner_c,
        initial_offset_ns=int(initial_offset_ns),
        max_offset_s=float(max_offset_s),
        where=where,
        precision_method=method,
        info_time_ns=int(odo.t0_ns + round(t_info_s * _NS)) if math.isfinite(t_info_s) else None,
    )


def estimate_clock_offset(
    ref_t_ns: ArrayLike,
    ref_pose: ArrayLike,
    odo_t_ns: ArrayLike,
    odo_pose: ArrayLike,
    *,
    max_offset_s: float = DEFAULT_MAX_OFFSET_S,
    min_overlap_s: float = DEFAULT_MIN_OVERLAP_S,
    min_correlation: float = DEFAULT_MIN_CORRELATION,
    initial_offset_ns: int = 0,
    weights: Mapping[str, float] | None = None,
    period_s: float | None = None,
    smooth_s: float = DEFAULT_SMOOTH_S,
    where: str = "reference",
) -> ClockAlignment:
    """The offset to add to a reference trajectory's stamps to put them on the odometry's clock.

    Yaw rate and speed of both pose tracks (:func:`pose_signals`) on one grid, aligned by
    :func:`align_signals`.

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
    max_offset_s : float
        Search half-width around ``initial_offset_ns`` (s).
    min_overlap_s : float
        Least overlap of the two recordings for an offset to be considered (s).
    min_correlation : float
        Least combined correlation for the motions to agree.
    initial_offset_ns : int
        Prior offset (ns), default 0.
    weights : mapping, optional
        Weights of ``yaw_rate`` and ``speed`` (default :data:`DEFAULT_WEIGHTS`).
    period_s : float, optional
        Common grid period (default: the larger of the two median sample periods).
    smooth_s : float
        Savitzky–Golay window (s).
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
    R = np.asarray(ref_pose, dtype=float)
    O = np.asarray(odo_pose, dtype=float)
    tr = _check_times(ref_t_ns, len(R), where, "reference poses")
    to = _check_times(odo_t_ns, len(O), where, "odometry poses")
    h = period_s if period_s is not None else max(_median_period_s(tr), _median_period_s(to))
    ref = pose_signals(tr, R, h, smooth_s=smooth_s, where=where)
    odo = pose_signals(to, O, h, smooth_s=smooth_s, where=where)
    return align_signals(
        ref, odo, weights=weights, initial_offset_ns=initial_offset_ns, max_offset_s=max_offset_s,
        min_overlap_s=min_overlap_s, min_correlation=min_correlation, smooth_s=smooth_s, where=where,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# a linear clock: offset and rate, from parts of the run
# ---------------------------------------------------------------------------------------------

#: Relative motion test of :func:`estimate_clock`: a signal counts when its spread over the record
#: is at least this many times its own noise level (:attr:`GridSignals.noise`) in both recordings.
#: Five noise levels: a correlation above ≈ 0.98 is then possible, and a still robot's tracker
#: noise (spread ≈ 1 noise level) never passes.
MIN_SNR = 5.0

#: The parts of a run whose offsets show whether the clocks drift (and fit a rate): at most this
#: many, each at least :data:`PART_MIN_S` long.
PARTS = 8
PART_MIN_S = 5.0

#: A fixed rate is refused when the parts' offsets drift (their weighted least-squares slope) by more
#: than :data:`DRIFT_SIGMAS` standard errors from it **and** the drift over the run exceeds a quarter
#: of a sample: below that, the wrong rate misplaces no leg end by more than the alignment resolves.
DRIFT_SIGMAS = 4.0
DRIFT_MIN_SAMPLES = 0.25

#: A clock rate further than this from 1 is not a clock (``clock_rate`` and the fit).
MAX_RATE_ERROR = 0.2

#: :func:`estimate_clock` refuses a clock whose 1σ, at its worst along the run, times the robot's
#: 95th-percentile speed (yaw rate) exceeds this many metres (radians): it would misplace the legs'
#: ends by more than a wheel odometry's error over a short leg. Below it, the summary says how much.
MAX_CLOCK_ERROR_M = 0.005
MAX_CLOCK_ERROR_RAD = 0.01


@dataclass(frozen=True)
class PartOffset:
    """The offset found on one part of the run (for the drift test and the rate fit).

    Attributes
    ----------
    ref_time_ns : int
        Reference-clock time (on the clock the part was aligned with) at which the offset is
        determined (:attr:`ClockAlignment.info_time_ns`, mapped back).
    offset_ns : int
    precision_s : float
        HAC 1σ (:func:`_hac`).
    correlation : float
    """

    ref_time_ns: int
    offset_ns: int
    precision_s: float
    correlation: float


@dataclass(frozen=True)
class ClockModel:
    """A reference clock put on the odometry's: ``t_odo = t_ref + offset + (1/rate − 1)(t_ref − anchor)``.

    Attributes
    ----------
    offset_ns : int
        Offset at the anchor (SPEC §5 ``clock_offset``: added to the reference's stamps).
    rate : float
        The reference's clock rate relative to the odometry's (reference seconds per odometry
        second; SPEC §5 ``clock_rate``); ``(rate − 1) · 1e6`` ppm.
    anchor_ns : int
        The reference stamp at which ``offset_ns`` applies (the reference's first stamp).
    offset_precision_s : float
        1σ of the offset at the anchor (the alignment's, and the rate's share when fitted).
    rate_precision : float
        1σ of the rate (``nan`` when the rate was given).
    rate_fitted : bool
        True for ``clock_rate: auto``.
    drift_ppm, drift_sd_ppm : float
        The parts' own rate relative to ``rate`` (the residual slope of their offsets) and its 1σ
        (``nan`` with fewer than two parts that show motion).
    parts : tuple of PartOffset
    alignment : ClockAlignment
        The final alignment on the reference's stamps corrected by the rate.
    prior_ns : int
        Where the search was centred; ``prior_from`` says why (``'shared epoch'``, ``'motion onset'``).
    prior_from : str
    where : str
    leg_end_error : (float, float)
        What the clock's 1σ (at its worst along the run) does to a leg's end at the robot's
        95th-percentile speed and yaw rate: (m, rad).
    """

    offset_ns: int
    rate: float
    anchor_ns: int
    offset_precision_s: float
    rate_precision: float
    rate_fitted: bool
    drift_ppm: float
    drift_sd_ppm: float
    parts: tuple[PartOffset, ...]
    alignment: ClockAlignment
    prior_ns: int
    prior_from: str
    where: str
    leg_end_error: tuple[float, float] = (math.nan, math.nan)

    @property
    def ppm(self) -> float:
        return (self.rate - 1.0) * 1e6

    def to_odometry(self, t_ref_ns: ArrayLike) -> NDArray[np.int64]:
        """Reference stamps (ns) on the odometry's clock (int ns, rounded)."""
        return apply_clock(t_ref_ns, self.offset_ns, self.rate, self.anchor_ns)

    def summary(self) -> str:
        """One line for a stderr report (the alignment's, with the rate and the parts)."""
        a = self.alignment
        per = ", ".join(f"{s.name} r={s.correlation:.3f}" for s in a.signals)
        h = a.period_s
        how = " HAC" if a.precision_method == "hac" else ""
        prior = f" (coarse offset {self.prior_ns * 1e-9:+.3f} s from the {self.prior_from})" if self.prior_from != "shared epoch" else ""
        if self.rate_fitted:
            rate = (f"rate {self.rate:.6f} ({self.ppm:+.0f} ± {self.rate_precision * 1e6:.0f} ppm, fitted on "
                    f"{len(self.parts)} parts of the run)")  # fmt: skip
        else:
            given = "1 (the clocks tick alike)" if self.rate == 1.0 else f"{self.rate:.6f} (given)"
            check = (f"the parts' offsets agree: drift {self.drift_ppm:+.0f} ± {self.drift_sd_ppm:.0f} ppm over "
                     f"{len(self.parts)} parts" if math.isfinite(self.drift_sd_ppm)
                     else f"drift not checked: {len(self.parts)} part(s) of the run show motion")  # fmt: skip
            rate = f"rate {given}; {check}"
        return (
            f"{self.where}: clock offset {self.offset_ns * 1e-9:+.4f} s{prior} (±{self.offset_precision_s * 1e3:.1f} ms{how}, "
            f"{self.offset_precision_s / h:.2f} of a {h * 1e3:.1f} ms sample), {rate}, correlation {a.correlation:.3f} "
            f"over {a.overlap_s:.1f} s ({per}); a leg's end within {self.leg_end_error[0] * 1e3:.1f} mm, "
            f"{self.leg_end_error[1] * 1e3:.1f} mrad"
        )


def apply_clock(t_ref_ns: ArrayLike, offset_ns: int, rate: float = 1.0, anchor_ns: int = 0) -> NDArray[np.int64]:
    """``t_ref + offset + (1/rate − 1)(t_ref − anchor)`` in int ns (SPEC §5 ``clock_offset``, ``clock_rate``).

    >>> apply_clock([1_000_000_000, 3_000_000_000], 500, rate=2.0, anchor_ns=1_000_000_000).tolist()
    [1000000500, 2000000500]
    """
    t = np.asarray(t_ref_ns, dtype=np.int64)
    if rate == 1.0:
        return t + np.int64(offset_ns)
    # the rate term in float: |t − anchor| < 1e13 ns and the product is exact to well below 1 ns
    corr = np.rint((t - np.int64(anchor_ns)).astype(float) * (1.0 / rate - 1.0)).astype(np.int64)
    return t + np.int64(offset_ns) + corr


def _onset_ns(g: GridSignals, names: list[str], min_snr: float) -> int | None:
    """The first grid time at which any of the signals leaves rest: |value| above 30 % of its
    99th percentile and above ``min_snr`` noise levels (relative to the run's own motion)."""
    first = None
    for k in names:
        v = np.abs(g.values[k])
        ok = g.valid & np.isfinite(v)
        if ok.sum() < 3:
            continue
        thr = max(0.3 * float(np.percentile(v[ok], 99)), min_snr * float(g.noise.get(k, 0.0) or 0.0))
        if not thr > 0:
            continue
        idx = np.flatnonzero(ok & (v > thr))
        if len(idx):
            first = int(idx[0]) if first is None else min(first, int(idx[0]))
    return None if first is None else int(g.t0_ns + round(first * g.period_s * _NS))


def _best_overlap_s(ref_span: tuple[int, int], odo_span: tuple[int, int], centre_ns: int, half_s: float) -> float:
    """The largest overlap (s) of the two records for an offset within ``centre ± half``."""
    (r0, r1), (o0, o1) = ref_span, odo_span
    lo, hi = centre_ns - half_s * _NS, centre_ns + half_s * _NS
    cands = [lo, hi, o0 - r0, o1 - r1]
    best = 0.0
    for tau in cands:
        tau = min(max(tau, lo), hi)
        best = max(best, (min(r1 + tau, o1) - max(r0 + tau, o0)) * 1e-9)
    return best


def _parts(
    ref: GridSignals, odo: GridSignals, centre_ns: int, search_s: float, min_correlation: float,
    weights: Mapping[str, float] | None, smooth_s: float, where: str,
) -> list[PartOffset]:  # fmt: skip
    """Offsets of up to :data:`PARTS` consecutive parts of the odometry's record, each aligned on
    its own (HAC precision); parts that do not align (no motion in them, no agreement) are left out."""
    idx = np.flatnonzero(odo.valid)
    if len(idx) < 2:
        return []
    span = (idx[-1] - idx[0]) * odo.period_s
    n = max(1, min(PARTS, int(span // PART_MIN_S)))
    edges = np.linspace(idx[0], idx[-1] + 1, n + 1).round().astype(int)
    out = []
    h = odo.period_s
    margin = 1.0 + 10 * h  # s beyond the search: the fine stage's bracket and the splines' reach
    for a, b in zip(edges[:-1], edges[1:]):
        part_s = (b - a) * h
        # each part on its own stretch of the two grids (the cheaper correlations)
        o_part = odo.crop(a, b)
        t_a = odo.t0_ns + a * h * _NS - centre_ns  # the part's ends on the reference's clock
        t_b = odo.t0_ns + b * h * _NS - centre_ns
        r_part = ref.crop(ref.index(t_a - (search_s + margin) * _NS), ref.index(t_b + (search_s + margin) * _NS) + 1)
        if r_part.n < 8 or o_part.n < 8:
            continue
        try:
            al = align_signals(
                r_part, o_part, weights=weights, initial_offset_ns=centre_ns, max_offset_s=search_s,
                min_overlap_s=0.5 * part_s, min_correlation=min_correlation, smooth_s=smooth_s, where=where,
                min_snr=MIN_SNR, precision="hac", objective="compensated",
            )  # fmt: skip
        except JouError:
            continue
        if al.info_time_ns is None:
            continue
        out.append(PartOffset(int(al.info_time_ns - al.offset_ns), int(al.offset_ns), float(al.precision_s), float(al.correlation)))
    return out


def _line(parts: list[PartOffset], anchor_ns: int, floor_s: float
          ) -> tuple[float, float, float, float, list[PartOffset]] | None:  # fmt: skip
    """Weighted least squares ``offset = c + κ (t_ref − anchor)`` over the parts: (c ns, κ, sd_c s,
    sd_κ, the parts used). The standard errors are scaled up by the reduced χ² when the parts scatter
    more than their precision. A part whose residual exceeds 5 of its standard errors and
    ``floor_s`` is left out (the worst first, while three or more remain): a motion that repeats
    itself (forward and back along one line) can align one part on the wrong repetition."""
    kept = [q for q in parts if q.precision_s > 0 and math.isfinite(q.precision_s)]
    while len(kept) >= 2:
        t = np.array([(q.ref_time_ns - anchor_ns) * 1e-9 for q in kept])
        if np.ptp(t) <= 0:
            return None
        y = np.array([q.offset_ns * 1e-9 for q in kept])
        sd = np.array([q.precision_s for q in kept])
        w = 1.0 / sd**2
        X = np.column_stack([np.ones_like(t), t])
        cov = np.linalg.inv(X.T @ (w[:, None] * X))
        beta = cov @ (X.T @ (w * y))
        res = y - X @ beta
        if len(kept) > 2:
            z = np.abs(res) / sd
            worst = int(np.argmax(z))
            if z[worst] > 5.0 and abs(res[worst]) > floor_s:
                kept.pop(worst)
                continue
            cov = cov * max(1.0, float(np.sum(w * res**2)) / (len(kept) - 2))
        return float(beta[0]) * 1e9, float(beta[1]), math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1]), kept
    return None


def estimate_clock(
    ref_t_ns: ArrayLike,
    ref_pose: ArrayLike,
    odo_t_ns: ArrayLike,
    odo_pose: ArrayLike,
    *,
    rate: float | None = 1.0,
    search_s: float = DEFAULT_MAX_OFFSET_S,
    min_overlap_s: float = DEFAULT_MIN_OVERLAP_S,
    min_correlation: float = DEFAULT_MIN_CORRELATION,
    weights: Mapping[str, float] | None = None,
    smooth_s: float = DEFAULT_SMOOTH_S,
    where: str = "reference",
) -> ClockModel:
    """A reference's clock on the odometry's, from the motion: offset, and the rate (fitted or checked).

    The pipeline's ``clock_offset: auto`` (SPEC §5). It extends :func:`estimate_clock_offset` in four
    ways:

    * **relative motion test**: a signal counts when it moves by :data:`MIN_SNR` times its own noise
      (a robot at 0.05 m/s on a circle moves as clearly as one at 1 m/s), and the offset is found on
      whatever the two motions share — a start, a stop, a turn into a circle;
    * **a coarse offset where the clocks share no epoch**: when no offset within ``±search_s`` makes
      the records overlap by ``min_overlap_s`` (mocap stamps from 0, robot stamps at Unix time), the
      search is centred on the difference of the two motions' onsets (:func:`_onset_ns`);
    * **the rate**: the record is cut into up to :data:`PARTS` parts, each aligned on its own with a
      HAC precision (:func:`_parts`); a weighted least-squares line through their offsets gives the
      drift. ``rate=None`` (``clock_rate: auto``) fits it — the reference's stamps are corrected by
      the rate and the parts aligned again until the residual drift vanishes — and reports it in
      ppm with its standard error; with a given rate (1 by default) a drift of more than
      :data:`DRIFT_SIGMAS` standard errors that moves the offset by more than
      :data:`DRIFT_MIN_SAMPLES` of a sample over the run is an error naming the rate it would take;
    * **a finite precision or nothing**: the final alignment (:func:`align_signals` on the corrected
      stamps, jackknife or HAC precision) must have one.

    Parameters
    ----------
    ref_t_ns, ref_pose, odo_t_ns, odo_pose
        As in :func:`estimate_clock_offset` (the reference on its own clock).
    rate : float or None
        The reference's clock rate relative to the odometry's, or None to fit it.
    search_s : float
        Half-width (s) of the search around 0, or around the onsets' difference.
    min_overlap_s, min_correlation, weights, smooth_s, where
        As in :func:`align_signals`.

    Returns
    -------
    ClockModel

    Raises
    ------
    JouError
        One line naming ``where``: no motion to align on, no agreement, too little overlap, the best
        offset at the edge of the search, no finite precision, a drift beyond a given rate, too few
        parts with motion to fit a rate; each says what to give instead.

    Examples
    --------
    >>> t = np.arange(0, 60_000_000_000, 20_000_000)            # 50 Hz, 60 s
    >>> s = t * 1e-9
    >>> pose = np.c_[np.cos(0.4 * s), np.sin(0.3 * s), 0.5 * np.sin(0.7 * s) + 0.3 * np.sin(1.9 * s)]
    >>> ref_t = np.rint((t - 2_000_000_000) * 1.01).astype(np.int64)   # 2 s behind, 1 % fast
    >>> m = estimate_clock(ref_t[100:], pose[100:], t, pose, rate=None)
    >>> round(m.ppm / 100) * 100, round((m.offset_ns - (t[100] - ref_t[100])) / 1e6)
    (10000, 0)
    """
    R = np.asarray(ref_pose, dtype=float)
    O = np.asarray(odo_pose, dtype=float)
    tr = _check_times(ref_t_ns, len(R), where, "reference poses")
    to = _check_times(odo_t_ns, len(O), where, "odometry poses")
    if rate is not None and not (math.isfinite(rate) and abs(rate - 1.0) <= MAX_RATE_ERROR):
        raise JouError(where, f"clock rate {rate!r}: must lie within 1 ± {MAX_RATE_ERROR:g}")
    h = max(_median_period_s(tr), _median_period_s(to))
    odo = pose_signals(to, O, h, smooth_s=smooth_s, where=where, squared_speed=True)
    anchor = int(tr[0])
    kappa = 0.0 if rate is None else 1.0 / rate - 1.0

    def ref_signals(k: float) -> tuple[NDArray[np.int64], GridSignals]:
        t = tr if k == 0.0 else anchor + np.rint((tr - anchor).astype(float) * (1.0 + k)).astype(np.int64)
        return t, pose_signals(t, R, h, smooth_s=smooth_s, where=where, squared_speed=True)

    t_k, ref = ref_signals(kappa)
    # ---- prior: a shared epoch, or the motions' onsets -------------------------------------------
    odo_span = (int(to[0]), int(to[-1]))
    if _best_overlap_s((int(t_k[0]), int(t_k[-1])), odo_span, 0, search_s) >= min_overlap_s:
        prior, prior_from = 0, "shared epoch"
    else:
        names = [k for k in ref.values if k in odo.values]
        on_r, on_o = _onset_ns(ref, names, MIN_SNR), _onset_ns(odo, names, MIN_SNR)
        if on_r is None or on_o is None:
            raise JouError(where, "the clocks share no epoch (their stamps are far apart) and the "
                                  f"{'reference' if on_r is None else 'odometry'} shows no onset of motion to "
                                  "start the search from: give the clock offset in seconds")  # fmt: skip
        prior, prior_from = int(on_o - on_r), "motion onset"

    narrow = max(0.5, 20 * h)  # s: the parts' search around the current model
    span_s = (int(tr[-1]) - int(tr[0])) * 1e-9

    def drift_of(parts: list[PartOffset]) -> tuple[float, float, list[PartOffset]] | None:
        fit = _line(parts, anchor, 2 * h)
        return None if fit is None else (fit[1], fit[3], fit[4])

    def drift_error(parts: list[PartOffset]) -> JouError | None:
        """The error of a drift beyond the given rate (None: no such drift)."""
        res = drift_of(parts)
        if res is None or rate is None:
            return None
        drift, drift_sd, used = res
        span = (max(q.ref_time_ns for q in used) - min(q.ref_time_ns for q in used)) * 1e-9
        if not (abs(drift) > DRIFT_SIGMAS * drift_sd and abs(drift) * span > DRIFT_MIN_SAMPLES * h):
            return None
        lo = min(used, key=lambda q: q.ref_time_ns)
        hi = max(used, key=lambda q: q.ref_time_ns)
        need = rate / (1.0 + drift)
        return JouError(
            where,
            f"the clocks drift: the offset found on parts of the run goes from {lo.offset_ns * 1e-9:+.4f} s "
            f"(±{lo.precision_s * 1e3:.1f} ms) to {hi.offset_ns * 1e-9:+.4f} s (±{hi.precision_s * 1e3:.1f} ms) "
            f"over {span:.1f} s, {drift * 1e6:+.0f} ± {drift_sd * 1e6:.0f} ppm: the reference's clock rate "
            f"is {need:.6f}, not {rate:g}; set reference.clock_rate: auto (or {need:.6f})",
        )

    def whole(centre: int, half: float) -> ClockAlignment:
        return align_signals(
            ref, odo, weights=weights, initial_offset_ns=centre, max_offset_s=half, min_overlap_s=min_overlap_s,
            min_correlation=min_correlation, smooth_s=smooth_s, where=where, min_snr=MIN_SNR, objective="compensated",
        )  # fmt: skip

    def parts_at(centre: int, half: float) -> list[PartOffset]:
        return _parts(ref, odo, centre, half, min_correlation, weights, smooth_s, where)

    if rate is None:
        # start: the whole record at rate 1 (a drift smears its peak but leaves it near the middle's
        # offset), the parts searched wide enough for a ±6 % rate; then around the line each time
        first_err = None
        try:
            centre, half = whole(prior, search_s).offset_ns, min(search_s, max(1.0, 0.03 * span_s))
        except JouError as err:
            centre, half, first_err = prior, search_s, err
        fitted_sd = math.nan
        for _ in range(8):
            fit = _line(parts_at(centre, half), anchor, 2 * h)
            if fit is None and first_err is not None:  # nothing aligns: what the whole record said
                raise first_err
            if fit is None:
                raise JouError(
                    where,
                    "clock_rate auto: fewer than two parts of the run show motion the two recordings share, apart in "
                    "time; a rate needs two: give reference.clock_rate (1 if the clocks tick alike)",
                )
            c_ns, dk, _, fitted_sd, _ = fit
            kappa = (1.0 + kappa) * (1.0 + dk) - 1.0
            if abs(1.0 / (1.0 + kappa) - 1.0) > MAX_RATE_ERROR:
                raise JouError(where, f"clock_rate auto: the parts' offsets drift at {kappa * 1e6:+.0f} ppm, "
                                      "not a clock rate: the motions do not agree along the run")  # fmt: skip
            centre, half = int(round(c_ns)), narrow
            t_k, ref = ref_signals(kappa)
            if abs(dk) < 0.1 * fitted_sd or abs(dk) * span_s < 0.01 * h:  # converged: well within the precision
                break
        al = whole(centre, narrow)
        res = drift_of(parts := parts_at(al.offset_ns, narrow))
        drift, drift_sd = (res[0], res[1]) if res else (math.nan, math.nan)
        sd_rate = fitted_sd / (1.0 + kappa) ** 2
        t_info = ((al.info_time_ns if al.info_time_ns is not None else anchor) - al.offset_ns - anchor) * 1e-9
        off_sd = math.sqrt(al.precision_s**2 + (fitted_sd * t_info) ** 2)
        worst_sd = math.sqrt(al.precision_s**2 + (fitted_sd * max(abs(t_info), abs(span_s - t_info))) ** 2)
        rate_out = 1.0 / (1.0 + kappa)
        advice = "give reference.clock_rate (1 if the clocks tick alike)"
    else:
        try:
            al = whole(prior, search_s)
        except JouError as err:
            # a drift smears the whole record's correlation: say so if the parts show it
            raise (drift_error(parts_at(prior, search_s)) or err) from None
        parts = parts_at(al.offset_ns, narrow)
        res = drift_of(parts)
        drift, drift_sd = (res[0], res[1]) if res else (math.nan, math.nan)
        if (err := drift_error(parts)) is not None:
            raise err
        sd_rate = math.nan
        off_sd = worst_sd = al.precision_s
        rate_out = float(rate)
        advice = "give reference.clock_offset in seconds"
    # what the clock's uncertainty does to a leg's end: the robot's fast motion times it
    v95 = float(np.percentile(np.sqrt(np.maximum(odo.values["speed2"][odo.valid], 0.0)), 95)) if odo.valid.any() else 0.0
    w95 = float(np.percentile(np.abs(odo.values["yaw_rate"][odo.valid]), 95)) if odo.valid.any() else 0.0
    if not (math.isfinite(worst_sd) and v95 * worst_sd <= MAX_CLOCK_ERROR_M and w95 * worst_sd <= MAX_CLOCK_ERROR_RAD):
        raise JouError(where, f"the motion pins the clock only to ±{worst_sd * 1e3:.0f} ms along the run: at the robot's "
                              f"{v95:.2f} m/s and {w95:.2f} rad/s that misplaces a leg's end by up to {v95 * worst_sd * 1e3:.1f} mm "
                              f"and {w95 * worst_sd * 1e3:.1f} mrad (limits {MAX_CLOCK_ERROR_M * 1e3:g} mm, "
                              f"{MAX_CLOCK_ERROR_RAD * 1e3:g} mrad): {advice}")  # fmt: skip
    offset_at_anchor = int(al.offset_ns)  # the corrected stamps keep the anchor: the offset there
    return ClockModel(
        offset_ns=offset_at_anchor, rate=float(rate_out), anchor_ns=anchor, offset_precision_s=float(off_sd),
        rate_precision=float(sd_rate), rate_fitted=rate is None,
        drift_ppm=float(drift * 1e6) if math.isfinite(drift) else math.nan,
        drift_sd_ppm=float(drift_sd * 1e6) if math.isfinite(drift_sd) else math.nan,
        parts=tuple(parts), alignment=al, prior_ns=int(prior), prior_from=prior_from, where=where,
        leg_end_error=(v95 * worst_sd, w95 * worst_sd),
    )  # fmt: skip
