"""A session's alignment: what its bags share, estimated once from all of them (one body, one clock
rate, or one latency), each bag's own estimate tested against it. Part of the third stage
(:mod:`jou_lib.pipeline.alignment`)."""

from __future__ import annotations


import numpy as np

from ...errors import JouError
from ...io.setup import PositionReference, Setup
from ..recording import PoseStreams
from . import (BODY_MAX_SD_YAW, _against_the_others, _session_clock, _with_session_rate, align, _aligned_parts, Alignment, base_from_body, body_max_sd_m,
    _body_motions, _body_solve, _fixed_clocks, leg_length_m, odometry_times, _signed_distance, slips)


# --- a session: what its bags share ------------------------------------------------------------------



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
    if isinstance(setup.reference, PositionReference):  # its point and the odometry's shape: jou_lib.pipeline.alignment.positions
        from .positions import align_position_session

        return align_position_session(streams, setup, name, refused)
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
    from ..clock import estimate_clock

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
    rate, sd_rate, _ = _session_clock(streams, lambda b, st: _clocks(st, parts[b], setup, None, body), "rate", where, notes)
    return rate, sd_rate


def _session_body(streams: dict[str, PoseStreams], parts: dict, clocks: dict, setup: Setup, where: str,
                  notes: list[str]) -> tuple[tuple[float, float, float], tuple[str, ...], object]:  # fmt: skip
    """One body pose for the session from every bag's motion together, each bag's own estimate tested
    against it."""
    from ..body_offset import solve_body_in_base

    motions = {}
    for b, s in streams.items():
        d_t, d_pose, _ = s.odometry.get("raw", s.odometry["filtered"])
        mapped = [(odometry_times(m, t, setup, s.where), None) for (t, _), m in zip(parts[b], clocks[b])]
        motions[b] = _body_motions(mapped, [pose for _, pose in parts[b]], d_t, _signed_distance(d_pose), s.where)
    everything = [m for ms in motions.values() for m in ms]
    d0 = leg_length_m(setup)
    body, undetermined, fit = _body_solve(everything, where, notes, d0, what="the session", lead="body_in_base auto (every bag together)",
                                          slip=slips(setup))  # fmt: skip
    own = {}
    for b, ms in motions.items():
        try:
            own[b] = solve_body_in_base(ms, b, slip=slips(setup)) if ms else None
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


def _session_latency(streams: dict[str, PoseStreams], parts: dict, setup: Setup, body, where: str,
                     notes: list[str]) -> tuple[float, float, dict]:  # fmt: skip
    """One clock offset (s) for the session and its 1σ: the precision-weighted mean of the offsets its
    bags' parts fix alone (at the setup's rate 1, on base_link's motion with ``body`` given, else on the
    body's), each tested against the others (:func:`_against_the_others`); the 1σ scaled up by the
    Birge ratio when they scatter more than their precisions say. Also the bags' own clock models (a
    bag whose motion fixes no offset has none: it takes the session's, said)."""
    return _session_clock(streams, lambda b, st: _clocks(st, parts[b], setup, setup.reference.clock_rate, body), "latency",
                          where, notes)  # fmt: skip
