"""The third stage: how a reference's stamps and body relate to the robot's — an :class:`Alignment`.

For a ``pose`` reference (its cleaned streams, :class:`jou_lib.pipeline.recording.PoseStreams`),
:func:`align` puts each part of the reference on the odometry's clock — the setup's
``reference.clock_offset`` and ``clock_rate``, or with ``clock_offset: auto`` a clock model fitted to
the motion both recordings share (:func:`jou_lib.pipeline.clock.estimate_clock`, with the setup's
``clock_search`` and ``clock_rate``) — and finds the tracked body's pose in base_link: the setup's
``body_in_base``, or with ``auto`` an estimate from the motion (:func:`_body_auto`: the axle midpoint has
no lateral velocity, :mod:`jou_lib.pipeline.body_offset`), after which the clock is fitted again on
base_link's motion. The result carries the models with their precisions and evidence (the clock's
correlation, parts and rate; the body's jackknife standard errors and what the motion left
undetermined) and the notes that report them. A triplet reference needs no alignment (one clock, the
receive times; the triplet frame's pose in base_link is the setup's reflector layout).

The next stage applies it (:func:`jou_lib.pipeline.track.aligned_track`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core.geometry import compose, p, se2, se2_inv
from ..errors import JouError
from ..io.setup import PositionReference, Setup
from .recording import PoseStreams

__all__ = ["Alignment", "align", "align_session", "shares", "odometry_times", "base_from_body", "leg_length_m", "body_max_sd_m",
           "BODY_MAX_SD_FRACTION", "BODY_MAX_SD_YAW", "BODY_MAX_TURN"]  # fmt: skip

#: ``body_in_base: auto``: a position component whose standard error exceeds this fraction of the
#: legs' length (``legs.length``, d0; :func:`body_max_sd_m`) is not determined by the bag's motion; a
#: yaw whose standard error exceeds :data:`BODY_MAX_SD_YAW` (rad) refuses the bag: a yaw error ε turns
#: every leg's displacement by ε, moving its end by ε·d0, so the yaw's limit is 2 % of any leg. With an
#: undetermined position the legs that turn by more than :data:`BODY_MAX_TURN` (rad) are skipped: an
#: error δ of the body's position changes a leg's error by exactly ``2 sin(|Δθ|/2) |δ|`` (Δθ the leg's
#: heading change), nothing on a straight leg; a determined one (δ within 2 % of d0 at 1σ) changes a
#: leg turning by a quarter turn by at most 2.8 % of its length at 1σ. Relative to the leg, so that a
#: lab robot's 0.5 m legs (10 mm) and a car's 20 m legs (400 mm) are judged alike.
BODY_MAX_SD_FRACTION = 0.02
BODY_MAX_SD_YAW = 0.02
BODY_MAX_TURN = 0.05
#: The Savitzky–Golay window (s) of the body's velocities for ``body_in_base: auto``: long against a
#: tracker's jitter, whose noise in the yaw rate would otherwise shrink x and y toward 0 (the
#: errors-in-variables bias of a regression on a noisy ω: −1 % at 0.1 s with 2 mrad of yaw jitter
#: at 100 Hz, below 0.1 % at 0.3 s).
BODY_SMOOTH_S = 0.3


def leg_length_m(setup: Setup) -> float:
    """The legs' length (m) the ``auto`` estimates' precisions are judged against (the one place this
    stage reads ``legs.length``)."""
    return float(setup.d0)


def body_max_sd_m(leg_length: float) -> float:
    """The standard error (m) beyond which a body position component is undetermined, for legs of
    ``leg_length`` m (:data:`BODY_MAX_SD_FRACTION` of it)."""
    return BODY_MAX_SD_FRACTION * leg_length


def _signed_distance(pose: NDArray[np.float64]) -> NDArray[np.float64]:
    """The signed driven distance since the first sample: increments projected on the heading."""
    step = np.diff(pose[:, :2], axis=0)
    ds = step[:, 0] * np.cos(pose[:-1, 2]) + step[:, 1] * np.sin(pose[:-1, 2])
    return np.concatenate([[0.0], np.cumsum(ds)])


def base_from_body(body: NDArray[np.float64], body_in_base) -> NDArray[np.float64]:
    """base_link = body · body_in_base⁻¹, as [x, y, yaw] (n, 3)."""
    return p(compose(se2(body[:, 0], body[:, 1], body[:, 2]), se2_inv(se2(*body_in_base))))


def _body_motions(parts_odo: list[tuple[NDArray, NDArray]], parts_body: list[NDArray], odo_t: NDArray, odo_dist: NDArray,
                  where: str) -> list:  # fmt: skip
    """The body's motion rows of one bag's parts (:func:`jou_lib.pipeline.body_offset.body_motion`; the
    reference's parts already on the odometry's clock)."""
    from .body_offset import body_motion

    motions = []
    for (t, _), body in zip(parts_odo, parts_body):
        if len(t) >= 5:
            motions.append(body_motion(t, body, odo_t_ns=odo_t, odo_distance=odo_dist, smooth_s=BODY_SMOOTH_S, where=where))
    return motions


def _body_auto(parts_odo: list[tuple[NDArray, NDArray]], parts_body: list[NDArray], odo_t: NDArray, odo_dist: NDArray,
               where: str, notes: list[str], leg_length: float) -> tuple[tuple[float, float, float], tuple[str, ...], object]:  # fmt: skip
    """``body_in_base: auto`` of one bag (the reference's parts already on the odometry's clock)."""
    return _body_solve(_body_motions(parts_odo, parts_body, odo_t, odo_dist, where), where, notes, leg_length)


def _body_solve(motions: list, where: str, notes: list[str], leg_length: float, what: str = "this bag",
                lead: str = "body_in_base auto") -> tuple[tuple[float, float, float], tuple[str, ...], object]:  # fmt: skip
    """``body_in_base: auto`` from motion rows (one bag's, or a session's), checked against legs of
    ``leg_length`` m and noted."""
    from .body_offset import solve_body_in_base

    if not motions:
        raise JouError(where, "body_in_base auto: no part of the reference to estimate it on; give body_in_base [x, y, yaw]")
    try:
        b = solve_body_in_base(motions, where)
    except JouError as err:
        raise JouError(where, f"body_in_base auto: {err.what}; give body_in_base [x, y, yaw] in the setup") from None
    if not b.sd_yaw <= BODY_MAX_SD_YAW:
        raise JouError(where, f"body_in_base auto: {what}'s motion fixes the body's yaw only to ±{np.degrees(b.sd_yaw):.2f} deg "
                              f"(more than {np.degrees(BODY_MAX_SD_YAW):.2f}), which turns every leg and moves its end by up to "
                              f"{100 * b.sd_yaw:.2g} % of its length (limit {100 * BODY_MAX_SD_YAW:g} %): it needs straight driving too (on a circle of one "
                              "curvature the yaw and x trade off); give body_in_base [x, y, yaw]"
                              + (", or share it with runs of its session that drive straight and turn (setup key session)"
                                 if what == "this bag" else ""))  # fmt: skip
    max_sd = body_max_sd_m(leg_length)
    x_ok = b.x_identified and b.sd_x <= max_sd
    y_ok = b.y_identified and b.sd_y <= max_sd
    undetermined = tuple(c for c, ok in (("x", x_ok), ("y", y_ok)) if not ok)

    def comp(name: str, v: float, sd: float, ok: bool, why: str) -> str:
        if ok:
            return f"{name} {v * 1e3:+.1f} ± {sd * 1e3:.1f} mm"
        return f"{name} undetermined by {what}'s motion ({why}): 0 used"

    def why(identified: bool, sd: float, needs: str) -> str:
        if not identified:
            return "no turning"
        return (f"±{sd * 1e3:.0f} mm, {100 * sd / leg_length:.2g} % of a {leg_length:g} m leg (limit "
                f"{100 * BODY_MAX_SD_FRACTION:g} %); it needs {needs}")

    nx = why(b.x_identified, b.sd_x, "turns")
    ny = why(b.y_identified, b.sd_y, "turns at more than one curvature, or on the spot")
    text = (f"{where}: {lead}: {comp('x', b.x, b.sd_x, x_ok, nx)}, {comp('y', b.y, b.sd_y, y_ok, ny)}, "
            f"yaw {np.degrees(b.yaw):+.2f} ± {np.degrees(b.sd_yaw):.2f} deg ({b.n_samples} moving samples, lateral residual "
            f"{b.lateral_rms * 1e3:.1f} mm/s)")  # fmt: skip
    if undetermined:
        text += (f"; an error δ in {' and '.join(undetermined)} changes a leg's error by 2 sin(|Δθ|/2)·|δ|: legs turning by more "
                 f"than {BODY_MAX_TURN:g} rad are skipped")  # fmt: skip
    notes.append(text)
    return (b.x if x_ok else 0.0, b.y if y_ok else 0.0, float(b.yaw)), undetermined, b



class Alignment(NamedTuple):
    """A pose reference's alignment with the odometry (:func:`align`).

    ``parts``: the reference's parts aligned (the cleaned ones, less those too short to align a clock
    on); ``clocks``: per part its :class:`jou_lib.pipeline.clock.ClockModel` (``clock_offset: auto``) or
    None (the setup's offset and rate); ``body_in_base``: [x, y, yaw] of the tracked body in base_link
    (given, or estimated: ``body_fit`` the estimate with its precisions, ``undetermined`` the position
    components the motion did not fix, used as 0); ``notes``: what was found and with what precision.
    """

    parts: list[tuple[NDArray[np.int64], NDArray[np.float64]]]
    clocks: list
    body_in_base: tuple[float, float, float]
    undetermined: tuple[str, ...]
    body_fit: object
    notes: list[str]


def odometry_times(alignment_clock, t: NDArray[np.int64], setup: Setup, where: str) -> NDArray[np.int64]:
    """A part's stamps on the odometry's clock: by its clock model, or by the setup's offset and rate."""
    from .clock import apply_clock

    ref = setup.reference
    if alignment_clock is not None:
        return alignment_clock.to_odometry(t)
    off = int(round(ref.clock_offset * 1e9))
    span = (int(t[0]) + off, int(t[-1]) + off)  # Python ints: an overflow is seen, not wrapped
    if not all(-(2**63) <= x < 2**63 for x in span):
        raise JouError(setup.where("reference.clock_offset"), f"{ref.clock_offset:+g} s moves {where}'s stamps "
                                                              f"({int(t[0])} … {int(t[-1])} ns) outside int64 nanoseconds")  # fmt: skip
    return apply_clock(t, off, ref.clock_rate, int(t[0]))


def _aligned_parts(streams: PoseStreams, setup: Setup, notes: list[str]) -> list:
    """The parts a clock can be aligned on: every part with a fixed offset (one part only), else those
    long enough for the clock search."""
    from .clock import DEFAULT_MIN_OVERLAP_S

    ref, where, parts = setup.reference, streams.where, streams.parts
    auto_clock = ref.clock_offset is None
    if len(parts) > 1 and not auto_clock:
        raise JouError(where, "the reference's clock steps back (see above): a fixed clock_offset cannot hold on both sides "
                              "of the step; use clock_offset: auto (each part is aligned on its own)")  # fmt: skip
    if auto_clock:
        short = [k for k, (t, _) in enumerate(parts) if (t[-1] - t[0]) * 1e-9 < DEFAULT_MIN_OVERLAP_S]
        if short and len(short) < len(parts):
            notes.append(f"{where}: {len(short)} part(s) of the reference shorter than {DEFAULT_MIN_OVERLAP_S:g} s between clock "
                         f"steps dropped ({sum(len(parts[k][0]) for k in short)} samples): too short to align their clocks")  # fmt: skip
            parts = [pt for k, pt in enumerate(parts) if k not in short]
    return parts


def align(streams: PoseStreams, setup: Setup) -> Alignment:
    """The clock models and the body pose of a pose reference (module docstring); of a position
    reference, the clock models and the point in base_link (:func:`align_positions`)."""
    from .clock import estimate_clock

    if isinstance(setup.reference, PositionReference):
        return align_positions(streams, setup)
    ref, where = setup.reference, streams.where
    d0 = leg_length_m(setup)
    notes: list[str] = []
    parts = _aligned_parts(streams, setup, notes)
    auto_clock = ref.clock_offset is None
    label = (lambda k: where if len(parts) == 1 else f"{where} (part {k + 1} of {len(parts)})")
    o_t, o_pose, _ = streams.odometry["filtered"]

    def clock_of(k: int, t: NDArray[np.int64], pose: NDArray[np.float64]):
        if auto_clock:
            return estimate_clock(t, pose, o_t, o_pose, rate=ref.clock_rate, search_s=ref.clock_search, where=label(k),
                                  leg_length_m=d0)  # fmt: skip
        return None

    body_in_base = ref.body_in_base
    undetermined: tuple[str, ...] = ()
    body_fit = None
    first_pass = [clock_of(k, t, pose if body_in_base is None else base_from_body(pose, body_in_base))
                  for k, (t, pose) in enumerate(parts)]  # fmt: skip
    if body_in_base is None:
        d_t, d_pose, _ = streams.odometry.get("raw", streams.odometry["filtered"])
        mapped = [(odometry_times(m, t, setup, where), None) for (t, _), m in zip(parts, first_pass)]
        body_in_base, undetermined, body_fit = _body_auto(mapped, [pose for _, pose in parts], d_t, _signed_distance(d_pose),
                                                          where, notes, d0)  # fmt: skip
        # the clock again on base_link's motion: the body's speed differs from the base's on turns
        clocks = [clock_of(k, t, base_from_body(pose, body_in_base)) for k, (t, pose) in enumerate(parts)]
    else:
        clocks = first_pass
    for k, model in enumerate(clocks):
        if model is not None:
            notes.append(model.summary())
        elif k == 0 and (ref.clock_offset or ref.clock_rate != 1.0):
            rate = f", rate {ref.clock_rate:g}" if ref.clock_rate != 1.0 else ""
            notes.append(f"{where}: clock offset {ref.clock_offset:+.6f} s{rate} (from the setup)")
    return Alignment(parts, clocks, tuple(float(v) for v in body_in_base), undetermined, body_fit, notes)


# --- a position reference ---------------------------------------------------------------------------


def point_track(pose: NDArray[np.float64], point: tuple[float, float]) -> NDArray[np.float64]:
    """[x, y, θ] of a point at ``point`` (m, base_link) given base_link's [x, y, θ]."""
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    return np.column_stack([pose[:, 0] + c * point[0] - s * point[1], pose[:, 1] + s * point[0] + c * point[1], pose[:, 2]])


def heading_half_window_m(setup: Setup) -> float:
    """The half-window (m of path) over which a position reference's heading is reconstructed:
    ``reference.heading_window``, default half of the legs' length (two legs' windows then touch
    without overlapping: their headings' errors are independent)."""
    w = setup.reference.heading_window
    return float(w) if w is not None else 0.5 * leg_length_m(setup)


def align_positions(streams: PoseStreams, setup: Setup) -> Alignment:
    """A position reference's clock (on the speed alone: the point's speed by the reference against
    the same point's by the odometry) and its point in base_link (given, or ``point_in_base: auto``,
    :mod:`jou_lib.pipeline.point_offset`, after which the clock is fitted again on the point's motion)."""
    from .clock import ClockSearch, estimate_clock, noise_sd, smoothing_for_noise
    from .recording import median_period_ns

    ref, where = setup.reference, streams.where
    d0 = leg_length_m(setup)
    notes: list[str] = []
    parts = _aligned_parts(streams, setup, notes)
    o_t, o_pose, _ = streams.odometry["filtered"]

    def clocks_for(point: tuple[float, float], rate: float | None = ref.clock_rate) -> list:
        if ref.clock_offset is not None:
            return [None] * len(parts)
        label = (lambda k: where if len(parts) == 1 else f"{where} (part {k + 1} of {len(parts)})")
        odo_point = point_track(o_pose, point)
        out = []
        for k, (t, pos) in enumerate(parts):  # the speed's smoothing from the positions' noise
            smooth = smoothing_for_noise(math.hypot(noise_sd(pos[:, 0]), noise_sd(pos[:, 1])) / math.sqrt(2.0),
                                         median_period_ns(t) * 1e-9)  # fmt: skip
            out.append(estimate_clock(t, pos, o_t, odo_point, rate=rate, search_s=ref.clock_search, where=label(k),
                                      leg_length_m=d0, search=ClockSearch(smooth_s=smooth)))  # fmt: skip
        return out

    point, undetermined = ref.point_in_base, ()
    if point is None:  # a first clock on the axle's motion: the point's lever skews the speed in turns, which can
        try:           # look like a drift of the clock; then with the rate free
            clocks = clocks_for((0.0, 0.0))
        except JouError as err:
            try:
                clocks = clocks_for((0.0, 0.0), None)
            except JouError:
                raise err from None
        point, undetermined, fit = _point_auto(parts, clocks, streams, setup, notes)
    clocks = clocks_for(point)
    if ref.point_in_base is not None:  # the odometry's shape error, for the heading (jou_lib.pipeline.track)
        _, _, fit = _point_auto(parts, clocks, streams, setup, notes, point)
    for model in clocks:
        if model is not None:
            notes.append(model.summary())
    if ref.clock_offset is not None and (ref.clock_offset or ref.clock_rate != 1.0):
        rate = f", rate {ref.clock_rate:g}" if ref.clock_rate != 1.0 else ""
        notes.append(f"{where}: clock offset {ref.clock_offset:+.6f} s{rate} (from the setup)")
    return Alignment(parts, clocks, (float(point[0]), float(point[1]), 0.0), undetermined, fit, notes)


def _point_auto(parts: list, clocks: list, streams: PoseStreams, setup: Setup, notes: list[str],
                point: tuple[float, float] | None = None):
    """The point in base_link (``point_in_base: auto``; or the setup's ``point``) and the odometry's
    shape error for one bag: windows of twice the heading half-window of path, each with its own
    rotation (:func:`jou_lib.pipeline.point_offset.solve_point_in_base`), the point checked against
    the legs' limit (:func:`body_max_sd_m`) and noted."""
    from .point_offset import solve_point_in_base

    where, d0 = streams.where, leg_length_m(setup)
    o_t, o_pose, _ = streams.odometry["filtered"]
    span = 2.0 * heading_half_window_m(setup)
    ts, xys, wins, first = [], [], [], 0
    for (t, pos), model in zip(parts, clocks):
        tm = odometry_times(model, t, setup, where)
        inside = (tm >= o_t[0]) & (tm <= o_t[-1])
        tm, xy = tm[inside], pos[inside, :2]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])  # the noise's path too: windows only
        cut = np.floor(s / span).astype(np.int64)
        ts.append(tm)
        xys.append(xy)
        wins.append(first + cut)
        first += int(cut.max()) + 1 if len(cut) else 0
    b = solve_point_in_base(o_t, o_pose, np.concatenate(ts), np.concatenate(xys), np.concatenate(wins), point)
    scale, gain, drift = b.shape
    shape = f"; the odometry's shape fitted with it: distance ×{1 + scale:.4f}, turning ×{1 + gain:.4f}, drift {drift * 1e3:+.2f} mrad/m"
    if point is not None:
        notes.append(f"{where}: point_in_base [{point[0]:g}, {point[1]:g}] (from the setup){shape}")
        return point, (), b
    max_sd = body_max_sd_m(d0)
    ok = {"x": b.sd_x <= max_sd, "y": b.sd_y <= max_sd}
    undetermined = tuple(c for c in ("x", "y") if not ok[c])

    def comp(name: str, v: float, sd: float) -> str:
        if ok[name]:
            return f"{name} {v * 1e3:+.1f} ± {sd * 1e3:.1f} mm"
        return (f"{name} undetermined by this bag's motion (±{sd * 1e3:.0f} mm, limit {100 * BODY_MAX_SD_FRACTION:g} % of a "
                f"{d0:g} m leg; it needs turns): 0 used")  # fmt: skip

    text = (f"{where}: point_in_base auto: {comp('x', b.x, b.sd_x)}, {comp('y', b.y, b.sd_y)} ({b.windows} turning windows of "
            f"{span:g} m, residual {b.sigma_m * 1e3:.1f} mm){shape}")  # fmt: skip
    if undetermined:
        text += (f"; an error δ in {' and '.join(undetermined)} changes a leg's error by 2 sin(|Δθ|/2)·|δ|: legs turning by more "
                 f"than {BODY_MAX_TURN:g} rad are skipped")  # fmt: skip
    notes.append(text)
    return (b.x if ok["x"] else 0.0, b.y if ok["y"] else 0.0), undetermined, b


