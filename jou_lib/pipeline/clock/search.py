"""The clock search's choices (:class:`ClockSearch`, with their defaults) and its result (:class:`ClockAlignment`).

Pure data: the search itself is :func:`jou_lib.pipeline.clock.align.align_signals`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from .signals import DEFAULT_SMOOTH_S

__all__ = [
    "DEFAULT_WEIGHTS",
    "MIN_MOTION",
    "DEFAULT_MAX_OFFSET_S",
    "DEFAULT_MIN_OVERLAP_S",
    "DEFAULT_MAX_FALSE_ALIGNMENT",
    "FINE_HALF_WIDTH",
    "JACKKNIFE_BLOCKS",
    "ClockSearch",
    "SignalAgreement",
    "ClockAlignment",
]

#: Default weights of the signals in the combined correlation: yaw rate is the same for every
#: point of a rigid body, the speed of a body off the rotation centre is not (module docstring).
DEFAULT_WEIGHTS: dict[str, float] = {"yaw_rate": 2.0, "speed": 1.0}

#: A signal whose spread (standard deviation over the record) is below this shows no motion and is
#: not used (rad/s for yaw rate, m/s for speed). Chosen above the spread that mm / mrad tracker
#: noise gives after the default smoothing (≈ 0.01 rad/s, ≈ 0.005 m/s) and far below a driven
#: robot's (≈ 0.2–1 rad/s, ≈ 0.1–0.3 m/s).
MIN_MOTION: dict[str, float] = {"yaw_rate": 0.05, "speed": 0.02}

#: Half-width (s) of the search around the prior: the setup's default of ``reference.clock_search``
#: (:class:`jou_lib.io.setup.PoseReference`, SPEC §5).
DEFAULT_MAX_OFFSET_S = 5.0
DEFAULT_MIN_OVERLAP_S = 10.0
#: The largest probability, under the null of two unrelated motions, of a peak as significant as the
#: one found anywhere in the search (:func:`~jou_lib.pipeline.clock.align._significance`): above it the
#: two motions are taken not to be shown the same. One false alignment in a thousand searches (about
#: z ≥ 4 for a search of ±5 s). The probability is approximate (Bartlett's n_eff from sample
#: autocorrelations, Davies' bound for the search): on pairs of unrelated smooth random signals the
#: share of searches below a level is within about twice the level (tests/test_clock_significance.py).
DEFAULT_MAX_FALSE_ALIGNMENT = 1e-3

#: Half-width of the fine search around the coarse peak, in grid samples: wide enough for a
#: signal whose own peak lies a sample or two from the combined one, narrow enough that the
#: correlation (smoothed over ``smooth_s``) has one maximum inside.
FINE_HALF_WIDTH = 3

#: Blocks of the delete-a-block jackknife that gives the precision of the offset.
JACKKNIFE_BLOCKS = 8


@dataclass(frozen=True)
class ClockSearch:
    """The choices of one clock search (:func:`~jou_lib.pipeline.clock.align.align_signals`), with their defaults.

    The defaults are the setup's where the setup has the key: ``max_offset_s`` is
    ``reference.clock_search`` (SPEC §5, default 5 s, :class:`jou_lib.io.setup.PoseReference`); the
    setup has no key for the others, whose defaults are this module's constants.

    Attributes
    ----------
    weights : mapping, optional
        Weight per signal in the combined correlation (default :data:`DEFAULT_WEIGHTS`; a signal
        absent from it gets weight 1).
    max_offset_s : float
        Half-width of the search around the prior offset (s).
    min_overlap_s : float
        Lags whose overlap of valid data is shorter than this are not considered (s).
    max_false_alignment : float
        The peak is accepted when the probability that two unrelated motions give one as significant
        somewhere in the search is at most this (Fisher's z of each signal's correlation with Bartlett's
        effective sample size, Davies' bound for the lags searched, the union bound over the signals:
        :func:`~jou_lib.pipeline.clock.align._significance`). It replaces a fixed least correlation
        (0.7 before): a noisy reference's correlation is low however well it aligns, and a short
        record's can be high by chance; the precision is tested as well (finite here, and what it does
        to a leg's end in :func:`~jou_lib.pipeline.clock.model.estimate_clock`).
    min_motion : mapping, optional
        Spread below which a signal shows no motion (absolute; default :data:`MIN_MOTION` when
        ``min_snr`` is None, none otherwise).
    smooth_s : float
        The smoothing window the signals were made with (s): the runner-up must lie further away.
    min_snr : float, optional
        Relative motion test: a signal is used when its spread is at least ``min_snr`` times its
        noise level (:attr:`~jou_lib.pipeline.clock.signals.GridSignals.noise`) in both recordings, so
        that a slow robot's motion counts as much as a fast one's
        (:data:`~jou_lib.pipeline.clock.model.MIN_SNR` in :func:`~jou_lib.pipeline.clock.model.estimate_clock`).
    precision : {'jackknife', 'hac'}
        How the precision is estimated: the delete-a-block jackknife (:mod:`jou_lib.pipeline.clock`),
        with the HAC sandwich (:func:`~jou_lib.pipeline.clock.correlation._hac`) where no signal has a
        jackknife precision (a record whose motion changes in one or two places only: deleting that
        block leaves nothing to align on); or the HAC sandwich alone (cheaper; what the parts of a run
        in :func:`~jou_lib.pipeline.clock.model.estimate_clock` use).
    objective : {'pearson', 'compensated'}
        What the fine stage maximises (:class:`~jou_lib.pipeline.clock.correlation._Fine`): Pearson's
        correlation, or the correlation with the reference's variance taken at whole-sample shifts,
        which has no half-sample bias on a noisy reference (what
        :func:`~jou_lib.pipeline.clock.model.estimate_clock` uses).
    jackknife_t : bool
        Widen the jackknife's 1σ of the offset by Student's coverage factor ``t(0.975, K − 1) / z(0.975)``
        (K = :data:`JACKKNIFE_BLOCKS`): a delete-a-block jackknife's standard error has K − 1 degrees of
        freedom, and its interval is Student's t (Tukey 1958, *Ann. Math. Statist.* 29, 614; Efron &
        Tibshirani 1993, *An Introduction to the Bootstrap*, §11.5), so that ±1.96 of the widened 1σ
        holds 95 %. Where a few of the blocks carry the motion the record aligns on (a 10 Hz GNSS speed
        smoothed over 1–2 s, a few starts and stops per block), the jackknife's z-scores have the t's
        tails (rms 1.20, 87 % in ±1.96 on simulated RTK runs; benchmarks/coverage_positions.py); on
        motion capture it is already conservative (rms 0.91, benchmarks/coverage_sessions.py), and off.

    Examples
    --------
    >>> from dataclasses import replace
    >>> s = ClockSearch()
    >>> s.max_offset_s, s.min_overlap_s, s.max_false_alignment, s.precision
    (5.0, 10.0, 0.001, 'jackknife')
    >>> replace(s, max_offset_s=10.0).max_offset_s
    10.0
    """

    weights: Mapping[str, float] | None = None
    max_offset_s: float = DEFAULT_MAX_OFFSET_S
    min_overlap_s: float = DEFAULT_MIN_OVERLAP_S
    max_false_alignment: float = DEFAULT_MAX_FALSE_ALIGNMENT
    min_motion: Mapping[str, float] | None = None
    smooth_s: float = DEFAULT_SMOOTH_S
    min_snr: float | None = None
    precision: str = "jackknife"
    objective: str = "pearson"
    jackknife_t: bool = False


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
        a wheel odometry turning 5 % too much gives 1.05 for ``yaw_rate``); ``nan`` where the
        reference's signal does not vary over the compared points, or by rounding only (a steady
        turn on the spot in a noise-free record): there the slope is not determined.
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
        How :attr:`precision_s` was estimated (``hac``: the sandwich of
        :func:`~jou_lib.pipeline.clock.correlation._hac`, used where the jackknife has no block
        estimate, or asked for).
    info_time_ns : int or None
        The odometry-clock time at which the offset is determined: the mean time of the comparison
        points weighted by their information (the squared slope of the signal), e.g. the moment a
        robot that drives at a constant speed starts and stops.
    peak_z : float
        Fisher's z of the most significant signal's correlation at the offset, over its effective
        sample size (Bartlett; :func:`~jou_lib.pipeline.clock.align._significance`).
    false_alignment_p : float
        Upper bound of the probability that two unrelated motions give a peak as significant anywhere
        in the search (Davies' bound over the lags, the union bound over the signals); at most
        :attr:`ClockSearch.max_false_alignment` for an accepted offset.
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
    peak_z: float = math.nan
    false_alignment_p: float = math.nan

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
