"""The alignment of a position reference (``kind: position``: a GNSS antenna, a prism): its clock on
the speed alone, and its point in base_link with the odometry's shape error (:mod:`jou_lib.pipeline.point_offset`).
Part of the third stage (:mod:`jou_lib.pipeline.alignment`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ...errors import JouError
from ...io.setup import Setup
from ..recording import PoseStreams
from . import (BODY_MAX_SD_FRACTION, BODY_MAX_TURN, _against_the_others, _session_clock, _with_session_rate, _aligned_parts, Alignment, body_max_sd_m,
    _fixed_clocks, leg_length_m, odometry_times, slips)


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


def _clocks_for(streams: PoseStreams, parts: list, setup: Setup, point: tuple[float, float], rate, judged: bool = True) -> list:
    """Each part's clock on the speed alone: the point's speed by the reference against the same point's
    by the odometry, smoothed as the positions' noise needs; None per part with the setup's offset.
    ``judged``: refused when its precision misplaces a leg's end beyond the limits (else a clock for an
    estimate that carries its precision: the point's, a session's pooled rate). The line through the
    parts' offsets weighs them alike (``part_weights='equal'``: their HAC precisions do not hold on a
    heavily smoothed speed, :func:`jou_lib.pipeline.clock.model._line_equal`), and the whole record's
    jackknife 1σ has Student's coverage factor (:attr:`~jou_lib.pipeline.clock.ClockSearch.jackknife_t`)."""
    from ..clock import ClockSearch, estimate_clock, noise_sd, smoothing_for_noise
    from ..recording import median_period_ns

    ref, where = setup.reference, streams.where
    if ref.clock_offset is not None:
        return [None] * len(parts)
    o_t, o_pose, _ = streams.odometry["filtered"]
    odo_point = point_track(o_pose, point)
    out = []
    for k, (t, pos) in enumerate(parts):
        smooth = smoothing_for_noise(math.hypot(noise_sd(pos[:, 0]), noise_sd(pos[:, 1])) / math.sqrt(2.0), median_period_ns(t) * 1e-9)
        out.append(estimate_clock(t, pos, o_t, odo_point, rate=rate, search_s=ref.clock_search,
                                  where=where if len(parts) == 1 else f"{where} (part {k + 1} of {len(parts)})",
                                  leg_length_m=leg_length_m(setup) if judged else None, search=ClockSearch(smooth_s=smooth, jackknife_t=True),
                                  part_weights="equal"))  # fmt: skip
    return out


def _first_clocks(streams: PoseStreams, parts: list, setup: Setup) -> list:
    """A first clock on the axle's motion, for the point's first estimate (not judged against the legs:
    the point's precision carries the clock's): the point's lever skews the speed in turns, which can
    look like a drift of the clock; then with the rate free."""
    try:
        return _clocks_for(streams, parts, setup, (0.0, 0.0), setup.reference.clock_rate, judged=False)
    except JouError as err:
        try:
            return _clocks_for(streams, parts, setup, (0.0, 0.0), None, judged=False)
        except JouError:
            raise err from None


def _run(streams: PoseStreams, parts: list, clocks: list, setup: Setup, shared: str | None = None) -> tuple[tuple, dict]:
    """One bag's data for :func:`jou_lib.pipeline.point_offset.solve_point_in_base`: its odometry, its
    reference on the odometry's clock within the odometry's span, cut into windows of twice the heading
    half-window of path; and its clock's error modes at those samples (:func:`clock_modes`)."""
    o_t, o_pose, _ = streams.odometry["filtered"]
    span = 2.0 * heading_half_window_m(setup)
    ts, xys, wins, first, modes = [], [], [], 0, {}
    for k, ((t, pos), model) in enumerate(zip(parts, clocks)):
        tm = odometry_times(model, t, setup, streams.where)
        inside = (tm >= o_t[0]) & (tm <= o_t[-1])
        tm, xy = tm[inside], pos[inside, :2]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])  # the noise's path too: windows only
        cut = np.floor(s / span).astype(np.int64)
        at = sum(len(x) for x in ts)
        for name, shift in clock_modes(model, tm, f"{streams.where} part {k}", shared).items():
            modes.setdefault(name, np.zeros(0))
            modes[name] = np.concatenate([modes[name], np.zeros(at - len(modes[name])), shift])
        ts.append(tm)
        xys.append(xy)
        wins.append(first + cut)
        first += int(cut.max()) + 1 if len(cut) else 0
    n = sum(len(x) for x in ts)
    modes = {name: np.concatenate([v, np.zeros(n - len(v))]) for name, v in modes.items()}
    return (o_t, o_pose, np.concatenate(ts), np.concatenate(xys), np.concatenate(wins)), modes


