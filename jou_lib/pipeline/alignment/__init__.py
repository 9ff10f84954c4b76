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

from ...core.geometry import compose, p, se2, se2_inv
from ...errors import JouError
from ...io.setup import PositionReference, Setup
from ..recording import PoseStreams

__all__ = ["Alignment", "align", "align_session", "align_positions", "shares", "odometry_times", "base_from_body", "leg_length_m",
           "body_max_sd_m", "heading_half_window_m", "point_track", "SESSION_Z", "BODY_MAX_SD_FRACTION", "BODY_MAX_SD_YAW",
           "BODY_MAX_TURN"]  # fmt: skip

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
    from ..body_offset import body_motion

    motions = []
    for (t, _), body in zip(parts_odo, parts_body):
        if len(t) >= 5:
            motions.append(body_motion(t, body, odo_t_ns=odo_t, odo_distance=odo_dist, smooth_s=BODY_SMOOTH_S, where=where))
    return motions


def slips(setup: Setup) -> bool:
    """Whether the robot may slip sideways at the turns (a car-like robot, ``kinematics.type``): its body
    and point estimates then fit base_link's sideslip per lateral acceleration with the lever arm
    (:func:`jou_lib.pipeline.body_offset.solve_body_in_base`, ``slip``)."""
    return (setup.kinematics or {}).get("type") == "car-like"


def _body_auto(parts_odo: list[tuple[NDArray, NDArray]], parts_body: list[NDArray], odo_t: NDArray, odo_dist: NDArray,
               where: str, notes: list[str], leg_length: float, slip: bool = False
               ) -> tuple[tuple[float, float, float], tuple[str, ...], object]:  # fmt: skip
    """``body_in_base: auto`` of one bag (the reference's parts already on the odometry's clock); ``slip``: :func:`slips`."""
    return _body_solve(_body_motions(parts_odo, parts_body, odo_t, odo_dist, where), where, notes, leg_length, slip=slip)


def _body_solve(motions: list, where: str, notes: list[str], leg_length: float, what: str = "this bag",
                lead: str = "body_in_base auto", slip: bool = False) -> tuple[tuple[float, float, float], tuple[str, ...], object]:  # fmt: skip
    """``body_in_base: auto`` from motion rows (one bag's, or a session's), checked against legs of
    ``leg_length`` m and noted; ``slip``: base_link's sideslip fitted with it (:func:`slips`)."""
    from ..body_offset import solve_body_in_base

    if not motions:
        raise JouError(where, "body_in_base auto: no part of the reference to estimate it on; give body_in_base [x, y, yaw]")
    try:
        b = solve_body_in_base(motions, where, slip=slip)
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
    if slip:
        text += (f"; slip {b.slip * 1e3:+.2f} ± {b.sd_slip * 1e3:.2f} mrad per m/s² fitted with it" if b.slip_identified
                 else f"; {b.slip_note}" if b.slip_note else "")  # fmt: skip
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
    from ..clock import apply_clock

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
    from ..clock import DEFAULT_MIN_OVERLAP_S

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
    from ..clock import estimate_clock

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
                                                          where, notes, d0, slips(setup))  # fmt: skip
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


# --- what the sessions' estimates share: the test of a bag against the others ---------------------

#: A bag's own estimate disagrees with its session's when they differ by more than this many standard
#: errors of the difference (3.29: two-sided 0.1 %, so that a session of a few dozen bags that agree
#: names none by chance in most batches).
SESSION_Z = 3.29


def _birge(v: NDArray, w: NDArray, mean: float, wrap: bool) -> float:
    """The Birge ratio of values about their weighted mean (at least 1; 1 with fewer than 3): how much
    more they scatter than their precisions say. The others' scatter widens a bag's test, so that
    precisions understated alike for every bag do not name bags that agree."""
    if len(v) < 3:
        return 1.0
    d = np.angle(np.exp(1j * (v - mean))) if wrap else v - mean
    return max(1.0, math.sqrt(float(np.sum(w * d**2)) / (len(v) - 1)))


