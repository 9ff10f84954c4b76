"""Signals of a recording on a uniform grid: yaw rate and speed of a pose track, or measured rates.

Step 1 of the method (:mod:`jou_lib.pipeline.clock`): each signal is put on a uniform grid of period
``h`` by linear interpolation, then smoothed — or differentiated, for poses — by a Savitzky–Golay
filter of ``smooth_s`` seconds; each signal's noise level per grid sample (:func:`noise_sd` through
the filter) goes with it. Pure numpy/scipy, no I/O; times are int64 ns at the boundary.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal as _sig
from scipy.ndimage import minimum_filter1d

from ...errors import JouError

__all__ = ["SIGNALS", "DEFAULT_SMOOTH_S", "GridSignals", "noise_sd", "pose_signals", "rate_signals", "smoothing_for_noise"]

#: The motion signals of a planar pose track, in the order they are reported.
SIGNALS = ("yaw_rate", "speed")

#: Savitzky–Golay window (s): short against the robot's accelerations (≈ 0.5–1 s), long against
#: the tracker's and the encoders' sample noise.
DEFAULT_SMOOTH_S = 0.2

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


#: :func:`smoothing_for_noise`: the speed's noise is brought to at most this (m/s), a quarter of the
#: spread below which a signal shows no motion (:data:`jou_lib.pipeline.clock.search.MIN_MOTION`).
SPEED_NOISE_TARGET = 0.005
#: … by a window of at most this (s): longer, it would smooth away the starts and stops the clock
#: is aligned on.
MAX_SMOOTH_S = 2.0


def smoothing_for_noise(noise_m: float, period_s: float) -> float:
    """The Savitzky–Golay window (s) from :data:`DEFAULT_SMOOTH_S` up (doubling, to at most
    :data:`MAX_SMOOTH_S`) that brings a track's speed noise — position noise ``noise_m`` (1σ per axis)
    sampled every ``period_s`` — to :data:`SPEED_NOISE_TARGET`: a GNSS receiver's centimetres at
    10 Hz need about 1–2 s where a motion-capture system's millimetres at 100 Hz need the default."""
    smooth = DEFAULT_SMOOTH_S
    if not (math.isfinite(noise_m) and noise_m > 0 and math.isfinite(period_s) and period_s > 0):
        return smooth
    while smooth < MAX_SMOOTH_S and noise_m * _filter_gain(_window(smooth, period_s), 1, period_s) > SPEED_NOISE_TARGET:
        smooth = min(2.0 * smooth, MAX_SMOOTH_S)
    return smooth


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