def clock_modes(model, tm: NDArray[np.int64], name: str, shared: str | None = None) -> dict[str, NDArray[np.float64]]:
    """A part's clock's independent error modes at its samples (odometry-clock stamps ``tm``), for the
    point's consider covariance (:func:`jou_lib.pipeline.point_offset.solve_point_in_base`): mode → the
    1σ shift (s) of each sample's time. The offset where the alignment fixes it (its information time,
    :attr:`~jou_lib.pipeline.clock.ClockAlignment.precision_s`) and, with a rate fitted or the session's,
    the rate's ``σ_rate (t − t_info) / rate²``; without a rate's 1σ, the offset's stated 1σ. A clock
    given by the setup (None) has none. ``shared``: the session's rate (``"rate"``) or latency
    (``"latency"``) is one error for every bag of the session, its mode named alike in each."""
    if model is None:
        return {}
    al = model.alignment
    if not math.isfinite(model.rate_precision) or al.info_time_ns is None:
        key = "session latency" if shared == "latency" else f"{name} offset"
        return {key: np.full(len(tm), float(model.offset_precision_s))}
    rate_key = "session rate" if shared == "rate" else f"{name} rate"
    return {f"{name} offset": np.full(len(tm), float(al.precision_s)),
            rate_key: (tm - al.info_time_ns) * 1e-9 * float(model.rate_precision) / model.rate**2}  # fmt: skip


def _judged(b, setup: Setup, where: str, notes: list[str], what: str = "this bag", given: tuple[float, float] | None = None
            ) -> tuple[tuple[float, float], tuple[str, ...]]:  # fmt: skip
    """The point to use from an estimate ``b`` (:class:`~jou_lib.pipeline.point_offset.PointOffset`): a
    component whose 1σ exceeds the legs' limit (:func:`body_max_sd_m`) undetermined (0 used); noted
    with the odometry's shape error fitted with it."""
    d0, span = leg_length_m(setup), 2.0 * heading_half_window_m(setup)
    scale, gain, drift = b.shape
    shape = f"; the odometry's shape fitted with it: distance ×{1 + scale:.4f}, turning ×{1 + gain:.4f}, drift {drift * 1e3:+.2f} mrad/m"
    if given is not None:
        notes.append(f"{where}: point_in_base [{given[0]:g}, {given[1]:g}] (from the setup){shape}")
        return given, ()
    ok = {"x": b.sd_x <= body_max_sd_m(d0), "y": b.sd_y <= body_max_sd_m(d0)}
    undetermined = tuple(c for c in ("x", "y") if not ok[c])

    def comp(name: str, v: float, sd: float) -> str:
        if ok[name]:
            return f"{name} {v * 1e3:+.1f} ± {sd * 1e3:.1f} mm"
        return (f"{name} undetermined by {what}'s motion (±{sd * 1e3:.0f} mm, limit {100 * BODY_MAX_SD_FRACTION:g} % of a "
                f"{d0:g} m leg; it needs turns): 0 used")  # fmt: skip

    text = (f"{where}: point_in_base auto: {comp('x', b.x, b.sd_x)}, {comp('y', b.y, b.sd_y)} ({b.windows} turning windows of "
            f"{span:g} m, residual {b.sigma_m * 1e3:.1f} mm){shape}")  # fmt: skip
    if undetermined:
        text += (f"; an error δ in {' and '.join(undetermined)} changes a leg's error by 2 sin(|Δθ|/2)·|δ|: legs turning by more "
                 f"than {BODY_MAX_TURN:g} rad are skipped")  # fmt: skip
    notes.append(text)
    return (b.x if ok["x"] else 0.0, b.y if ok["y"] else 0.0), undetermined