# --- a session: what its bags share ------------------------------------------------------------------

#: A bag's own estimate disagrees with its session's when they differ by more than this many standard
#: errors of the difference (3.29: two-sided 0.1 %, so that a session of a few dozen bags that agree
#: names none by chance in most batches).
SESSION_Z = 3.29


def shares(setup: Setup) -> bool:
    """Whether the bags of a session share an estimate: a pose reference with ``body_in_base: auto``,
    ``clock_rate: auto`` (with ``clock_offset: auto``), or one latency (``session.one_clock``)."""
    ref = setup.reference  # a triplet reference has none of these keys: nothing to estimate
    auto = object()
    if setup.session.one_clock:  # a pose reference with clock_offset: auto (jou_lib.io.setup)
        return True
    return getattr(ref, "body_in_base", auto) is None or (getattr(ref, "clock_offset", auto) is None
                                                          and getattr(ref, "clock_rate", auto) is None)  # fmt: skip


def align_session(streams: dict[str, PoseStreams], setup: Setup, name: str,
                  refused: dict[str, JouError] | None = None) -> tuple[dict[str, Alignment], list[str]]:  # fmt: skip
    """Every bag of one session aligned with what they share: one clock rate (``clock_rate: auto``) and
    one body pose in base_link (``body_in_base: auto``), each estimated from every bag's motion
    together; each bag keeps its own clock offset, unless the two recordings carry one clock
    (``session.one_clock``: one latency for the session, :func:`_session_latency`). A bag listed in
    ``session.alone`` (or a session of one bag) is aligned alone (:func:`align`). Each bag's own rate,
    offset and body are also estimated and tested against the session's (:data:`SESSION_Z`); a bag that
    disagrees is named in the notes with the size of the disagreement; a bag whose own motion cannot
    fix a parameter takes the session's and the notes say so. Returns the alignments by bag name and
    the session's notes.

    ``refused``: given, a bag whose clock refuses the session's rate and that cannot be aligned alone
    either is left out of the result, its error put here and named in the notes; not given, its error
    is raised.

    Raises
    ------
    JouError
        The session as a whole cannot fix a shared parameter (no bag fixes the rate or the offset; the
        pooled body's yaw too imprecise).
    """
    if isinstance(setup.reference, PositionReference):  # a position reference's point and rate: per bag in this version
        return _bag_by_bag(streams, setup, name, refused)
    alone = [b for b in streams if b in setup.session.alone or len(streams) == 1]
    out = {b: align(streams[b], setup) for b in alone}
    pooled = [b for b in streams if b not in out]
    notes = [f"session {name}: {b}: estimated alone (session.alone)" for b in alone if len(streams) > 1]
    if not pooled:
        return out, notes
    where = f"session {name} ({len(pooled)} bags)"
    parts, part_notes = {}, {}
    for b in pooled:
        part_notes[b] = []
        parts[b] = _aligned_parts(streams[b], setup, part_notes[b])
    ref = setup.reference
    if setup.session.one_clock:
        _one_clock({b: streams[b] for b in pooled}, parts, part_notes, setup, where, notes, out)
        return {b: out[b] for b in streams}, notes
    lost: dict[str, JouError] = {} if refused is None else refused
    keep_going = refused is not None
    rate, sd_rate = ref.clock_rate, None
    if ref.clock_offset is None and ref.clock_rate is None:
        rate, sd_rate = _session_rate({b: streams[b] for b in pooled}, parts, setup, where, notes)
    body, undetermined, fit = ref.body_in_base, (), None
    if body is None:
        clocks = {}
        for b in pooled:
            clocks[b] = _or_alone(b, lambda: _clocks(streams[b], parts[b], setup, rate, None), streams, setup, out, where, notes,
                                  lost if keep_going else None)  # fmt: skip
        pooled = [b for b in pooled if b not in out and b not in lost]
        if not pooled:
            return {b: out[b] for b in streams if b in out}, notes
        body, undetermined, fit = _session_body({b: streams[b] for b in pooled}, parts, clocks, setup, where, notes)
    for b in pooled:
        clocks = _or_alone(b, lambda: _clocks(streams[b], parts[b], setup, rate, body), streams, setup, out, where, notes,
                           lost if keep_going else None)  # fmt: skip
        if b not in out and b not in lost:
            clocks = [_with_session_rate(m, sd_rate) for m in clocks]
            own = list(part_notes[b]) + [m.summary() for m in clocks if m is not None]
            out[b] = Alignment(parts[b], clocks, tuple(float(v) for v in body), undetermined, fit, own)
    return {b: out[b] for b in streams if b in out}, notes


