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
   the reported correlation;
5. acceptance, by the statistics of the peak, not a fixed correlation: each signal's correlation at
   the offset is tested against the null of two unrelated motions — Fisher's z with Bartlett's
   effective sample size from both signals' autocorrelations (smooth motion has far fewer
   independent samples than grid points) — and the search's best of many lags and signals is
   allowed for by Davies' bound (Rice's count of the null correlation's upcrossings over the lags
   searched) and the union bound over the signals; the peak is accepted when a false alignment as significant has a
   probability of at most ``max_false_alignment`` (:class:`ClockSearch`, 0.001). A noisy reference
   (a 10 Hz GNSS whose heading is its course over ground) then aligns on the signal it carries well
   (its speed profile), however low the noisy signal's correlation. Every signal that moves in
   both recordings must still correlate positively at the offset (one-sided, :data:`SIGNAL_ALPHA`):
   a heading that agrees with positions that do not is no rigid motion. The offset must also have
   a finite precision, and :func:`estimate_clock` bounds what that precision does to a leg's end.

Limits: a motion that repeats itself (the same loop driven twice) has several peaks — the
runner-up is reported; a systematic lag between the signals (wheels that slip as the robot
accelerates) is not noise and is not in the precision: compare the signals' own offsets.

Pearson's correlation is insensitive to a scale error of either signal (wheel odometry turning
5 % too much, a speed scale): only the shape of the motion in time matters.

Everything here is pure numpy/scipy, no I/O. Times are int64 ns at the boundary; poses are
``(n, 3)`` arrays ``[x, y, yaw]`` in m, m, rad.

The package, stage by stage (every name below is importable from :mod:`jou_lib.pipeline.clock`):

:mod:`~jou_lib.pipeline.clock.signals`
    step 1: :class:`GridSignals`, :func:`pose_signals`, :func:`rate_signals`, :func:`noise_sd`;
:mod:`~jou_lib.pipeline.clock.search`
    the search's choices :class:`ClockSearch` (with the setup's defaults) and its result
    :class:`ClockAlignment`, :class:`SignalAgreement`;
:mod:`~jou_lib.pipeline.clock.correlation`
    the correlations of steps 2–3, the precisions of step 4 and the effective sample size of
    step 5 (package-private);
:mod:`~jou_lib.pipeline.clock.align`
    the search itself, :func:`align_signals` (steps 2–4 and the acceptance checks), and
    :func:`estimate_clock_offset` for two pose tracks;
:mod:`~jou_lib.pipeline.clock.model`
    a linear clock from parts of the run: :func:`estimate_clock`, :class:`ClockModel`,
    :func:`apply_clock`;
:mod:`~jou_lib.pipeline.clock.lines`
    the lines through the parts' offsets (the drift, the rate) and :func:`common_rate`, one rate
    through several runs' parts.

Each module reads its own constants (``MIN_SNR`` in ``model``, ``MIN_MOTION`` in ``search``, …):
to change one for a test, patch it in the module that defines it.
"""

from __future__ import annotations

from .align import SIGNAL_ALPHA, align_signals, estimate_clock_offset
from .model import (
    DRIFT_MIN_SAMPLES,
    DRIFT_SIGMAS,
    DEFAULT_LEG_LENGTH_M,
    MAX_CLOCK_ERROR_FRACTION,
    MAX_CLOCK_ERROR_RAD,
    MAX_RATE_ERROR,
    MIN_SNR,
    PART_FALSE_ALIGNMENT,
    PART_MIN_S,
    PARTS,
    ClockModel,
    PartOffset,
    apply_clock,
    estimate_clock,
)
from .lines import common_rate
from .search import (
    DEFAULT_MAX_OFFSET_S,
    DEFAULT_MAX_FALSE_ALIGNMENT,
    DEFAULT_MIN_OVERLAP_S,
    DEFAULT_WEIGHTS,
    FINE_HALF_WIDTH,
    JACKKNIFE_BLOCKS,
    MIN_MOTION,
    ClockAlignment,
    ClockSearch,
    SignalAgreement,
)
from .signals import DEFAULT_SMOOTH_S, SIGNALS, GridSignals, noise_sd, pose_signals, rate_signals, smoothing_for_noise

__all__ = [
    "SIGNALS",
    "smoothing_for_noise",
    "DEFAULT_WEIGHTS",
    "MIN_MOTION",
    "DEFAULT_MAX_OFFSET_S",
    "DEFAULT_MIN_OVERLAP_S",
    "DEFAULT_MAX_FALSE_ALIGNMENT",
    "SIGNAL_ALPHA",
    "DEFAULT_SMOOTH_S",
    "FINE_HALF_WIDTH",
    "JACKKNIFE_BLOCKS",
    "GridSignals",
    "SignalAgreement",
    "ClockAlignment",
    "ClockSearch",
    "pose_signals",
    "rate_signals",
    "align_signals",
    "estimate_clock_offset",
    "MIN_SNR",
    "PartOffset",
    "ClockModel",
    "apply_clock",
    "common_rate",
    "noise_sd",
    "estimate_clock",
    "PARTS",
    "PART_MIN_S",
    "PART_FALSE_ALIGNMENT",
    "DRIFT_SIGMAS",
    "DRIFT_MIN_SAMPLES",
    "MAX_RATE_ERROR",
    "DEFAULT_LEG_LENGTH_M",
    "MAX_CLOCK_ERROR_FRACTION",
    "MAX_CLOCK_ERROR_RAD",
]
