"""The fourth stage: the reference on the odometry's clock, in base_link — a :class:`ReferenceTrack`.

:func:`aligned_track` applies an :class:`jou_lib.pipeline.alignment.Alignment` to a recording's cleaned
reference: each part's stamps put on the odometry's clock, base_link = body · body_in_base⁻¹, the parts
joined (no leg across a join), the reference's own position noise measured (third differences,
:func:`jou_lib.pipeline.clock.noise_sd`), and from it the chords its path is measured over
(:data:`CHORD_NOISE_FACTOR`, :func:`path_length`), the path's smoothing (:data:`PATH_NOISE_M`) and its
gaps while moving. A triplet reference gives the pose of the triplet frame per measurement, (4.47)–(4.50)
(the position reflector's xy, the heading from the rear to the front reflector), with the layout's side
chosen and every unusable triplet's reason. :func:`reference_track` runs the stages up to here for one
bag; :func:`reference_path` is the path a distance split cuts along. The next stage cuts the legs
(:mod:`jou_lib.pipeline.legs`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..core.geometry import layout_mismatch, pair_distances, pose_from_triplet, se2, triplet_problem
from ..io.setup import PositionReference, Setup, TripletReference, as_setup
from .alignment import Alignment, align, base_from_body, heading_half_window_m, odometry_times, point_track
from .alignment.positions import clock_modes
from .recording import GAP_MOVE_M, GAP_S, Recording, gaps_while_moving, median_period_ns, read_recording

__all__ = ["ReferenceTrack", "aligned_track", "reference_track", "reference_path", "path_length", "CHORD_NOISE_FACTOR"]


def _triplets(df: pd.DataFrame) -> tuple[NDArray[np.float64], list[str | None]]:
    """(k, 3, 3) triplets of the Leica table and, per message, why it is unusable (or None)."""
    n = len(df)
    if n == 0:
        return np.zeros((0, 3, 3)), []

    def col(name: str) -> NDArray[np.float64]:  # fewer than 3 poses: NaN, a degenerate triplet
        return df[name].to_numpy(float) if name in df.columns else np.full(n, np.nan)

    r = np.stack([np.column_stack([col(f"{c}{i}") for c in "xyz"]) for i in (1, 2, 3)], axis=1)
    extra = [c for c in df.columns if c[:1] in "xyz" and c[1:].isdigit() and int(c[1:]) > 3]
    extra_set = df[extra].notna().any(axis=1).to_numpy() if extra else np.zeros(n, bool)
    problems = []
    for k in range(n):
        if extra_set[k]:
            problems.append("the message has more than the 3 reflectors of a triplet")
        else:
            problems.append(triplet_problem(r[k]))
    return r, problems


class ReferenceTrack(NamedTuple):
    """A bag's reference samples: times on the odometry's clock, poses, and what is wrong with each.

    For triplets ``T`` is the triplet frame in L (4.47)–(4.50) and ``t_ns`` the receive times; for
    a pose reference ``T`` is base_link in the reference's world frame and ``t_ns`` the stamps on the
    odometry's clock (sorted, cleaned). ``problems[k]`` is None for a usable sample, else ``(kind,
    text)`` with kind ``'degenerate'`` or ``'layout'``. ``notes`` report the clock, the body, the
    noise and every fault found. The fields after ``notes`` are a pose reference's (their defaults
    for triplets): the breaks no leg may cross, the odometries' span, the chord spacing, the offset
    at the first stamp, the clock models, the body pose used and its undetermined components, the
    body estimate, the position noise and the path's smoothing.
    """

    t_ns: NDArray[np.int64]
    T: NDArray[np.float64]  # (n, 3, 3), NaN where unusable
    problems: list[tuple[str, str] | None]
    by_receive_time: bool
    side: str  # the triplet side the samples matched ('' for pose references)
    notes: list[str]
    # pose references only (defaults for triplets):
    breaks: tuple[tuple[int, int, str], ...] = ()  # (t0, t1, why) on the odometry's clock: no leg across
    cover: tuple[int, int] | None = None  # the odometries' common span (odometry clock): legs inside it
    step_m: float = 0.0  # the path is accumulated over chords of at least this (m), see path_length
    clock_offset_ns: int | None = None  # the offset applied at the reference's first stamp
    clocks: tuple = ()  # the ClockModel of each part with clock_offset: auto
    body: tuple[float, float, float] | None = None  # body_in_base used
    undetermined: tuple[str, ...] = ()  # components of body_in_base the motion did not determine
    body_fit: object = None  # body_in_base auto: the BodyOffset estimate (jou_lib.pipeline.body_offset)
    noise_m: float = 0.0  # the reference's position noise (1σ per axis, m; :func:`jou_lib.pipeline.clock.noise_sd`)
    smooth_n: int = 1  # samples of the path's smoothing (reference_path), 1: none
    path_noise_m: float = 0.0  # the noise left on the smoothed positions (m)
    heading_sd: NDArray[np.float64] | None = None  # a position reference: 1σ (rad) of each sample's reconstructed heading
    odometry_path: tuple | None = None  # a position reference: (path, signed path) (m) at each sample, the legs' cut (reference_path)


def _triplet_reference(df: pd.DataFrame, ref: TripletReference, side: str | None, where: str) -> ReferenceTrack:
    r, degenerate = _triplets(df)
    n = len(r)
    problems: list[tuple[str, str] | None] = [("degenerate", d) if d else None for d in degenerate]
    sides = [side] if side else list(ref.reflectors)
    chosen = side or ""
    ok = [k for k in range(n) if problems[k] is None]
    if ok:
        # the side whose layout the usable triplets match best (a baglist names it; a bag alone does not)
        mism = {s: np.array([layout_mismatch(r[k], ref.triplet(s)) for k in ok]) for s in sides}
        best = min(sides, key=lambda s: float(np.median(mism[s])))
        if side is None:
            others = [s for s in sides if s != best and np.allclose(pair_distances(ref.triplet(s)), pair_distances(ref.triplet(best)))]
            chosen = "" if others else best  # a symmetric robot: the distances cannot tell the sides
        for k, m in zip(ok, mism[best]):
            if m > ref.layout_tolerance:
                problems[k] = ("layout", f"its reflector distances differ from the setup's {best} triplet by up to "
                                         f"{m * 1e3:.1f} mm (layout_tolerance {ref.layout_tolerance * 1e3:g} mm)")  # fmt: skip
    T = np.full((n, 3, 3), np.nan)
    usable = [k for k in range(n) if problems[k] is None]
    if usable:
        T[usable] = pose_from_triplet(r[usable])  # (4.47)–(4.50)
    return ReferenceTrack(df["time_ns"].to_numpy(np.int64), T, problems, True, chosen, [])



def aligned_track(recording: Recording, alignment: Alignment | None, setup: Setup, *, side: str | None = None) -> ReferenceTrack:
    """A recording's reference samples on the odometry's clock (module docstring; :class:`ReferenceTrack`).

    ``alignment``: a pose reference's (:func:`jou_lib.pipeline.alignment.align`), None for triplets;
    ``side``: triplets, the side facing the tracker (None: the side whose layout the triplets match).
    """
    ref = setup.reference
    if recording.triplets is not None:
        return _triplet_reference(recording.triplets, ref, side, recording.bag.name)
    streams = recording.streams
    positions = isinstance(ref, PositionReference)
    notes = list(streams.notes) + list(alignment.notes)
    breaks = list(streams.breaks)
    ts, Ts, first_offset, modes = [], [], None, []
    for k, ((t, pose), model) in enumerate(zip(alignment.parts, alignment.clocks)):
        tm = odometry_times(model, t, setup, streams.where)
        modes.append(clock_modes(model, tm, f"part {k}") if positions else {})
        if first_offset is None:
            first_offset = int(tm[0] - t[0])
        if k:  # no leg across the join of two parts
            breaks.append((int(ts[-1][-1]), int(tm[0]), f"the reference's clock step between parts {k} and {k + 1}"))
        ts.append(tm)
        Ts.append(pose if positions else base_from_body(pose, alignment.body_in_base))
    t_all = np.concatenate(ts)
    base_all = np.concatenate(Ts)
    order = np.argsort(t_all, kind="stable")
    t_all, base_all = t_all[order], base_all[order]
    keep = np.concatenate([[True], np.diff(t_all) > 0])  # parts that overlap once on the odometry's clock
    t_all, base_all = t_all[keep], base_all[keep]
    sigma, smooth_n, sigma_s, step = _path_noise(t_all, base_all, Ts, setup, streams.where, notes)
    heading_sd = odometry_path = None
    if positions:  # the point's track → base_link's poses, the heading from the odometry's shape
        names = dict.fromkeys(n for m in modes for n in m)  # each part's clock modes over every sample, in t_all's order
        clock = {n: np.concatenate([m.get(n, np.zeros(len(t))) for m, t in zip(modes, ts)])[order][keep] for n in names}
        base_all, heading_sd, odometry_path = _position_poses(t_all, base_all[:, :2], recording, alignment, setup, (sigma, step),
                                                              notes, clock)  # fmt: skip
    for t0, t1, why in gaps_while_moving(t_all, base_all, max(step, GAP_MOVE_M), f"the reference ({streams.source})"):
        breaks.append((t0, t1, why))
    T = se2(base_all[:, 0], base_all[:, 1], base_all[:, 2])
    return ReferenceTrack(t_all, T, [None] * len(t_all), False, "", notes, tuple(sorted(breaks)), streams.cover, float(step),
                          first_offset, tuple(c for c in alignment.clocks if c is not None), alignment.body_in_base,
                          alignment.undetermined, alignment.body_fit, sigma, smooth_n, sigma_s, heading_sd, odometry_path)  # fmt: skip


def _position_poses(t: NDArray[np.int64], xy: NDArray[np.float64], recording: Recording, alignment: Alignment, setup: Setup,
                    noise: tuple[float, float], notes: list[str], clock: dict[str, NDArray[np.float64]] | None = None
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple]:  # fmt: skip
    """base_link's [x, y, θ] at a position reference's samples, each heading's 1σ (rad), and the path the
    legs are cut on. The heading: the odometry's rotated by the rigid fit of its track of the point
    onto the reference's over the heading window (:func:`jou_lib.core.heading.windowed_rotation`), the
    point's lever then taken off; its 1σ the fit's, with the shares of the point's and the clock's errors
    (:func:`_heading_shares`; ``clock``: the clock's error modes at the samples,
    :func:`jou_lib.pipeline.alignment.positions.clock_modes`). The path: the odometry's own with its shape
    error out (path and signed path, m, at each sample): a path of the noisy positions would end each leg
    at the first sample whose noise carries it past the length, a selection that lengthens every leg by a
    share of the noise. Samples outside the odometry's span get NaN (unusable); ``noise``: (σ, chord step)
    of the reference's positions."""
    from ..core.heading import reintegrate, windowed_rotation

    o_t, o_pose, _ = recording.streams.odometry["filtered"]
    o_pose = reintegrate(o_pose, *alignment.body_fit.shape)  # its shape error out: the windows' shape is then the truth's
    inside = (t >= o_t[0]) & (t <= o_t[-1])
    odo = np.column_stack([np.interp(t, o_t, o_pose[:, k]) for k in range(3)])
    point = alignment.body_in_base[:2]
    q = point_track(odo, point)
    sigma, step = noise
    half = heading_half_window_m(setup)
    path = path_length(xy, step)
    fit = windowed_rotation(path, q[:, :2], xy, half, sigma)
    theta = odo[:, 2] + fit.phi_rad
    c, s_ = np.cos(theta), np.sin(theta)
    base = np.column_stack([xy[:, 0] - c * point[0] + s_ * point[1], xy[:, 1] - s_ * point[0] - c * point[1], theta])
    base[~inside] = np.nan

    def phi(shift_s: NDArray[np.float64] | float = 0.0, lever: tuple[float, float] = (0.0, 0.0)) -> NDArray[np.float64]:
        """φ with the samples' times moved by ``shift_s`` and the point by ``lever``."""
        at = t + np.asarray(shift_s) * 1e9
        o = np.column_stack([np.interp(at, o_t, o_pose[:, k]) for k in range(3)])
        return windowed_rotation(path, point_track(o, (point[0] + lever[0], point[1] + lever[1]))[:, :2], xy, half, sigma).phi_rad

    share = _heading_shares(fit.phi_rad, phi, alignment, clock or {})
    sd = np.where(inside, np.sqrt(fit.sd_rad**2 + share), np.inf)
    ok = np.isfinite(sd)
    med = float(np.median(sd[ok])) if ok.any() else math.inf
    notes.append(f"{recording.streams.where}: heading reconstructed from the odometry's track of the point fitted over ±{half:g} m of "
                 f"path: median 1σ {med * 1e3:.2f} mrad; the legs cut on the odometry's path, its shape error out")  # fmt: skip
    step = np.diff(o_pose[:, :2], axis=0)
    length = np.hypot(step[:, 0], step[:, 1])
    forward = np.sign(step[:, 0] * np.cos(o_pose[:-1, 2]) + step[:, 1] * np.sin(o_pose[:-1, 2]))
    path = np.interp(t, o_t, np.concatenate([[0.0], np.cumsum(length)]))
    signed = np.interp(t, o_t, np.concatenate([[0.0], np.cumsum(forward * length)]))
    return base, sd, (path, signed)