def _bag_by_bag(streams: dict[str, PoseStreams], setup: Setup, name: str, refused: dict[str, JouError] | None
                ) -> tuple[dict[str, Alignment], list[str]]:  # fmt: skip
    """Each bag aligned alone (a position reference: its point and clock rate are not pooled in this
    version), a refused bag put in ``refused`` when given (else raised)."""
    out: dict[str, Alignment] = {}
    notes = [f"session {name}: a position reference is aligned bag by bag (its point and clock rate are not pooled)"] \
        if len(streams) > 1 else []  # fmt: skip
    for b, st in streams.items():
        try:
            out[b] = align(st, setup)
        except JouError as err:
            if refused is None:
                raise
            refused[b] = err
            notes.append(f"session {name}: {b} refused: {err}")
    return out, notes


def _with_session_rate(model, sd_rate: float | None):
    """A clock model at the session's rate, with the rate's 1σ and its share in the offset's: the
    offset is stated at the anchor, the alignment fixes it at its information time ``t_info`` (s after
    the anchor), so that a rate error δ moves the anchor's offset by ``t_info · δ / rate²``."""
    if model is None or sd_rate is None:
        return model
    al = model.alignment
    info = al.info_time_ns if al.info_time_ns is not None else model.anchor_ns + al.offset_ns
    t_info = (info - al.offset_ns - model.anchor_ns) * 1e-9
    share = abs(t_info) * sd_rate / model.rate**2
    return replace(model, rate_precision=float(sd_rate), offset_precision_s=float(math.hypot(model.offset_precision_s, share)),
                   rate_from="the session's")  # fmt: skip