def _setup_notes(clocks: list, setup: Setup, where: str, notes: list[str]) -> None:
    ref = setup.reference
    notes.extend(m.summary() for m in clocks if m is not None)
    if ref.clock_offset is not None and (ref.clock_offset or ref.clock_rate != 1.0):
        rate = f", rate {ref.clock_rate:g}" if ref.clock_rate != 1.0 else ""
        notes.append(f"{where}: clock offset {ref.clock_offset:+.6f} s{rate} (from the setup)")


def _solve(runs: list[tuple[tuple, dict]], given: tuple[float, float] | None, setup: Setup):
    """:func:`jou_lib.pipeline.point_offset.solve_point_in_base` on runs of :func:`_run` (with their clocks' error modes)."""
    from ..point_offset import solve_point_in_base

    return solve_point_in_base([r for r, _ in runs], given, slip=slips(setup), clock_modes=[m for _, m in runs])


def align_positions(streams: PoseStreams, setup: Setup) -> Alignment:
    """One bag's position reference: its clock on the speed alone (:func:`_clocks_for`) and its point in
    base_link (given, or ``point_in_base: auto``) with the odometry's shape error
    (:mod:`jou_lib.pipeline.point_offset`), after which the clock is fitted again on the point's motion."""
    ref, where = setup.reference, streams.where
    notes: list[str] = []
    parts = _aligned_parts(streams, setup, notes)
    given = ref.point_in_base
    clocks = _clocks_for(streams, parts, setup, given, ref.clock_rate) if given is not None else _first_clocks(streams, parts, setup)
    fit = _solve([_run(streams, parts, clocks, setup)], given, setup)
    if given is None:  # the clock again at the point, and the point again with that clock (far more precise than the axle's)
        clocks = _clocks_for(streams, parts, setup, _judged(fit, setup, where, [])[0], ref.clock_rate)
        fit = _solve([_run(streams, parts, clocks, setup)], given, setup)
    point, undetermined = _judged(fit, setup, where, notes, given=given)
    _setup_notes(clocks, setup, where, notes)
    return Alignment(parts, clocks, (float(point[0]), float(point[1]), 0.0), undetermined, fit, notes)


def align_position_session(streams: dict[str, PoseStreams], setup: Setup, name: str,
                           refused: dict[str, JouError] | None = None) -> tuple[dict[str, Alignment], list[str]]:  # fmt: skip
    """A session's position references: one point in base_link and one odometry shape error from every
    bag's track together (the antenna does not move on the robot within a session; the shape error is
    the robot's), each bag's own point tested against the other bags' (:func:`._against_the_others`),
    each bag's clock its own (or the session's rate, or latency: :func:`_session_clocks`). The point is
    fitted on first clocks (the axle's), then again on the clocks found at it, with their errors in its
    precision. A bag in ``session.alone`` (or a session of one bag) is aligned alone. A bag whose clock
    cannot be fitted is put in ``refused`` when given (named in the notes), else raised."""
    out: dict[str, Alignment] = {}
    notes: list[str] = []

    def refuse(b: str, err: JouError) -> None:
        if refused is None:
            raise err
        refused[b] = err
        notes.append(f"session {name}: {b} refused: {err}")

    alone = [b for b in streams if b in setup.session.alone or len(streams) == 1]
    for b in alone:
        try:
            out[b] = align_positions(streams[b], setup)
        except JouError as err:
            refuse(b, err)
    notes += [f"session {name}: {b}: estimated alone (session.alone)" for b in alone if len(streams) > 1]
    given, parts, part_notes, first, borrow = setup.reference.point_in_base, {}, {}, {}, {}
    for b in (b for b in streams if b not in alone):
        part_notes[b] = []
        parts[b] = _aligned_parts(streams[b], setup, part_notes[b])
        try:  # a first clock of its own, for the point: a bag that cannot fix one alone borrows the session's later
            first[b] = (_clocks_for(streams[b], parts[b], setup, given, setup.reference.clock_rate, judged=False)
                        if given is not None else _first_clocks(streams[b], parts[b], setup))  # fmt: skip
        except JouError as err:
            borrow[b] = err
    if not first:
        for b, err in borrow.items():
            refuse(b, err)
        return out, notes
    where = f"session {name} ({len(first) + len(borrow)} bags)"
    notes += [f"{where}: {b}: its own clock does not fit alone ({err.what}): left out of the point's estimate" for b, err in borrow.items()]
    fit = _solve([_run(streams[b], parts[b], c, setup) for b, c in first.items()], given, setup)
    point = _judged(fit, setup, where, [], "the session", given)[0]
    clocks, shared, own_notes = _session_clocks({b: streams[b] for b in streams if b in first or b in borrow}, parts, setup, point,
                                                (where, notes, refuse), len(first) > 1)  # fmt: skip
    runs = {b: _run(streams[b], parts[b], clocks[b], setup, shared) for b in first if b in clocks}
    if given is None and runs:  # the point again, on the clocks found at it
        fit = _solve(list(runs.values()), given, setup)
    point, undetermined = _judged(fit, setup, where, notes, "the session", given)
    if given is None and len(runs) > 1:
        _points_against_the_others(runs, undetermined, setup, where, notes)
    for b, cl in clocks.items():
        own = list(part_notes[b]) + own_notes.get(b, [])
        if not own_notes.get(b):
            _setup_notes(cl, setup, streams[b].where, own)
        out[b] = Alignment(parts[b], cl, (float(point[0]), float(point[1]), 0.0), undetermined, fit, own)
    return {b: out[b] for b in streams if b in out}, notes