def _against_the_others(bags: list[str], value: NDArray, sd: NDArray, wrap: bool = False) -> list[tuple[str, float, float]]:
    """The bags whose own estimate differs from the precision-weighted mean of the other bags' by more
    than :data:`SESSION_Z` standard errors of the difference, widened by the others' Birge ratio
    (:func:`_birge`): (bag, difference, z). Against the others,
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
            scale = _birge(value[others], w, ref, wrap)
            for v, s_ in zip(value[mine], sd[mine]):
                d = float(np.angle(np.exp(1j * (v - ref)))) if wrap else float(v - ref)
                z = d / (scale * math.sqrt(s_**2 + 1.0 / float(np.sum(w))))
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


def _left_out_in_turn(fitted: list[tuple[str, float, float]], value: float) -> tuple[str, float] | None:
    """The bag whose leaving out moves the precision-weighted mean of ``(bag, value, sd)`` rows most, and
    by how much (its value without the bag minus ``value``); None with fewer than two bags. A calibration
    that holds a bag out keeps the session's pooled clock (estimated with it): this is the most the
    held-out bag's own parts put into it."""
    bags = list(dict.fromkeys(f[0] for f in fitted))
    if len(bags) < 2:
        return None
    worst = None
    for b in bags:
        rest = [f for f in fitted if f[0] != b]
        w = np.array([1.0 / f[2] ** 2 for f in rest])
        d = float(np.sum(w * np.array([f[1] for f in rest])) / np.sum(w)) - value
        if worst is None or abs(d) > abs(worst[1]):
            worst = (b, d)
    return worst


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


def _session_clock(streams: dict[str, PoseStreams], clocks_of, quantity: str, where: str,
                   notes: list[str]) -> tuple[float, float, dict]:  # fmt: skip
    """One clock ``quantity`` for a session — ``'rate'`` (``clock_rate: auto``) or ``'latency'`` (the
    offset of ``session.one_clock``) — and its 1σ: the precision-weighted mean of what its bags' parts
    fix alone (``clocks_of(bag, streams)``: the bag's clock models), the 1σ scaled up by the Birge ratio
    √(χ²/(n − 1)) when they scatter more than their precisions say (never down, :func:`_pooled`), each bag
    tested against the others (:func:`_against_the_others`) and noted, a bag whose motion fixes none
    taking the session's, said. Also the bags' own clock models (by bag; none for such a bag)."""
    rate = quantity == "rate"
    fitted, weak, models = [], [], {}
    for b, s in streams.items():
        try:
            models[b] = ms = clocks_of(b, s)
        except JouError as err:
            weak.append((b, err.what))
            continue
        if rate:
            fitted += [(b, m.rate, m.rate_precision) for m in ms if m is not None and m.rate_fitted and m.rate_precision > 0]
        else:
            fitted += [(b, m.offset_ns * 1e-9, m.offset_precision_s) for m in ms if m is not None and m.offset_precision_s > 0]
    if not fitted:
        if rate:
            why = weak[0][1] if weak else "no part fits a rate"
            raise JouError(where, f"clock_rate auto: no bag of the session fixes the rate alone ({why}); give clock_rate")
        why = weak[0][1] if weak else "no part fixes an offset"
        raise JouError(where, f"session.one_clock: no bag of the session fixes the clock offset alone ({why}); give clock_offset")
    v, sd, value, sd_value, chi2 = _pooled(fitted)
    spread = (f"from {len(fitted)} part(s) of {len({f[0] for f in fitted})} bag(s); their spread χ² {chi2:.1f} on "
              f"{len(fitted) - 1} dof")  # fmt: skip
    if rate:
        notes.append(f"{where}: clock_rate auto: {value:.6f} ({(value - 1) * 1e6:+.0f} ± {sd_value * 1e6:.1f} ppm) {spread}")
    else:
        notes.append(f"{where}: one clock (session.one_clock): latency {value:+.4f} s ± {sd_value * 1e3:.1f} ms {spread}")
    loo = _left_out_in_turn(fitted, value)
    if loo is not None:
        b, d = loo
        notes.append(f"{where}: {quantity} with each bag left out in turn: at most "
                     + (f"{d * 1e6:+.1f} ppm" if rate else f"{d * 1e3:+.2f} ms")
                     + f" from the pooled value (without {b}): what a bag held out of a calibration puts into the clock its own legs are cut with")  # fmt: skip
    for b, d, z in _against_the_others([f[0] for f in fitted], v, sd):
        size = f"rate differs from the other bags' by {d * 1e6:+.0f} ppm" if rate else \
            f"clock offset differs from the other bags' by {d * 1e3:+.1f} ms"  # fmt: skip
        notes.append(f"{where}: {b}: its own {size} ({z:+.1f} σ): list it in session.alone to estimate it alone, or in "
                     "session.leave_out")  # fmt: skip
    for b, why in weak:
        notes.append(f"{where}: {b}: its own motion does not fix the {'rate' if rate else 'clock offset'} ({why}): it takes the session's")
    return value, sd_value, models


# the parts of the stage in their own modules (imported last: they use the names above)
from .positions import align_positions, heading_half_window_m, point_track  # noqa: E402
from .sessions import align_session, shares  # noqa: E402