def _or_alone(bag: str, clocks, streams: dict, setup: Setup, out: dict, where: str, notes: list[str],
              refused: dict[str, JouError] | None = None):  # fmt: skip
    """``clocks()`` of a bag at the session's rate; where the session's rate does not hold for it (its
    clock search refuses it), the bag is aligned alone, named in the notes, and None returned. Where it
    cannot be aligned alone either, its error is raised, or with ``refused`` put there (the bag left
    out, named in the notes)."""
    try:
        return clocks()
    except JouError as err:
        try:
            out[bag] = align(streams[bag], setup)
        except JouError as alone_err:
            if refused is None:
                raise
            refused[bag] = alone_err
            notes.append(f"{where}: {bag}: refused, left out: at the session's clock rate {err.what}; aligned alone, "
                         f"{alone_err.what}")  # fmt: skip
            return None
        notes.append(f"{where}: {bag}: aligned alone: at the session's clock rate {err.what}")
        return None


def _clocks(streams: PoseStreams, parts: list, setup: Setup, rate: float | None, body) -> list:
    """The clock model of each part (``clock_offset: auto``; None per part with a fixed offset) at the
    given rate (None: fitted), on base_link's motion (``body`` given) or on the body's (None)."""
    from .clock import estimate_clock

    ref = setup.reference
    if ref.clock_offset is not None:
        return [None] * len(parts)
    o_t, o_pose, _ = streams.odometry["filtered"]
    out = []
    for k, (t, pose) in enumerate(parts):
        where = streams.where if len(parts) == 1 else f"{streams.where} (part {k + 1} of {len(parts)})"
        motion = pose if body is None else base_from_body(pose, body)
        out.append(estimate_clock(t, motion, o_t, o_pose, rate=rate, search_s=ref.clock_search, where=where,
                                  leg_length_m=leg_length_m(setup)))  # fmt: skip
    return out


