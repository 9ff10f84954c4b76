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
from dataclasses import dataclass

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
    """

    t0_ns: int
    period_s: float
    values: dict[str, NDArray[np.float64]]
    valid: NDArray[np.bool_]

    @property
    def n(self) -> int:
        return len(self.valid)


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
        return (
            f"{self.where}: clock offset {rel:+.4f} s{prior} (±{self.precision_s * 1e3:.1f} ms, "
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


def pose_signals(
    t_ns: ArrayLike,
    pose: ArrayLike,
    period_s: float,
    origin_ns: int | None = None,
    smooth_s: float = DEFAULT_SMOOTH_S,
    max_gap_s: float | None = None,
    where: str = "poses",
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

    Returns
    -------
    GridSignals
        ``yaw_rate`` (rad/s) and ``speed`` (m/s).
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
    values = {"yaw_rate": dth, "speed": np.hypot(dx, dy)}
    return GridSignals(t0_ns, float(period_s), values, _finish(covered, w))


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
    return GridSignals(t0_ns, float(period_s), values, _finish(covered, w))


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
    """The fixed comparison points of the fine stage and the reference's splines."""

    t_eval: NDArray[np.float64]  # odometry grid times (s, relative to the odometry's t0)
    a: dict[str, NDArray[np.float64]]  # odometry signals at t_eval
    splines: dict[str, CubicSpline]  # reference signals, time relative to the odometry's t0 + offset 0

    def pearson(self, name: str, tau: float) -> float:
        b = self.splines[name](self.t_eval - tau)
        return float(np.corrcoef(self.a[name], b)[0, 1])

    def without(self, drop: NDArray[np.bool_]) -> _Fine:
        """The same comparison without the points where ``drop`` is True (a jackknife block)."""
        keep = ~drop
        return _Fine(self.t_eval[keep], {k: v[keep] for k, v in self.a.items()}, self.splines)


def _jackknife_sd(estimates: NDArray[np.float64]) -> float:
    """Delete-one jackknife standard error of an estimate from its K leave-one-block-out values."""
    K = len(estimates)
    return math.sqrt((K - 1) / K * float(np.sum((estimates - estimates.mean()) ** 2)))


def _refine(fine: _Fine, names: list[str], weights: dict[str, float], lo: float, hi: float, xatol: float) -> float:
    wsum = sum(weights[k] for k in names)

    def cost(tau: float) -> float:
        return -sum(weights[k] * fine.pearson(k, tau) for k in names) / wsum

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
        Spread below which a signal shows no motion (default :data:`MIN_MOTION`).
    smooth_s : float
        The smoothing window the signals were made with (s): the runner-up must lie further away.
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
        search range (the true offset may lie outside it); the combined correlation is below
        ``min_correlation``.
    """
    h = ref.period_s
    if not math.isclose(h, odo.period_s, rel_tol=1e-9):
        raise ValueError(f"the two grids must share one period, got {ref.period_s} and {odo.period_s}")
    wts = dict(DEFAULT_WEIGHTS if weights is None else weights)
    motion = dict(MIN_MOTION if min_motion is None else min_motion)
    shared = [k for k in odo.values if k in ref.values and wts.get(k, 1.0) > 0]
    if not shared:
        raise JouError(where, "the reference and the odometry share no motion signal")
    names: list[str] = []
    still: list[str] = []
    for k in shared:
        thr = motion.get(k, 0.0)
        sr, so = _spread(ref, k), _spread(odo, k)
        if sr >= thr and so >= thr and sr > 0 and so > 0:
            names.append(k)
        else:
            still.append(f"{k} spread {sr:.3g} (reference) / {so:.3g} (odometry) < {thr:g}")
    if not names:
        raise JouError(where, f"no motion to align the clocks on: {'; '.join(still)}")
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
            f"±{max_offset_s:g} s (or the overlap limit of {min_overlap_s:g} s cuts it off); widen the search",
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
    )
    xatol = 1e-4 * h
    # each signal's own offset, and its precision by a delete-a-block jackknife over JACKKNIFE_BLOCKS
    # consecutive blocks of the compared points (it sees coloured noise and slowly varying
    # mismatch, which a white-noise curvature formula does not); the result is the signals'
    # inverse-variance mean, so a signal that agrees badly (the speed of a body off the rotation
    # centre on turns, a yaw rate that is mostly noise on a straight run) pulls it little
    K = JACKKNIFE_BLOCKS
    block = np.minimum((np.arange(len(fine.t_eval)) * K) // len(fine.t_eval), K - 1)
    subsets = [fine.without(block == i) for i in range(K)]
    own: dict[str, float] = {}
    loo: dict[str, NDArray[np.float64]] = {}
    prec: dict[str, float] = {}
    floor = 1e-6 * h  # a noise-free record gives identical block estimates

    def at_edge(t: float | NDArray[np.float64]) -> bool:
        return bool(np.any((np.asarray(t) - lo < 2 * xatol) | (hi - np.asarray(t) < 2 * xatol)))

    for k in names:
        own[k] = _refine(fine, [k], wts, lo, hi, xatol)
        loo[k] = np.array([_refine(f, [k], wts, lo, hi, xatol) for f in subsets])
        # an optimum on the bracket's edge is no optimum: that signal's peak is elsewhere (it
        # disagrees with the others by more than FINE_HALF_WIDTH samples) and it is left out
        prec[k] = math.inf if at_edge(own[k]) or at_edge(loo[k]) else max(_jackknife_sd(loo[k]), floor)
    inv = {k: 1.0 / prec[k] ** 2 for k in names if math.isfinite(prec[k])}
    if inv:
        tau = sum(own[k] * v for k, v in inv.items()) / sum(inv.values())
        combined_loo = sum(loo[k] * v for k, v in inv.items()) / sum(inv.values())
        precision = max(_jackknife_sd(combined_loo), floor)
    else:  # no signal has an interior optimum: the weighted one, with no stated precision
        tau = _refine(fine, names, wts, lo, hi, xatol)
        precision = math.inf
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
    return ClockAlignment(
        offset_ns=int(initial_offset_ns + round(tau * _NS)),
        correlation=float(corr),
        overlap_s=float(sel.sum() * h),
        period_s=float(h),
        precision_s=precision,
        coarse_offset_ns=int(initial_offset_ns + round(tau0 * _NS)),
        signals=tuple(per),
        runner_up_offset_ns=None if runner_tau is None else int(initial_offset_ns + round(runner_tau * _NS)),
        runner_up_correlation=runner_c,
        initial_offset_ns=int(initial_offset_ns),
        max_offset_s=float(max_offset_s),
        where=where,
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
