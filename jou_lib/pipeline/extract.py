"""Many bags at once: :func:`extract_legs`, the stages of one bag (:mod:`jou_lib.pipeline.recording` →
:mod:`jou_lib.pipeline.alignment` → :mod:`jou_lib.pipeline.track` → :mod:`jou_lib.pipeline.legs`) applied
to every bag the inputs name (:mod:`jou_lib.pipeline.inputs`), in worker processes
(:mod:`jou_lib.pipeline.batch`), into one table of legs.

With triplets and events, a loop is a forward leg followed by the next, backward leg, and
:func:`extract_legs` keeps at most a baglist line's wanted count of complete loops per bag; with
other setups every usable leg is kept and ``loop`` is 0.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import pandas as pd

from ..errors import JouError
from ..io.baglist import Baglist, BaglistEntry
from ..io.formats.legs import _INT_COLUMNS, LEG_COLUMNS
from ..io.setup import Setup, as_setup
from .alignment import Alignment, align, align_session, shares
from .batch import bag_results
from .inputs import file_key, inputs_by_item, left_out, session_names, unique_baglists, unique_bags
from .legs import LegTrack, _leg_track, bag_legs, pair_loops, takes_loops
from .recording import PoseStreams, read_recording
from .track import aligned_track

__all__ = ["extract_legs", "session_alignments"]


class _BagResult(NamedTuple):
    legs: list[dict]
    skipped: list[dict]
    notes: list[str]
    side: str
    tracks: list[LegTrack] | None  # per leg of ``legs`` when asked for
    pooled: bool  # grouped by measured velocity (no commands): one trajectory over all bags
    imu_rule: bool  # a raw odometry to apply the IMU-state rule (§7) with
    loops: bool  # the legs are taken as loops (legs.takes_loops)


def _bag_legs(bag: Path, side: str | None, setup: Setup, cmd_decimals: int, salvage: bool, want_tracks: bool,
              alignment: Alignment | None = None) -> _BagResult:  # fmt: skip
    """Everything of one bag (the unit of work of :func:`extract_legs`, run in a worker process
    with ``jobs`` > 1); ``alignment``: its session's (:func:`session_alignments`), else its own."""
    recording = read_recording(bag, setup, salvage=salvage)
    if alignment is None and recording.streams is not None:
        alignment = align(recording.streams, setup)
    ref = aligned_track(recording, alignment, setup, side=side)
    notes = recording.notes + ref.notes
    legs, skip = bag_legs(recording, ref, setup, cmd_decimals)
    tracks = None
    if want_tracks:
        filt = recording.filtered
        raw = recording.raw or filt
        names = (raw.topic, filt.topic)
        tracks = [_leg_track(raw, filt, leg["t_start_ns"], leg["t_end_ns"], bag.name, leg["leg"], names) for leg in legs]
    return _BagResult(legs, skip, notes, ref.side, tracks, recording.command is None, recording.raw is not None,
                      takes_loops(ref, setup))  # fmt: skip


def _bag_streams(bag: Path, setup: Setup, salvage: bool) -> PoseStreams:
    """A bag's cleaned pose-reference streams (the first pass of a session's alignment)."""
    return read_recording(bag, setup, salvage=salvage).streams


def session_alignments(bags: list[Path], sessions: list[str], setup: Setup, *, jobs: int | None = 1,
                       salvage: bool = False, scheduler: str | None = None,
                       refused: dict[int, JouError] | None = None) -> tuple[list[Alignment | None], list[str]]:  # fmt: skip
    """The alignment of every bag with what its session shares (:func:`jou_lib.pipeline.alignment.align_session`),
    ``sessions[i]`` the session of ``bags[i]``; None for every bag when the setup shares nothing
    (:func:`jou_lib.pipeline.alignment.shares`). The streams are read in worker processes; the notes
    are the sessions'. ``refused``: given, a bag that its session refuses (its clock refuses the
    session's rate and it cannot be aligned alone) is put there by its index, its error, and its
    alignment is None; not given, the error is raised."""
    if not shares(setup) or len(set(sessions)) == len(sessions):  # nothing to share, or no session of two bags
        return [None] * len(bags), []
    streams = []
    with bag_results(_bag_streams, [(b, setup, salvage) for b in bags], bags, jobs, scheduler=scheduler) as results:
        for res in results:
            if isinstance(res, JouError):
                raise res
            streams.append(res)
    out: list[Alignment | None] = [None] * len(bags)
    notes: list[str] = []
    for name in dict.fromkeys(sessions):
        idx = [i for i, s in enumerate(sessions) if s == name]
        label = {i: bags[i].name for i in idx}
        if len(set(label.values())) < len(idx):  # two bags of one name in a session: their paths
            label = {i: str(bags[i]) for i in idx}
        lost: dict[str, JouError] = {}
        found, session_notes = align_session({label[i]: streams[i] for i in idx}, setup, name,
                                             refused=lost if refused is not None else None)  # fmt: skip
        notes += session_notes
        for i in idx:
            if label[i] in lost:
                refused[i] = lost[label[i]]
            else:
                out[i] = found[label[i]]
    return out, notes