def _session_rate(streams: dict[str, PoseStreams], parts: dict, setup: Setup, where: str,
                  notes: list[str]) -> tuple[float, float]:  # fmt: skip
    """One clock rate for the session and its 1σ: the precision-weighted mean of the rates its bags'
    parts fix alone (each tested against it); a bag that fixes none takes it. The 1σ is the weighted
    mean's, scaled up by the Birge ratio √(χ²/(n − 1)) when the parts scatter more than their own
    precisions say (never down)."""
    body = setup.reference.body_in_base  # None: the body's motion (the clock before the body is known)
    fitted, weak = [], []
    for b, s in streams.items():
        try:
            models = _clocks(s, parts[b], setup, None, body)
        except JouError as err:
            weak.append((b, err.what))
            continue
        fitted += [(b, m.rate, m.rate_precision) for m in models if m is not None and m.rate_fitted and m.rate_precision > 0]
    if not fitted:
        why = weak[0][1] if weak else "no part fits a rate"
        raise JouError(where, f"clock_rate auto: no bag of the session fixes the rate alone ({why}); give clock_rate")
    r, sd, rate, sd_rate, chi2 = _pooled(fitted)
    notes.append(f"{where}: clock_rate auto: {rate:.6f} ({(rate - 1) * 1e6:+.0f} ± {sd_rate * 1e6:.1f} ppm) from {len(fitted)} "
                 f"part(s) of {len({f[0] for f in fitted})} bag(s); their spread χ² {chi2:.1f} on {len(fitted) - 1} dof")  # fmt: skip
    for b, d, z in _against_the_others([f[0] for f in fitted], r, sd):
        notes.append(f"{where}: {b}: its own rate differs from the other bags' by {d * 1e6:+.0f} ppm ({z:+.1f} σ): list it in "
                     "session.alone to estimate it alone, or in session.leave_out")  # fmt: skip
    for b, why in weak:
        notes.append(f"{where}: {b}: its own motion does not fix the rate ({why}): it takes the session's")
    return rate, sd_rate