def _session_clocks(streams: dict[str, PoseStreams], parts: dict, setup: Setup, point: tuple[float, float], said: tuple,
                    pool: bool) -> tuple[dict[str, list], str | None, dict[str, list[str]]]:  # fmt: skip
    """Each bag's clocks at the session's point: at the session's latency (``session.one_clock``,
    :func:`_one_latency`), at the session's rate (``clock_rate: auto`` and ``pool``, :func:`_session_rate`),
    or its own. ``said``: (where, the session's notes, refuse(bag, error)). Returns the clocks by bag,
    what the bags' clocks share (``"latency"``, ``"rate"`` or None: the point's consider modes) and notes
    by bag that replace the clocks' own summaries."""
    where, notes, refuse = said
    if setup.session.one_clock:
        clocks, own = _one_latency(streams, parts, setup, point, where, notes)
        return clocks, "latency", own
    rate, sd_rate = setup.reference.clock_rate, None
    if rate is None and setup.reference.clock_offset is None and pool:  # clock_rate auto: one rate per session
        rate, sd_rate = _session_rate(streams, parts, setup, point, where, notes)
    out = {}
    for b, st in streams.items():
        try:
            out[b] = [_with_session_rate(m, sd_rate) for m in _clocks_for(st, parts[b], setup, point, rate)]
        except JouError as err:
            refuse(b, err)
    return out, ("rate" if sd_rate is not None else None), {}


def _points_against_the_others(runs: dict, undetermined: tuple[str, ...], setup: Setup, where: str, notes: list[str]) -> None:
    """Each bag's own point (its run alone, :func:`jou_lib.pipeline.point_offset.solve_point_in_base`)
    tested against the other bags' (:func:`._against_the_others`), per component the session fixes; a
    bag whose own motion does not fix a component takes the session's, said."""

    own = {b: _solve([r], None, setup) for b, r in runs.items()}
    max_sd = body_max_sd_m(leg_length_m(setup))
    for c in ("x", "y"):
        if c in undetermined:
            continue
        fixed = [b for b, o in own.items() if getattr(o, f"sd_{c}") <= max_sd]
        lent = [b for b in own if b not in fixed]
        if lent:
            notes.append(f"{where}: {', '.join(lent)}: its own motion does not fix the point's {c}: it takes the session's")
        for b, d, z in _against_the_others(fixed, np.array([getattr(own[b], c) for b in fixed]),
                                           np.array([getattr(own[b], f"sd_{c}") for b in fixed])):  # fmt: skip
            notes.append(f"{where}: {b}: its own point {c} differs from the other bags' by {d * 1e3:+.1f} mm ({z:+.1f} σ; the "
                         "antenna moved, or another robot?): list it in session.alone to estimate it alone, or in session.leave_out")  # fmt: skip


