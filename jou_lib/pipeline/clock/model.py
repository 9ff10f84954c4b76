"""A linear clock, offset and rate, from parts of the run: :func:`estimate_clock` (``clock_offset: auto``).

:func:`estimate_clock` extends :func:`~jou_lib.pipeline.clock.align.estimate_clock_offset` in four ways:

* **relative motion test**: a signal counts when it moves by :data:`MIN_SNR` times its own noise
  (a robot at 0.05 m/s on a circle moves as clearly as one at 1 m/s), and the offset is found on
  whatever the two motions share — a start, a stop, a turn into a circle;
* **a coarse offset where the clocks share no epoch**: when no offset within ``±search_s`` makes
  the records overlap by ``min_overlap_s`` (mocap stamps from 0, robot stamps at Unix time), the
  search is centred on the difference of the two motions' onsets (:func:`_prior`, :func:`_onset_ns`);
* **the rate**: the record is cut into up to :data:`PARTS` parts, each aligned on its own with a
  HAC precision (:func:`_parts`); a weighted least-squares line through their offsets
  (:func:`_line`) gives the drift. ``rate=None`` (``clock_rate: auto``) fits it — the reference's
  stamps are corrected by the rate and the parts aligned again until the residual drift vanishes
  (:func:`_rate_fitted`) — and reports it in ppm with its standard error; with a given rate (1 by
  default) a drift of more than :data:`DRIFT_SIGMAS` standard errors that moves the offset by more
  than :data:`DRIFT_MIN_SAMPLES` of a sample over the run is an error naming the rate it would take
  (:func:`_rate_given`);
* **a finite precision or nothing**: the final alignment
  (:func:`~jou_lib.pipeline.clock.align.align_signals` on the corrected stamps, jackknife or HAC
  precision) must have one, and what its uncertainty does to a leg's end is bounded
  (:func:`_leg_end_error`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...errors import JouError
from .align import align_signals
from .lines import _line
from .search import DEFAULT_MAX_OFFSET_S, ClockAlignment, ClockSearch
from .signals import _NS, GridSignals, _check_times, _median_period_s, pose_signals

__all__ = [
    "MIN_SNR",
    "PARTS",
    "PART_MIN_S",
    "PART_FALSE_ALIGNMENT",
    "DRIFT_SIGMAS",
    "DRIFT_MIN_SAMPLES",
    "MAX_RATE_ERROR",
    "MAX_CLOCK_ERROR_FRACTION",
    "DEFAULT_LEG_LENGTH_M",
    "MAX_CLOCK_ERROR_RAD",
    "PartOffset",
    "ClockModel",
    "apply_clock",
    "estimate_clock",
]

#: Relative motion test of :func:`estimate_clock`: a signal counts when its spread over the record
#: is at least this many times its own noise level (:attr:`GridSignals.noise`) in both recordings.
#: Five noise levels: a correlation above ≈ 0.98 is then possible, and a still robot's tracker
#: noise (spread ≈ 1 noise level) never passes.
MIN_SNR = 5.0

#: The parts of a run whose offsets show whether the clocks drift (and fit a rate): at most this
#: many, each at least :data:`PART_MIN_S` long.
PARTS = 8
PART_MIN_S = 5.0

#: A part searched narrowly around an offset already established (by the whole record, or by the
#: parts' line) is accepted when its peak's probability of chance (:attr:`ClockSearch.max_false_alignment`)
#: is at most this: the question there is whether the part pins the offset, not whether the two
#: recordings show one motion, and a part of a few seconds' smooth motion has a handful of
#: effective samples; a part that lies off the line is dropped by :func:`_line`. Parts searched with
#: nothing established (the whole record refused) take the search's own, strict, level.
PART_FALSE_ALIGNMENT = 0.05

#: A fixed rate is refused when the parts' offsets drift (their weighted least-squares slope) by more
#: than :data:`DRIFT_SIGMAS` standard errors from it **and** the drift over the run exceeds a quarter
#: of a sample: below that, the wrong rate misplaces no leg end by more than the alignment resolves.
DRIFT_SIGMAS = 4.0
DRIFT_MIN_SAMPLES = 0.25

#: A clock rate further than this from 1 is not a clock (``clock_rate`` and the fit).
MAX_RATE_ERROR = 0.2

#: :func:`estimate_clock` refuses a clock whose 1σ, at its worst along the run, times the robot's
#: 95th-percentile speed misplaces a leg's end by more than this fraction of the leg's length
#: (``legs.length``, d0), or times its 95th-percentile yaw rate turns a leg's heading by more than
#: :data:`MAX_CLOCK_ERROR_RAD`: a heading error ε turns the leg's displacement by ε, moving its end
#: by ε·d0, so 10 mrad is the same 1 % of the leg. Relative to the leg, so that the same limit holds
#: for a slow robot on short legs and a fast one on long legs (5 mm on the 0.5 m legs of a lab
#: robot, 200 mm on the 20 m legs of a car; a wheel odometry's own error over a leg grows with its
#: length). Below it, the summary says how much.
MAX_CLOCK_ERROR_FRACTION = 0.01
MAX_CLOCK_ERROR_RAD = 0.01
#: The leg length (m) :func:`estimate_clock` scales its limit by when none is given: a short leg, a lab
#: robot's, so that a caller that does not say gets the strict limit (5 mm) rather than a lax one.
DEFAULT_LEG_LENGTH_M = 0.5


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
    rate_from : str
        Where a rate that was not fitted comes from: ``'given'`` (the setup, or the caller), or
        ``"the session's"`` (:func:`jou_lib.pipeline.alignment.align_session`).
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
    rate_from: str = "given"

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
            given = "1 (the clocks tick alike)" if self.rate == 1.0 else f"{self.rate:.6f} ({self.rate_from})"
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


def _parts(ref: GridSignals, odo: GridSignals, centre_ns: int, search: ClockSearch, where: str,
           established: bool = True) -> list[PartOffset]:  # fmt: skip
    """Offsets of up to :data:`PARTS` consecutive parts of the odometry's record, each aligned on
    its own (HAC precision) within ``centre_ns ± search.max_offset_s``; parts that do not align (no
    motion in them, a peak that may be chance at the level :data:`PART_FALSE_ALIGNMENT` (``established``) or
    the search's own, no precision) are left out."""
    search_s = search.max_offset_s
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
        alpha = max(PART_FALSE_ALIGNMENT, search.max_false_alignment) if established else search.max_false_alignment
        part = replace(search, min_overlap_s=0.5 * part_s, min_snr=MIN_SNR, precision="hac", objective="compensated",
                       max_false_alignment=alpha)  # fmt: skip
        try:
            al = align_signals(r_part, o_part, part, initial_offset_ns=centre_ns, where=where)
        except JouError:
            continue
        if al.info_time_ns is None:
            continue
        out.append(PartOffset(int(al.info_time_ns - al.offset_ns), int(al.offset_ns), float(al.precision_s), float(al.correlation)))
    return out


#: The fields of a :class:`ClockSearch` that :func:`estimate_clock` sets itself (the half-width from
#: ``search_s``, the relative motion test, the precision and the objective of each alignment).
_SET_BY_ESTIMATE_CLOCK = ("max_offset_s", "min_motion", "min_snr", "precision", "objective")


@dataclass(frozen=True)
class _Run:
    """What one :func:`estimate_clock` call keeps fixed: the reference's stamps and poses, the
    odometry's stamps and signals, the grid period, the search's choices (``max_offset_s`` is
    ``search_s``), the given rate (None: fitted) and the name for errors."""

    tr: NDArray[np.int64]
    pose: NDArray[np.float64]
    to: NDArray[np.int64]
    odo: GridSignals
    h: float
    search: ClockSearch
    rate: float | None
    where: str
    part_weights: str = "precision"

    @property
    def anchor(self) -> int:
        return int(self.tr[0])

    def ref_signals(self, k: float) -> tuple[NDArray[np.int64], GridSignals]:
        """The reference's stamps corrected by ``κ = 1/rate − 1`` about the anchor, and its signals."""
        tr, anchor = self.tr, self.anchor
        t = tr if k == 0.0 else anchor + np.rint((tr - anchor).astype(float) * (1.0 + k)).astype(np.int64)
        return t, pose_signals(t, self.pose, self.h, smooth_s=self.search.smooth_s, where=self.where, squared_speed=True)

    def whole(self, ref: GridSignals, centre: int, half: float) -> ClockAlignment:
        """The whole record aligned within ``centre ± half`` (relative motion test, compensated objective)."""
        search = replace(self.search, max_offset_s=half, min_snr=MIN_SNR, objective="compensated")
        return align_signals(ref, self.odo, search, initial_offset_ns=centre, where=self.where)

    def parts_at(self, ref: GridSignals, centre: int, half: float, established: bool = True) -> list[PartOffset]:
        """The parts' offsets within ``centre ± half`` (:func:`_parts`; ``established``: ``centre`` is an
        accepted offset, :data:`PART_FALSE_ALIGNMENT`)."""
        return _parts(ref, self.odo, centre, replace(self.search, max_offset_s=half), self.where, established)

    def drift_of(self, parts: list[PartOffset]) -> tuple[float, float, list[PartOffset]] | None:
        """The parts' drift (slope of their offsets), its 1σ and the parts used (None: no line)."""
        fit = _line(parts, self.anchor, 2 * self.h, self.part_weights)
        return None if fit is None else (fit[1], fit[3], fit[4])

    def drift_error(self, parts: list[PartOffset]) -> JouError | None:
        """The error of a drift beyond the given rate (None: no such drift)."""
        rate, h, where = self.rate, self.h, self.where
        res = self.drift_of(parts)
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


class _Clock(NamedTuple):
    """The clock found: the final alignment, the parts, their drift, the rate and the offset's 1σ."""

    al: ClockAlignment
    parts: list[PartOffset]
    drift: float
    drift_sd: float
    sd_rate: float
    off_sd: float  # at the alignment's information time
    worst_sd: float  # at its worst along the run
    rate_out: float
    advice: str  # what to give instead when the clock is refused


def _prior(run: _Run, ref: GridSignals, t_k: NDArray[np.int64]) -> tuple[int, str]:
    """Where the search is centred: 0 on a shared epoch, else the difference of the motions' onsets."""
    where, search_s = run.where, run.search.max_offset_s
    odo_span = (int(run.to[0]), int(run.to[-1]))
    if _best_overlap_s((int(t_k[0]), int(t_k[-1])), odo_span, 0, search_s) >= run.search.min_overlap_s:
        return 0, "shared epoch"
    names = [k for k in ref.values if k in run.odo.values]
    on_r, on_o = _onset_ns(ref, names, MIN_SNR), _onset_ns(run.odo, names, MIN_SNR)
    if on_r is None or on_o is None:
        raise JouError(where, "the clocks share no epoch (their stamps are far apart) and the "
                              f"{'reference' if on_r is None else 'odometry'} shows no onset of motion to "
                              "start the search from: give the clock offset in seconds")  # fmt: skip
    return int(on_o - on_r), "motion onset"


def _rate_fitted(run: _Run, ref: GridSignals, prior: int) -> _Clock:
    """``clock_rate: auto``: the reference's stamps corrected by the rate of the parts' line, and the
    parts aligned again, until the residual drift vanishes; then the whole record on the corrected stamps."""
    where, h, anchor, search_s = run.where, run.h, run.anchor, run.search.max_offset_s
    narrow = max(0.5, 20 * h)  # s: the parts' search around the current model
    span_s = (int(run.tr[-1]) - int(run.tr[0])) * 1e-9
    kappa = 0.0
    # start: the whole record at rate 1 (a drift smears its peak but leaves it near the middle's
    # offset), the parts searched wide enough for a ±6 % rate; then around the line each time
    first_err = None
    try:
        centre, half = run.whole(ref, prior, search_s).offset_ns, min(search_s, max(1.0, 0.03 * span_s))
    except JouError as err:
        centre, half, first_err = prior, search_s, err
    fitted_sd = math.nan
    for i in range(8):
        fit = _line(run.parts_at(ref, centre, half, established=first_err is None or i > 0), anchor, 2 * h, run.part_weights)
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
        _, ref = run.ref_signals(kappa)
        if abs(dk) < 0.1 * fitted_sd or abs(dk) * span_s < 0.01 * h:  # converged: well within the precision
            break
    al = run.whole(ref, centre, narrow)
    res = run.drift_of(parts := run.parts_at(ref, al.offset_ns, narrow))
    drift, drift_sd = (res[0], res[1]) if res else (math.nan, math.nan)
    sd_rate = fitted_sd / (1.0 + kappa) ** 2
    t_info = ((al.info_time_ns if al.info_time_ns is not None else anchor) - al.offset_ns - anchor) * 1e-9
    off_sd = math.sqrt(al.precision_s**2 + (fitted_sd * t_info) ** 2)
    worst_sd = math.sqrt(al.precision_s**2 + (fitted_sd * max(abs(t_info), abs(span_s - t_info))) ** 2)
    rate_out = 1.0 / (1.0 + kappa)
    return _Clock(al, parts, drift, drift_sd, sd_rate, off_sd, worst_sd, rate_out, "give reference.clock_rate (1 if the clocks tick alike)")


def _rate_given(run: _Run, ref: GridSignals, prior: int) -> _Clock:
    """A given rate: the whole record aligned, and the parts' drift checked against the rate."""
    narrow = max(0.5, 20 * run.h)  # s: the parts' search around the current model
    try:
        al = run.whole(ref, prior, run.search.max_offset_s)
    except JouError as err:
        # a drift smears the whole record's correlation: say so if the parts show it
        raise (run.drift_error(run.parts_at(ref, prior, run.search.max_offset_s, established=False)) or err) from None
    parts = run.parts_at(ref, al.offset_ns, narrow)
    res = run.drift_of(parts)
    drift, drift_sd = (res[0], res[1]) if res else (math.nan, math.nan)
    if (err := run.drift_error(parts)) is not None:
        raise err
    assert run.rate is not None
    return _Clock(al, parts, drift, drift_sd, math.nan, al.precision_s, al.precision_s, float(run.rate),
                  "give reference.clock_offset in seconds")  # fmt: skip


def _leg_end_error(odo: GridSignals, worst_sd: float, advice: str, where: str, leg_length_m: float | None) -> tuple[float, float]:
    """What the clock's uncertainty does to a leg's end, (m, rad): the robot's fast motion (its
    95th-percentile speed and yaw rate) times it; a JouError, saying so as a share of the leg, beyond
    :data:`MAX_CLOCK_ERROR_FRACTION` of ``leg_length_m`` or :data:`MAX_CLOCK_ERROR_RAD` (None: not judged)."""
    v95 = float(np.percentile(np.sqrt(np.maximum(odo.values["speed2"][odo.valid], 0.0)), 95)) if odo.valid.any() else 0.0
    w95 = float(np.percentile(np.abs(odo.values["yaw_rate"][odo.valid]), 95)) if odo.valid.any() else 0.0
    if leg_length_m is None:
        return v95 * worst_sd, w95 * worst_sd
    max_m = MAX_CLOCK_ERROR_FRACTION * leg_length_m
    if not (math.isfinite(worst_sd) and v95 * worst_sd <= max_m and w95 * worst_sd <= MAX_CLOCK_ERROR_RAD):
        need = min(max_m / v95 if v95 > 0 else math.inf, MAX_CLOCK_ERROR_RAD / w95 if w95 > 0 else math.inf)
        share = 100 * v95 * worst_sd / leg_length_m
        raise JouError(where, f"the motion pins the clock only to ±{worst_sd * 1e3:.0f} ms along the run: at the robot's "
                              f"{v95:.2f} m/s and {w95:.2f} rad/s that misplaces a leg's end by up to {v95 * worst_sd * 1e3:.1f} mm "
                              f"({share:.2g} % of a {leg_length_m:g} m leg) and turns its heading by {w95 * worst_sd * 1e3:.1f} mrad "
                              f"(limits {100 * MAX_CLOCK_ERROR_FRACTION:g} % of legs.length, {max_m * 1e3:g} mm, and "
                              f"{MAX_CLOCK_ERROR_RAD * 1e3:g} mrad, which need ±{need * 1e3:.1f} ms): {advice}")  # fmt: skip
    return v95 * worst_sd, w95 * worst_sd


def _estimate_clock_search(search: ClockSearch | None, search_s: float) -> ClockSearch:
    """The search's choices with ``max_offset_s = search_s``; a ValueError for a choice :func:`estimate_clock` sets itself."""
    base, default = (ClockSearch() if search is None else search), ClockSearch()
    fixed = [f for f in _SET_BY_ESTIMATE_CLOCK if getattr(base, f) != getattr(default, f)]
    if fixed:
        raise ValueError(f"estimate_clock sets {', '.join(fixed)} of the search itself (the half-width is search_s)")
    return replace(base, max_offset_s=search_s)


def estimate_clock(
    ref_t_ns: ArrayLike,
    ref_pose: ArrayLike,
    odo_t_ns: ArrayLike,
    odo_pose: ArrayLike,
    *,
    rate: float | None = 1.0,
    search_s: float = DEFAULT_MAX_OFFSET_S,
    search: ClockSearch | None = None,
    where: str = "reference",
    leg_length_m: float | None = DEFAULT_LEG_LENGTH_M,
    part_weights: str = "precision",
) -> ClockModel:
    """A reference's clock on the odometry's, from the motion: offset, and the rate (fitted or checked).

    The pipeline's ``clock_offset: auto`` (SPEC §5); how it extends
    :func:`~jou_lib.pipeline.clock.align.estimate_clock_offset` (relative motion test, a coarse
    offset from the onsets, the rate from parts of the run, a finite precision or nothing): this
    module's docstring.

    Parameters
    ----------
    ref_t_ns, ref_pose, odo_t_ns, odo_pose
        As in :func:`~jou_lib.pipeline.clock.align.estimate_clock_offset` (the reference on its own clock).
    rate : float or None
        The reference's clock rate relative to the odometry's, or None to fit it.
    search_s : float
        Half-width (s) of the search around 0, or around the onsets' difference (``reference.clock_search``).
    search : ClockSearch, optional
        Its ``weights``, ``min_overlap_s``, ``max_false_alignment`` and ``smooth_s`` (default
        ``ClockSearch()``); the half-width, the motion test, the precision and the objective are
        set here (a ValueError if the search sets them).
    where : str
        Names the reference in errors and in the summary.
    leg_length_m : float or None
        The legs' length (``legs.length``, d0) the clock's precision is judged against
        (:data:`MAX_CLOCK_ERROR_FRACTION`; default :data:`DEFAULT_LEG_LENGTH_M`); None: not judged (a
        clock that serves an estimate whose precision carries the clock's, not the legs).
    part_weights : {'precision', 'equal'}
        How the line through the parts' offsets (the rate, the drift test) weighs them: by their own
        HAC precisions, or alike with its precision from their scatter (:func:`_line_equal`; a position
        reference's heavily smoothed speed, whose parts' HAC precisions do not hold).

    Returns
    -------
    ClockModel

    Raises
    ------
    JouError
        One line naming ``where``: no motion to align on, no agreement, too little overlap, the best
        offset at the edge of the search, no finite precision, a precision that misplaces a leg's
        end by more than the limits (saying by how much, as a share of the leg), a drift beyond a
        given rate, too few parts with motion to fit a rate; each says what to give instead.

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
    base = _estimate_clock_search(search, search_s)
    if leg_length_m is not None and not (math.isfinite(leg_length_m) and leg_length_m > 0):
        raise ValueError(f"leg_length_m {leg_length_m!r}: must be a positive length (m)")
    R = np.asarray(ref_pose, dtype=float)
    O = np.asarray(odo_pose, dtype=float)
    tr = _check_times(ref_t_ns, len(R), where, "reference poses")
    to = _check_times(odo_t_ns, len(O), where, "odometry poses")
    if rate is not None and not (math.isfinite(rate) and abs(rate - 1.0) <= MAX_RATE_ERROR):
        raise JouError(where, f"clock rate {rate!r}: must lie within 1 ± {MAX_RATE_ERROR:g}")
    h = max(_median_period_s(tr), _median_period_s(to))
    odo = pose_signals(to, O, h, smooth_s=base.smooth_s, where=where, squared_speed=True)
    if part_weights not in ("precision", "equal"):
        raise ValueError(f"part_weights must be 'precision' or 'equal', got {part_weights!r}")
    run = _Run(tr, R, to, odo, h, base, rate, where, part_weights)
    t_k, ref = run.ref_signals(0.0 if rate is None else 1.0 / rate - 1.0)
    prior, prior_from = _prior(run, ref, t_k)
    c = _rate_fitted(run, ref, prior) if rate is None else _rate_given(run, ref, prior)
    leg_end_error = _leg_end_error(odo, c.worst_sd, c.advice, where, leg_length_m)
    drift, drift_sd = c.drift, c.drift_sd
    offset_at_anchor = int(c.al.offset_ns)  # the corrected stamps keep the anchor: the offset there
    return ClockModel(
        offset_ns=offset_at_anchor, rate=float(c.rate_out), anchor_ns=run.anchor, offset_precision_s=float(c.off_sd),
        rate_precision=float(c.sd_rate), rate_fitted=rate is None,
        drift_ppm=float(drift * 1e6) if math.isfinite(drift) else math.nan,
        drift_sd_ppm=float(drift_sd * 1e6) if math.isfinite(drift_sd) else math.nan,
        parts=tuple(c.parts), alignment=c.al, prior_ns=int(prior), prior_from=prior_from, where=where,
        leg_end_error=leg_end_error,
    )  # fmt: skip