def _pooled(fitted: list[tuple[str, float, float]]) -> tuple[NDArray, NDArray, float, float, float]:
    """The bags' values and standard errors from ``(bag, value, sd)`` rows, their precision-weighted
    mean, its 1σ (scaled up by the Birge ratio when they scatter more than their precisions say) and
    their spread χ²."""
    v = np.array([f[1] for f in fitted])
    sd = np.array([f[2] for f in fitted])
    w = 1.0 / sd**2
    mean = float(np.sum(w * v) / np.sum(w))
    chi2 = float(np.sum(w * (v - mean) ** 2))
    birge = math.sqrt(chi2 / (len(v) - 1)) if len(v) > 1 else 1.0
    return v, sd, mean, float(max(1.0, birge) / math.sqrt(np.sum(w))), chi2


def _against_the_others(bags: list[str], value: NDArray, sd: NDArray, wrap: bool = False) -> list[tuple[str, float, float]]:
    """The bags whose own estimate differs from the precision-weighted mean of the other bags' by more
    than :data:`SESSION_Z` standard errors of the difference: (bag, difference, z). Against the others,
    not the pooled value, which holds the bag itself and whose precision grows with the bags'
    disagreement; the worst first, each bag named left out of the others' mean for the next, so that
    one bag that moved does not make the others disagree. With two bags that disagree both are named
    (which one moved, two cannot tell)."""
    out: list[tuple[str, float, float]] = []
    live = list(dict.fromkeys(bags))
    while len(live) >= 2:
        found = []
        for b in live:
            mine = np.array([x == b for x in bags])
            others = np.array([x in live and x != b for x in bags])
            w = 1.0 / sd[others] ** 2
            ref = float(np.sum(w * value[others]) / np.sum(w))
            for v, s_ in zip(value[mine], sd[mine]):
                d = float(np.angle(np.exp(1j * (v - ref)))) if wrap else float(v - ref)
                z = d / math.sqrt(s_**2 + 1.0 / float(np.sum(w)))
                if abs(z) > SESSION_Z:
                    found.append((b, d, z))
                    break
        if not found:
            break
        if len(live) == 2:
            return out + found
        worst = max(found, key=lambda f: abs(f[2]))
        out.append(worst)
        live.remove(worst[0])
    return out