def extract_legs(
    baglists: Iterable[Baglist | str | os.PathLike] | Baglist | str | os.PathLike,
    progress: bool = False,
    cmd_decimals: int = 3,
    *,
    setup: Setup | str | os.PathLike | None = None,
    return_tracks: bool = False,
    salvage: bool = False,
    jobs: int | None = 1,
    scheduler: str | None = None,
) -> pd.DataFrame | tuple[pd.DataFrame, list[LegTrack]]:
    """One row per leg of the baglists' bags (§5.4.3, §6.4.2), columns :data:`LEG_COLUMNS`.

    Each bag is read once. A bag given directly (not through a baglist) is a trajectory of its
    own, named by its file stem; a folder gives every bag in it, sorted by name. With
    ``groups.by: measured`` the groups are bins over all the bags given, whatever their titles
    (SPEC §5): every leg's ``trajectory`` is then the setup's name, and ``bag`` names its bag. With triplets and events, from each bag at most the baglist's
    wanted count of complete loops is taken, in order (a loop = a forward leg followed by the next,
    backward leg; a bag given directly: all of them), and ``loop`` counts them from 1 across the
    bags of a trajectory (a baglist title); with other setups every usable leg is taken and
    ``loop`` is 0. Legs that cannot be used (an unusable reference sample at either end, no motion,
    no odometry, an undecided IMU state) are skipped; with loops, a leg whose partner was skipped
    belongs to no complete loop and is left out too. Nothing of this is an error: it is reported
    in ``df.attrs['skipped']`` (dicts: baglist, bag, leg, t_start_ns, t_end_ns, reason) and as
    lines of text in ``df.attrs['notes']`` (a bag with fewer loops than wanted, legs left out,
    the clock offsets found, the IMU rule not applicable).
    A baglist given twice is read once, and a bag listed twice (in two baglists, or under two
    names: a symbolic or hard link) is counted once, where it is first listed; both are noted.

    Parameters
    ----------
    baglists : Baglist, baglist path, bag path or folder of bags, or several
    progress : bool
        Show a progress bar over the bags (stderr).
    cmd_decimals : int
        Decimals the median commanded velocities are rounded to.
    setup : Setup or path, optional
        Default: the thesis's Jackal (``data/setups/jackal_thesis.yaml``).
    return_tracks : bool
        Also return the odometry time series of every leg (:func:`leg_track`), read from the
        same pass over the bags: ``(df, tracks)`` with ``tracks[i]`` the leg of row ``i``.
    salvage : bool
        Read a ROS1 bag cut short up to its last complete chunk (reported in the notes).
    jobs : int or None
        Worker processes, one bag each (None: :func:`jou_lib.pipeline.batch.default_jobs`). The result does not depend
        on it.
    scheduler : str, optional
        A Dask distributed scheduler's address (or ``local:N``) to read the bags on instead
        (:func:`jou_lib.pipeline.batch.dask_results`); the result is the same.

    Raises
    ------
    JouError
        A missing bag topic (``BAG: TOPIC``, naming the topics present), an unreadable bag, a
        malformed baglist, or no leg at all.
    """
    setup = as_setup(setup)
    if isinstance(baglists, (str, os.PathLike, Baglist)):
        baglists = [baglists]
    by_item = inputs_by_item(baglists)  # each input read once: its baglists, and the sessions they form
    lists = [bl for _, ls in by_item for bl in ls]
    if not lists:
        raise JouError("extract", "no baglist given")
    notes: list[str] = []
    lists = unique_baglists(lists, notes)
    work = left_out(unique_bags(lists, notes), setup.session, notes)
    session_of = session_names(by_item, setup.session, setup.name)
    sessions = [session_of[file_key(entry.bag)] for _, entry in work]
    refused: dict[int, JouError] = {}
    alignments, session_notes = session_alignments([e.bag for _, e in work], sessions, setup, jobs=jobs, salvage=salvage,
                                                   scheduler=scheduler, refused=refused)  # fmt: skip
    notes += session_notes
    if refused:  # left out like a leave_out (its session's notes say so); every bag refused: the first one's error
        if len(refused) == len(work):
            raise refused[min(refused)]
        keep = [i for i in range(len(work)) if i not in refused]
        work, sessions, alignments = [work[i] for i in keep], [sessions[i] for i in keep], [alignments[i] for i in keep]
    args = [(entry.bag, bl.side, setup, cmd_decimals, salvage, return_tracks, al) for (bl, entry), al in zip(work, alignments)]
    rows: list[dict] = []
    skipped: list[dict] = []
    tracks: list[LegTrack] = []
    loop_no: dict[str, int] = {}
    imu_rule, loops_rule = True, False
    with bag_results(_bag_legs, args, [entry.bag for _, entry in work], jobs, progress=progress, salvage=salvage,
                     scheduler=scheduler) as results:  # fmt: skip
        for (bl, entry), session, res in zip(work, sessions, results):
            if isinstance(res, JouError):
                raise res
            imu_rule &= res.imu_rule
            loops_rule = res.loops
            for leg, loop, track in _taken(bl, entry, res, loops_rule, loop_no, notes, skipped):
                # measured groups are bins over all the bags given (SPEC §5): one trajectory, the setup's name
                # (the bag column keeps each leg's bag); command groups keep the baglist title or the bag stem
                title = setup.name if res.pooled else bl.title
                rows.append({"trajectory": title, "side": bl.side or res.side, "baglist": _baglist_name(bl), "loop": loop,
                             "session": session, **leg})  # fmt: skip
                if return_tracks:
                    tracks.append(track)
    if not imu_rule:
        notes.append(f"{setup.where('topics')}: no odom_raw: the IMU-state rule (§7) cannot be applied, every leg counts as imu_ok")
    if not rows:
        why = "; ".join(sorted({s["reason"] for s in skipped})) or ("no Leica measurements" if loops_rule else "no reference samples")
        what = "complete loop of legs" if loops_rule else "usable leg"
        raise JouError(", ".join(str(b.path) for b in lists), f"no {what} found ({why})")
    df = pd.DataFrame(rows, columns=list(LEG_COLUMNS))
    df = df.astype({c: "int64" for c in _INT_COLUMNS} | {"imu_ok": bool})
    df.attrs["skipped"] = skipped
    df.attrs["notes"] = notes
    df.attrs["source_files"] = [b.path.name for b in lists]
    df.attrs["setup"] = setup.name
    df.attrs["sessions"] = {entry.bag.name: s for (_, entry), s in zip(work, sessions)}
    return (df, tracks) if return_tracks else df