def _heading_shares(phi0: NDArray[np.float64], phi, alignment: Alignment, clock: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
    """The variance (rad²) the point's and the clock's errors add to each sample's reconstructed heading.

    Each is an error common to the whole run, which moves the windows' fits: a lever error δ ahead of the
    axle rotates a turning window by about δ × its curvature, a clock error shifts the odometry along the
    track. Linear propagation (the sensitivities by re-fitting at one σ of each error: the point's
    ``sd_x``, ``sd_y``, each clock mode's shift; ``phi(shift_s, lever)``): the variance at sample i is
    ``Σ_k (φ_i(ε_k) − φ_i)²``. A leg's ``e_θ`` takes the difference of its two ends' headings, whose
    sensitivities — at places 2 × ``heading_window`` apart, turning and changing speed independently —
    are about as often alike as opposite: the shares are added per end, right on average over the legs
    (exact only where one end's sensitivity is 0). A point given by the setup has none (its error is not
    stated), nor a clock given."""
    var = np.zeros(len(phi0))
    b = alignment.body_fit
    for k, c in enumerate("xy"):
        sd = float(getattr(b, f"sd_{c}", 0.0)) if b is not None else 0.0
        if c not in alignment.undetermined and math.isfinite(sd) and sd > 0:
            lever = (sd, 0.0) if k == 0 else (0.0, sd)
            var += np.angle(np.exp(1j * (phi(0.0, lever) - phi0))) ** 2
    for shift in clock.values():
        var += np.angle(np.exp(1j * (phi(shift) - phi0))) ** 2
    return var


def _path_noise(t_all: NDArray[np.int64], base_all: NDArray[np.float64], parts: list, setup: Setup, where: str,
                notes: list[str]) -> tuple[float, int, float, float]:  # fmt: skip
    """The reference's position noise σ, the path's smoothing (samples, the noise left) and the chord
    spacing (module docstring of :func:`path_length`), noted."""
    from .clock import noise_sd

    sigma = float(np.nanmedian([math.sqrt(0.5 * (noise_sd(b[:, 0]) ** 2 + noise_sd(b[:, 1]) ** 2)) for b in parts if len(b) > 8] or [0.0]))
    sigma = sigma if math.isfinite(sigma) else 0.0
    smooth_n, sigma_s = _path_smoothing(t_all, base_all[:, :2], sigma)
    step = max(setup.legs.min_step, CHORD_NOISE_FACTOR * sigma_s)
    if step > setup.legs.min_step:
        smooth = (f"smoothed over {smooth_n} samples to {sigma_s * 1e3:.2f} mm, then " if smooth_n > 1 else "")
        notes.append(f"{where}: position noise {sigma * 1e3:.2f} mm (third differences): the path is {smooth}accumulated "
                     f"over chords of at least {step * 1e3:.1f} mm ({CHORD_NOISE_FACTOR:g} × the noise; legs.min_step "
                     f"{setup.legs.min_step * 1e3:g} mm)")  # fmt: skip
    return sigma, smooth_n, sigma_s, step


def reference_track(bag: str | os.PathLike, setup: Setup | str | os.PathLike | None = None, *, side: str | None = None,
                    tables: dict[str, pd.DataFrame] | None = None) -> ReferenceTrack:  # fmt: skip
    """The reference samples of a bag (see :class:`ReferenceTrack`), for the setup's reference kind: the
    stages :func:`jou_lib.pipeline.recording.read_recording`, :func:`jou_lib.pipeline.alignment.align`
    and :func:`aligned_track` in turn (``tables``: the bag's tables when already read)."""
    setup = as_setup(setup)
    recording = read_recording(Path(bag), setup, tables=tables)
    alignment = align(recording.streams, setup) if recording.streams is not None else None
    return aligned_track(recording, alignment, setup, side=side)


#: The path of a pose reference is accumulated over chords of at least this many times its
#: position noise (and at least ``legs.min_step``): each chord then adds ``σ²/c`` of noise, a
#: relative bias ``(σ/c)²`` ≤ 0.25 % (see :func:`path_length`).
CHORD_NOISE_FACTOR = 20.0


def _chord_path(xy: NDArray[np.float64], step: float, heading: NDArray[np.float64] | None = None, noise: float = 0.0
                ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:  # fmt: skip
    """Cumulative path (and, with ``heading``, signed path) over chords of at least ``step`` (see
    :func:`path_length`); with ``noise`` σ (white, per axis) each chord c counts ``c − σ²/c`` (the
    noise across it lengthens it by that on average).

    A running anchor (the last chord's end) is a sequential scan that numpy has no primitive for:
    :func:`_chord_ends` finds the chord ends alone; then every sample's distance from its anchor, sign
    and path are computed with numpy at once — the numbers of a sample-by-sample scan with numpy
    scalars, to the bit (``tests/test_chord_path.py``).
    """
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    out = np.zeros(n)
    signed = np.zeros(n) if heading is not None else None
    if n < 2:
        return out, signed
    ends = _chord_ends(xy, step)
    idx = np.arange(n)
    is_end = np.zeros(n, dtype=bool)
    is_end[ends] = True
    last = np.maximum.accumulate(np.where(is_end, idx, 0))  # the last chord end at or before each sample
    ref = last[:-1]  # samples 1 .. n-1 measure from the last chord end before them
    k = idx[1:]
    dv = xy[k] - xy[ref]
    d = np.hypot(dv[:, 0], dv[:, 1])
    if heading is not None:  # forward or backward: the chord along the mean heading of its ends
        ch, sh = np.cos(heading), np.sin(heading)
        sgn = np.where(dv[:, 0] * (ch[ref] + ch[k]) + dv[:, 1] * (sh[ref] + sh[k]) < 0, -1.0, 1.0)
    else:
        sgn = np.ones(n - 1)
    end = is_end[1:]
    chord = d[end] - noise * noise / d[end] if noise > 0 else d[end]
    total_at = np.zeros(n)  # the path up to each chord end (0 at the first sample)
    total_at[np.asarray(ends, dtype=np.int64)] = np.cumsum(chord)
    out[1:] = np.where(end, total_at[1:], total_at[ref] + d)
    if signed is not None:
        signed_at = np.zeros(n)
        signed_at[np.asarray(ends, dtype=np.int64)] = np.cumsum(sgn[end] * chord)
        signed[1:] = np.where(end, signed_at[1:], signed_at[ref] + sgn * d)
    return np.maximum.accumulate(out), signed


#: :func:`_chord_ends` looks this many samples ahead of every sample at once; an anchor whose chord is
#: longer (a standstill) is scanned on one sample at a time.
_CHORD_LOOKAHEAD = 8


def _chord_ends(xy: NDArray[np.float64], step: float) -> NDArray[np.int64]:
    """The chord ends of the running-anchor scan of :func:`_chord_path`: from the first sample, the first
    later sample at least ``step`` from the anchor (numpy's ``hypot``) becomes the next anchor.

    Every sample's own chord end as a would-be anchor (:func:`_chord_candidates`) is found for all
    samples at once; the chain of anchors from the first sample then follows these ends. An anchor
    without an end within the look-ahead scans on sample by sample (:func:`_chord_end_scan`). The same
    ends as the scan of every sample, to the bit (``tests/test_chord_ends.py``).
    """
    n = len(xy)
    x, y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    end, reach = _chord_candidates(x, y, step)
    following = end.tolist()
    ends = []
    a = 0
    while True:
        k = following[a]
        if k < 0:
            k = _chord_end_scan(x, y, a, a + reach + 1, step)
        if k >= n:
            break
        ends.append(k)
        a = k
    return np.asarray(ends, dtype=np.int64)


def _chord_candidates(x: NDArray[np.float64], y: NDArray[np.float64], step: float) -> tuple[NDArray[np.int64], int]:
    """For every sample, the first of the next :data:`_CHORD_LOOKAHEAD` samples at least ``step`` from
    it (``len(x)`` if none is left, −1 if none within the look-ahead), and the look-ahead reached.

    One offset per pass, over the samples still without an end: numpy's ``hypot`` decides, computed
    only where the squared distance does not (farther than 1e-9 of ``step²`` from it)."""
    n = len(x)
    end = np.full(n, -1, dtype=np.int64)
    end[-1] = n
    open_ = np.ones(n - 1, dtype=bool)  # samples 0 … n-2 still without an end (the passes over slices)
    active = None  # the same as indices, once few are left
    reach = 0
    for j in range(1, min(_CHORD_LOOKAHEAD, n - 1) + 1):
        reach = j
        if active is None:
            m = n - j
            hit = _at_least(x[j:] - x[:m], y[j:] - y[:m], step)
            new = open_[:m] & hit
            end[:m][new] = np.flatnonzero(new) + j
            open_[:m] &= ~hit
            if open_[m - 1]:  # sample m-1's last candidate was sample n-1
                end[m - 1] = n
                open_[m - 1] = False
            if 4 * np.count_nonzero(open_) < n:
                active = np.flatnonzero(open_)
        else:
            active = active[active + j < n]
            if not len(active):
                break
            k = active + j
            hit = _at_least(x[k] - x[active], y[k] - y[active], step)
            end[active[hit]] = k[hit]
            active = active[~hit]
            end[active[active + j == n - 1]] = n  # no candidate left
    return end, reach


def _at_least(dx: NDArray[np.float64], dy: NDArray[np.float64], step: float) -> NDArray[np.bool_]:
    """``np.hypot(dx, dy) >= step``, with ``hypot`` evaluated only where ``dx² + dy²`` (within a few ulps
    of hypot's square) is within 1e-9 of ``step²`` or not finite."""
    if not 1e-100 < step < 1e100:
        return np.hypot(dx, dy) >= step
    d2 = dx * dx + dy * dy
    hit = d2 >= step * step * (1 + 1e-9)
    unsure = np.flatnonzero(~hit & ~(d2 < step * step * (1 - 1e-9)))
    if len(unsure):
        hit[unsure] = np.hypot(dx[unsure], dy[unsure]) >= step
    return hit


def _chord_end_scan(x: NDArray[np.float64], y: NDArray[np.float64], a: int, start: int, step: float) -> int:
    """The first sample from ``start`` at least ``step`` from sample ``a`` (``len(x)`` if none), one at a time."""
    n = len(x)
    ax, ay = float(x[a]), float(y[a])
    hypot = math.hypot  # within an ulp of numpy's hypot; numpy decides at the threshold itself
    near_lo, near_hi = step * (1 - 1e-12), step * (1 + 1e-12)
    c0, size = start, 16
    while c0 < n:  # in growing chunks: most such chords are short, a standstill's long
        xs, ys = x[c0 : c0 + size].tolist(), y[c0 : c0 + size].tolist()
        for i, (xk, yk) in enumerate(zip(xs, ys)):
            d = hypot(xk - ax, yk - ay)
            if d >= near_lo:
                if d < near_hi and float(np.hypot(np.float64(xk - ax), np.float64(yk - ay))) < step:
                    continue
                return c0 + i
        c0, size = c0 + size, min(4 * size, 4096)
    return n


def path_length(xy: NDArray[np.float64], min_step: float = 0.0) -> NDArray[np.float64]:
    """Cumulative path length (m) along positions (n, 2).

    ``min_step`` > 0: the path is accumulated over **chords** of at least ``min_step``: from the
    last counted point to the first sample at least ``min_step`` from it (which becomes the next
    counted point); a sample in between carries the length at the last counted point plus its
    distance from it (the result is made non-decreasing). Why chords: a reference with position
    noise σ (per axis) that is summed sample by sample adds about ``σ²/Δ`` per step of length Δ
    (its noise across the path), a relative bias ``(σ/Δ)²`` that grows without bound as the robot
    slows or the rate rises (0.5 mm at 100 Hz at 0.05 m/s: Δ = 0.5 mm, +20–35 % measured); over
    chords of length c it is ``(σ/c)²`` whatever the rate and speed (the noise along the path
    telescopes: each chord starts where the last ended), and a robot standing still adds nothing
    as long as c is well above σ. A chord cuts an arc of radius r short by ``c²/(24 r²)``
    (relative): 0.04 % for 4 cm chords on a 0.4 m circle. A pose reference chooses c from its own
    noise level (:data:`CHORD_NOISE_FACTOR`, :func:`jou_lib.pipeline.clock.noise_sd`).

    >>> path_length(np.array([[0, 0], [0.3, 0], [0.6, 0], [0.9, 0.0]]), 0.5).round(3).tolist()
    [0.0, 0.3, 0.6, 0.9]
    """
    xy = np.asarray(xy, dtype=float)
    if len(xy) == 0:
        return np.zeros(0)
    if min_step <= 0:
        step = np.hypot(*np.diff(xy, axis=0).T)
        return np.concatenate([[0.0], np.cumsum(step)])
    return _chord_path(xy, min_step)[0]


#: A noisy pose reference's positions are smoothed for its path (not for the legs' poses) by a
#: quadratic Savitzky–Golay filter long enough to bring a sample's noise down to about
#: :data:`PATH_NOISE_M`, but no longer than :data:`PATH_SMOOTH_MAX_S` nor than the time the robot
#: takes to drive :data:`PATH_SMOOTH_MAX_M` at its 95th-percentile speed (a quadratic fit over an
#: arc of angle φ moves it by ≈ r φ⁴/100: nothing at 5 cm of a 0.4 m circle).
PATH_NOISE_M = 2.5e-4
PATH_SMOOTH_MAX_S = 1.0
PATH_SMOOTH_MAX_M = 0.05


def _path_smoothing(t: NDArray[np.int64], xy: NDArray[np.float64], sigma: float) -> tuple[int, float]:
    """(window in samples, the noise left per sample) of the path smoothing of :data:`PATH_NOISE_M`."""
    from scipy.signal import savgol_coeffs

    period = median_period_ns(t) * 1e-9
    if not (sigma > 0 and period > 0) or len(t) < 5:
        return 1, sigma
    lag = max(1, int(round(0.2 / period)))  # speeds over 0.2 s: the noise hardly counts
    v = np.hypot(*(xy[lag:] - xy[:-lag]).T) / (lag * period) if len(xy) > lag else np.zeros(1)
    v95 = float(np.percentile(v, 95)) if len(v) else 0.0
    w = int(math.ceil((1.5 * sigma / PATH_NOISE_M) ** 2))
    w = min(w, int(PATH_SMOOTH_MAX_S / period), int(PATH_SMOOTH_MAX_M / (v95 * period)) if v95 > 0 else w, len(t))
    w = w if w % 2 else w - 1
    if w < 5:
        return 1, sigma
    return w, sigma * float(np.linalg.norm(savgol_coeffs(w, 2)))


#: The last reference_path computed (its ReferenceTrack, min_step, result): a bag's legs, its leg
#: split and a calibration ask for the same path of the same track, a sequential scan worth keeping.
_LAST_PATH: list = [None]


def reference_path(ref: ReferenceTrack, setup: Setup) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """The samples a distance split may use and the path along them: ``(idx, s, signed)``.

    ``idx``: the usable samples within the odometries' span (:attr:`ReferenceTrack.cover`); ``s``
    (m, non-decreasing) the path from the first of them over chords (:func:`path_length`) of at
    least ``legs.min_step`` and the reference's own chord spacing ``step_m``; ``signed`` the same
    with each chord signed by the sense of driving (forward along the heading, or backward). A
    noisy reference's positions are first smoothed (``smooth_n`` samples, :data:`PATH_NOISE_M`) on
    each stretch without a gap or a clock step, and each chord c is shortened by its expected noise
    ``σ²/c`` (σ the noise left, ``path_noise_m``; exact for white noise, too much by at most
    ``(σ/c)²`` ≤ 0.25 % where the smoothed noise of a chord's ends is correlated).
    """
    last = _LAST_PATH[0]
    if last is not None and last[0] is ref and last[1] == setup.legs.min_step:
        return last[2]
    out = _reference_path(ref, setup)
    _LAST_PATH[0] = (ref, setup.legs.min_step, out)
    return out


def _reference_path(ref: ReferenceTrack, setup: Setup) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    ok = np.array([pr is None for pr in ref.problems], dtype=bool)
    if ref.cover is not None:  # legs start (and end) where the odometries cover too
        ok &= (ref.t_ns >= ref.cover[0]) & (ref.t_ns <= ref.cover[1])
    idx = np.flatnonzero(ok)
    if len(idx) < 2:
        return idx, np.zeros(len(idx)), np.zeros(len(idx))
    if ref.odometry_path is not None:  # a position reference: the odometry's path (_position_poses)
        path, signed = ref.odometry_path
        return idx, path[idx] - path[idx[0]], signed[idx] - signed[idx[0]]
    xy = ref.T[idx, :2, 2]
    th = np.unwrap(np.arctan2(ref.T[idx, 1, 0], ref.T[idx, 0, 0]))
    step = max(setup.legs.min_step, ref.step_m)
    if step <= 0:
        s = path_length(xy)
        d = np.diff(xy, axis=0)
        sign = np.sign(d[:, 0] * np.cos(th[:-1]) + d[:, 1] * np.sin(th[:-1]))
        return idx, s, np.concatenate([[0.0], np.cumsum(sign * np.diff(s))])
    t = ref.t_ns[idx]
    w = ref.smooth_n
    if w >= 5:
        from scipy.signal import savgol_filter

        period = median_period_ns(t)
        cut = np.diff(t) > max(GAP_S * 1e9, 5 * period)
        for b0, b1, _ in ref.breaks:  # and the joins of parts on other clocks
            cut |= (t[:-1] <= b0) & (t[1:] >= b1) & (b1 > b0)
        edges = np.concatenate([[0], np.flatnonzero(cut) + 1, [len(t)]])
        xy = xy.copy()
        for a, b in zip(edges[:-1], edges[1:]):
            if b - a >= w:
                xy[a:b] = savgol_filter(xy[a:b], w, 2, axis=0)
    s, signed = _chord_path(xy, step, th, noise=ref.path_noise_m)
    return idx, s, signed