def _session_body(streams: dict[str, PoseStreams], parts: dict, clocks: dict, setup: Setup, where: str,
                  notes: list[str]) -> tuple[tuple[float, float, float], tuple[str, ...], object]:  # fmt: skip
    """One body pose for the session from every bag's motion together, each bag's own estimate tested
    against it."""
    from .body_offset import solve_body_in_base

    motions = {}
    for b, s in streams.items():
        d_t, d_pose, _ = s.odometry.get("raw", s.odometry["filtered"])
        mapped = [(odometry_times(m, t, setup, s.where), None) for (t, _), m in zip(parts[b], clocks[b])]
        motions[b] = _body_motions(mapped, [pose for _, pose in parts[b]], d_t, _signed_distance(d_pose), s.where)
    everything = [m for ms in motions.values() for m in ms]
    d0 = leg_length_m(setup)
    body, undetermined, fit = _body_solve(everything, where, notes, d0, what="the session", lead="body_in_base auto (every bag together)")
    own = {}
    for b, ms in motions.items():
        try:
            own[b] = solve_body_in_base(ms, b) if ms else None
        except JouError:
            own[b] = None
        if own[b] is None or not own[b].sd_yaw <= BODY_MAX_SD_YAW:
            notes.append(f"{where}: {b}: its own motion does not fix the body's yaw: it takes the session's")
            own.pop(b)
    for b, o in own.items():
        lent = [c for c in ("x", "y") if c not in undetermined and not (getattr(o, f"{c}_identified") and getattr(o, f"sd_{c}") <= body_max_sd_m(d0))]
        if lent:
            notes.append(f"{where}: {b}: its own motion does not fix the body's {' and '.join(lent)}: it takes the session's")
    for c, k, unit in (("yaw", np.degrees(1.0), "deg"), ("x", 1e3, "mm"), ("y", 1e3, "mm")):
        fixed = [b for b, o in own.items() if c == "yaw" or (getattr(o, f"{c}_identified") and getattr(o, f"sd_{c}") <= body_max_sd_m(d0))]
        value = np.array([getattr(own[b], c) for b in fixed])
        sd = np.array([getattr(own[b], f"sd_{c}") for b in fixed])
        for b, d, z in _against_the_others(fixed, value, sd, wrap=c == "yaw"):
            notes.append(f"{where}: {b}: its own body {c} differs from the other bags' by {d * k:+.2f} {unit} ({z:+.1f} σ; the "
                         "marker moved, or another robot?): list it in session.alone to estimate it alone, or in session.leave_out")  # fmt: skip
    return body, undetermined, fit