def _session_rate(streams: dict[str, PoseStreams], parts: dict, setup: Setup, point: tuple[float, float], where: str,
                  notes: list[str]) -> tuple[float, float]:  # fmt: skip
    """``clock_rate: auto`` for a position reference's session: one rate (a crystal's) fitted through every
    bag's parts together (:func:`jou_lib.pipeline.clock.common_rate`: a line per bag, one slope; each bag's
    own clock fitted on the speed at the session's point, not judged against the legs: the session's rate
    is, when each bag is aligned at it); each bag's own rate tested against the others' (:func:`._session_clock`);
    a bag whose motion fixes none takes it, and so, said, does a bag whose own rate would misplace its
    legs' ends beyond the limits."""
    from ..clock import MAX_CLOCK_ERROR_FRACTION, MAX_CLOCK_ERROR_RAD, common_rate

    said: list[str] = []
    rate, sd_rate, models = _session_clock(streams, lambda b, st: _clocks_for(st, parts[b], setup, point, None, judged=False),
                                           "rate", where, said)  # fmt: skip
    common = common_rate([m for ms in models.values() for m in ms if m is not None and m.rate_fitted])
    if common is not None:  # one line through every bag's parts: the rate and its 1σ (the bags' own are tested above)
        rate, sd_rate, used = common
        lead = f"{where}: clock_rate auto:"
        said = [f"{lead} {rate:.6f} ({(rate - 1) * 1e6:+.0f} ± {sd_rate * 1e6:.1f} ppm), one line with a common slope "
                f"through {used} parts of {len(models)} bag(s) (the bags' own rates: " + n[len(lead):].strip() + ")"
                if n.startswith(lead) else n for n in said]  # fmt: skip
    notes += said
    max_m = MAX_CLOCK_ERROR_FRACTION * leg_length_m(setup)
    for b, ms in models.items():
        worst = max((m.leg_end_error for m in ms if m is not None), key=lambda e: e[0] / max_m + e[1] / MAX_CLOCK_ERROR_RAD,
                    default=(0.0, 0.0))  # fmt: skip
        if worst[0] > max_m or worst[1] > MAX_CLOCK_ERROR_RAD:
            notes.append(f"{where}: {b}: its own clock does not fit alone (its own rate misplaces a leg's end by up to "
                         f"{worst[0] * 1e3:.1f} mm and turns its heading by {worst[1] * 1e3:.1f} mrad, beyond the limits "
                         f"{max_m * 1e3:g} mm and {MAX_CLOCK_ERROR_RAD * 1e3:g} mrad): it takes the session's rate")  # fmt: skip
    return rate, sd_rate


def _one_latency(streams: dict[str, PoseStreams], parts: dict, setup: Setup, point: tuple[float, float], where: str,
                 notes: list[str]) -> tuple[dict[str, list], dict[str, list[str]]]:  # fmt: skip
    """``session.one_clock`` for a position reference (both recordings stamped by one clock, as a GNSS
    receiver read by the robot's computer): each bag's offset on the speed alone at the session's point,
    pooled into one latency (precision-weighted, Birge-scaled: :func:`._pooled`), each bag tested against
    the others, and every bag's clock at the session's latency (:func:`._fixed_clocks`): the clocks by
    bag and each bag's note."""
    offset, sd_offset, models = _session_clock(streams, lambda b, st: _clocks_for(st, parts[b], setup, point, 1.0), "latency",
                                               where, notes)  # fmt: skip
    clocks, own = {}, {}
    for b, st in streams.items():
        clocks[b] = _fixed_clocks(st.where, parts[b], models.get(b), models, offset, sd_offset)
        own[b] = [f"{st.where}: clock offset {offset:+.4f} s ± {sd_offset * 1e3:.1f} ms: the session's latency "
                  "(session.one_clock: one clock stamps both recordings)"]  # fmt: skip
    return clocks, own