def _baglist_name(bl: Baglist) -> str:
    return bl.path.name if bl.entries[0].line else ""


def _taken(bl: Baglist, entry: BaglistEntry, res: _BagResult, loops_rule: bool, loop_no: dict[str, int], notes: list[str],
           skipped: list[dict]) -> list[tuple[dict, int, LegTrack | None]]:  # fmt: skip
    """The legs of one bag's result taken into the table, (leg, loop, its track); what is skipped or
    left out is added to ``skipped`` and ``notes``; ``loop_no`` counts the loops per trajectory."""
    blname = _baglist_name(bl)
    notes.extend(res.notes)
    for s in res.skipped:
        skipped.append({"baglist": blname, **s})
        notes.append(f"{entry.bag.name}: leg {s['leg']} skipped: {s['reason']}")
    track_of = {leg["leg"]: tr for leg, tr in zip(res.legs, res.tracks)} if res.tracks is not None else {}
    if not loops_rule:
        return [(leg, 0, track_of.get(leg["leg"])) for leg in res.legs]
    loops, orphans = pair_loops(res.legs)
    for o in orphans:
        skipped.append({"baglist": blname, **{k: o[k] for k in ("bag", "leg", "t_start_ns", "t_end_ns")},
                        "reason": f"{o['direction']} leg in no complete loop"})  # fmt: skip
        notes.append(f"{entry.bag.name}: leg {o['leg']} ({o['direction']}) left out: in no complete loop")
    wanted = entry.loops or len(loops)
    if len(loops) < wanted:
        notes.append(f"{bl.path.name}:{entry.line}: {entry.bag.name} has {len(loops)} complete loops, "
                     f"{entry.loops} wanted; all {len(loops)} taken")  # fmt: skip
    elif len(loops) > wanted:
        notes.append(f"{bl.path.name}:{entry.line}: {entry.bag.name} has {len(loops)} complete loops, "
                     f"the first {entry.loops} taken")  # fmt: skip
    chosen = []
    for fwd, bwd in loops[:wanted]:
        loop_no[bl.title] = loop_no.get(bl.title, 0) + 1
        chosen += [(fwd, loop_no[bl.title], track_of.get(fwd["leg"])), (bwd, loop_no[bl.title], track_of.get(bwd["leg"]))]
    return chosen