# --- one clock: one latency for a session (session.one_clock) ----------------------------------------


def _one_clock(streams: dict[str, PoseStreams], parts: dict, part_notes: dict, setup: Setup, where: str, notes: list[str],
               out: dict) -> None:  # fmt: skip
    """The bags of a session whose reference and odometry carry one clock: each bag's clock offset
    estimated alone and pooled into one latency (:func:`_session_latency`), which every bag uses (a
    fixed offset: :func:`_fixed_clocks`); with ``body_in_base: auto`` the body is estimated from every
    bag's motion at that latency, then the latency again on base_link's motion. Into ``out``."""
    body, undetermined, fit = setup.reference.body_in_base, (), None
    if body is None:  # the first latency on the body's motion: its notes are the second's
        offset, sd, models = _session_latency(streams, parts, setup, None, where, [])
        clocks = {b: _fixed_clocks(streams[b].where, parts[b], models.get(b), models, offset, sd) for b in streams}
        body, undetermined, fit = _session_body(streams, parts, clocks, setup, where, notes)
    offset, sd, models = _session_latency(streams, parts, setup, body, where, notes)
    for b, s in streams.items():
        clocks = _fixed_clocks(s.where, parts[b], models.get(b), models, offset, sd)
        alone = ("; its own " + ", ".join(f"{m.offset_ns * 1e-9:+.4f} s ± {m.offset_precision_s * 1e3:.1f} ms" for m in models[b])
                 if b in models else "; its own motion fixes none")  # fmt: skip
        own = list(part_notes[b]) + [f"{s.where}: clock offset {offset:+.4f} s ± {sd * 1e3:.1f} ms: the session's latency "
                                     f"(session.one_clock: one clock stamps both recordings){alone}"]  # fmt: skip
        out[b] = Alignment(parts[b], clocks, tuple(float(v) for v in body), undetermined, fit, own)


def _fixed_clocks(where: str, parts: list, own: list | None, models: dict, offset_s: float, sd_s: float) -> list:
    """A bag's clock per part at the session's latency: its own clock model (or, where its motion fixed
    none, the session's most precise one, its correlation not the bag's: nan) with the session's offset
    and 1σ (the rate is 1: one clock)."""
    template = min((m for ms in models.values() for m in ms), key=lambda m: m.offset_precision_s)
    out = []
    for k, (t, _) in enumerate(parts):
        label = where if len(parts) == 1 else f"{where} (part {k + 1} of {len(parts)})"
        m = own[k] if own else replace(template, alignment=replace(template.alignment, correlation=math.nan, where=label))
        out.append(replace(m, offset_ns=int(round(offset_s * 1e9)), offset_precision_s=float(sd_s), anchor_ns=int(t[0]), where=label))
    return out


def _session_latency(streams: dict[str, PoseStreams], parts: dict, setup: Setup, body, where: str,
                     notes: list[str]) -> tuple[float, float, dict]:  # fmt: skip
    """One clock offset (s) for the session and its 1σ: the precision-weighted mean of the offsets its
    bags' parts fix alone (at the setup's rate 1, on base_link's motion with ``body`` given, else on the
    body's), each tested against the others (:func:`_against_the_others`); the 1σ scaled up by the
    Birge ratio when they scatter more than their precisions say. Also the bags' own clock models (a
    bag whose motion fixes no offset has none: it takes the session's, said)."""
    fitted, weak, models = [], [], {}
    for b, s in streams.items():
        try:
            ms = _clocks(s, parts[b], setup, setup.reference.clock_rate, body)
        except JouError as err:
            weak.append((b, err.what))
            continue
        models[b] = ms
        fitted += [(b, m.offset_ns * 1e-9, m.offset_precision_s) for m in ms if m.offset_precision_s > 0]
    if not fitted:
        why = weak[0][1] if weak else "no part fixes an offset"
        raise JouError(where, f"session.one_clock: no bag of the session fixes the clock offset alone ({why}); give clock_offset")
    v, sd, offset, sd_offset, chi2 = _pooled(fitted)
    notes.append(f"{where}: one clock (session.one_clock): latency {offset:+.4f} s ± {sd_offset * 1e3:.1f} ms from {len(fitted)} "
                 f"part(s) of {len({f[0] for f in fitted})} bag(s); their spread χ² {chi2:.1f} on {len(fitted) - 1} dof")  # fmt: skip
    for b, d, z in _against_the_others([f[0] for f in fitted], v, sd):
        notes.append(f"{where}: {b}: its own clock offset differs from the other bags' by {d * 1e3:+.1f} ms ({z:+.1f} σ): list it "
                     "in session.alone to estimate it alone, or in session.leave_out")  # fmt: skip
    for b, why in weak:
        notes.append(f"{where}: {b}: its own motion does not fix the clock offset ({why}): it takes the session's")
    return offset, sd_offset, models
