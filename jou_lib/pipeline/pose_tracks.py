"""Legs of a recording with a **pose reference** (a trajectory: Vicon, RTK, a TUM file), followed all
along: the odometry and the reference at checkpoints every so many metres into each leg, and the
clock offsets that put the reference on the odometry's clock, with how well they agree.

A triplet reference (the thesis, §4.6.1) measures at the stops only; a pose reference gives the
reference pose all along a leg, so the model's prediction can be checked at several distances
into it (:func:`leg_tracks`), as notebook 05 does with the simulator's intermediate Leica
measurements. The legs are those of :func:`jou_lib.pipeline.legs.extract_bag_legs` for the setup (a
``distance`` split; the leg length may be overridden), and the tracks are
:class:`CheckpointTrack` records, ready for
:func:`jou_lib.studies.validation.accumulate_tracks`:

* **checkpoints**: the reference samples of the leg at which the reference's path length since the
  leg start first reaches ``every``, ``2·every``, … (accumulated as the leg split does,
  :func:`jou_lib.pipeline.track.path_length` with the setup's ``min_step``), and the leg end;
* **the reference**: ``T_ref(start)⁻¹ T_ref(checkpoint)`` (4.51), base_link's pose (the tracked
  body through ``body_in_base``), its stamps on the odometry's clock (the setup's clock offset,
  or the estimate — both as :func:`jou_lib.pipeline.track.reference_track` applies them);
* **the odometry**: interpolated by header stamp at the leg start, at each of its own samples
  during the leg and at each checkpoint (positions linearly, the heading continuous), reset at the
  leg start (``T_odo[0] = I``) — the same rule as for the leg ends in :mod:`jou_lib.pipeline.legs`, so the
  last checkpoint's error is the leg's ``e_*`` (or ``raw_e_*`` with ``odometry='raw'``).

:func:`clock_offsets` re-estimates the reference's clock offset per bag against both odometries
(:func:`jou_lib.pipeline.clock.estimate_clock`), with each signal's own offset: their spread shows a
systematic uncertainty the jackknife precision does not contain. :func:`body_offsets` estimates the
tracked body's pose in base_link per bag (:func:`jou_lib.pipeline.body_offset.estimate_body_in_base`), to set
beside the one ``body_in_base`` a setup states for all of them, and :func:`loto_body_offsets` for each
bag the one the other bags give (leave one trial out); :func:`reframe_tracks` re-expresses tracks in
the base frame of another ``body_in_base`` (:func:`body_frame_change`).

Reads bags through :mod:`jou_lib.io.bags`; the rest is numpy.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import JouError
from ..io.formats.legs import LEG_COLUMNS
from ..core.geometry import p, se2, se2_inv, yaw_from_quaternion
from .legs import extract_bag_legs
from .track import path_length, reference_path, reference_track
from ..io.setup import PoseReference, PositionReference, Setup, as_setup

__all__ = ["CheckpointTrack", "ODOMETRIES", "OdometryTrack", "checkpoint_samples", "leg_tracks", "clock_offsets", "body_motions",
           "body_offsets", "loto_body_offsets", "body_frame_change", "reframe_tracks"]

@dataclass
class CheckpointTrack:
    """One leg's odometry and its reference checkpoints (from a bag, or simulated).

    ``T_odo``: the filtered odometry's poses (n, 3, 3) from the leg start (reset there, so
    ``T_odo[0] = I``); ``index``: the odometry sample of each checkpoint (m,); ``T_ref``: the
    reference motion from the leg start to each checkpoint (m, 3, 3), eqs. (4.47)–(4.51);
    ``distance``: the odometry's path length there (m); the last checkpoint is the leg end.
    """

    trajectory: str
    side: str
    vx: float
    vtheta: float
    imu_ok: bool
    T_odo: NDArray[np.float64]
    index: NDArray[np.int64]
    T_ref: NDArray[np.float64]
    distance: NDArray[np.float64]
    bag: str = ""
    leg: int = 0
    loop: int = 0

    @property
    def errors(self) -> NDArray[np.float64]:
        """e = p(T_L⁻¹ T_O) (4.54) at every checkpoint, (m, 3)."""
        return p(se2_inv(self.T_ref) @ self.T_odo[self.index])

    @property
    def direction(self) -> str:
        return "forward" if self.vx >= 0 else "backward"


#: Which odometry of a setup a track follows: its ``topics.odom_filtered`` or ``topics.odom_raw``.
ODOMETRIES = ("filtered", "raw")


class OdometryTrack:
    """An odometry's poses by header stamp: sorted (stable), repeated stamps dropped (the first
    kept), the heading unwrapped; :meth:`at` interpolates (positions linearly, the heading along
    the continuous angle), NaN outside the stamps' span."""

    def __init__(self, df: pd.DataFrame) -> None:
        t = df["stamp_ns"].to_numpy(np.int64)
        order = np.argsort(t, kind="stable")
        t = t[order]
        keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
        yaw = yaw_from_quaternion(*(df[c].to_numpy(float)[order] for c in ("qx", "qy", "qz", "qw")))
        self.t_ns = t[keep]
        self.pose = np.column_stack([df["x"].to_numpy(float)[order], df["y"].to_numpy(float)[order], yaw])[keep]
        if len(self.pose):
            self.pose[:, 2] = np.unwrap(self.pose[:, 2])

    def at(self, t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
        """[x, y, θ] (n, 3) at stamps ``t_ns`` (int ns on the odometry's clock)."""
        q = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        out = np.full((len(q), 3), np.nan)
        if len(self.t_ns) >= 2:
            inside = (q >= self.t_ns[0]) & (q <= self.t_ns[-1])
            x = (q[inside] - self.t_ns[0]).astype(float)  # relative ns: exact enough in float
            tt = (self.t_ns - self.t_ns[0]).astype(float)
            for c in range(3):
                out[inside, c] = np.interp(x, tt, self.pose[:, c])
        return out


def checkpoint_samples(s: NDArray[np.float64], every: float) -> NDArray[np.int64]:
    """Indices of the checkpoints of one leg from its reference path length ``s`` (m, from 0 at the
    leg start, non-decreasing): the first sample with ``s ≥ k·every`` for k = 1, 2, …, and the last
    sample (the leg end); a mark first reached at the last sample is the leg end itself.

    >>> checkpoint_samples(np.array([0.0, 0.3, 0.6, 0.9, 1.2, 1.53]), 0.5).tolist()
    [2, 4, 5]
    """
    s = np.asarray(s, dtype=float)
    if every <= 0:
        raise ValueError(f"every must be positive, got {every}")
    marks = np.arange(1, int(np.floor(s[-1] / every)) + 1) * every
    idx = np.searchsorted(s, marks - 1e-12, side="left")  # the split's rule (jou_lib.pipeline.legs)
    idx = np.unique(idx[idx < len(s) - 1])
    return np.concatenate([idx, [len(s) - 1]]).astype(np.int64)


def _topics(setup: Setup) -> list[str]:
    t, ref = setup.topics, setup.reference
    out = [t.odom_filtered] + ([t.odom_raw] if t.odom_raw else [])
    if ref.topic is not None:
        out.append(ref.topic)
    return list(dict.fromkeys(out))


def _read(bag: Path, setup: Setup) -> dict[str, pd.DataFrame]:
    from .recording import read_named

    return read_named(bag, list(_topics(setup)))  # the setup's names, recorded with or without the leading slash


def _track(leg: dict, ref, odo: OdometryTrack, every: float, min_step: float, side: str, trajectory: str,
           path=None) -> CheckpointTrack:  # fmt: skip
    t0, t1 = int(leg["t_start_ns"]), int(leg["t_end_ns"])
    a = int(np.searchsorted(ref.t_ns, t0, side="left"))
    b = int(np.searchsorted(ref.t_ns, t1, side="left"))
    if ref.step_m > 0:  # the path the leg split used (chords of the reference's noise, smoothed)
        all_idx, s_all, _ = path
        lo, hi = np.searchsorted(all_idx, a), np.searchsorted(all_idx, b, side="right")
        idx, s = all_idx[lo:hi], s_all[lo:hi] - s_all[lo]
    else:
        usable = np.array([ref.problems[k] is None for k in range(a, b + 1)])
        idx = a + np.flatnonzero(usable)
        s = path_length(ref.T[idx, :2, 2], min_step)
    cp = idx[checkpoint_samples(s, every)]
    t_cp = ref.t_ns[cp]
    inner = odo.t_ns[(odo.t_ns > t0) & (odo.t_ns < t1)]
    times = np.unique(np.concatenate([[t0], inner, t_cp]))
    pose = odo.at(times)
    if not np.all(np.isfinite(pose)):
        raise JouError(f"{leg['bag']}: leg {leg['leg']}", "the odometry does not cover the leg")
    T = se2(pose[:, 0], pose[:, 1], pose[:, 2])
    T_odo = se2_inv(T[0]) @ T
    index = np.searchsorted(times, t_cp).astype(np.int64)
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(T_odo[:, :2, 2], axis=0).T))])
    T_ref = se2_inv(ref.T[a]) @ ref.T[cp]
    return CheckpointTrack(trajectory, side, float(leg["vx"]), float(leg["vtheta"]), bool(leg["imu_ok"]), T_odo, index,
                    T_ref, dist[index], str(leg["bag"]), int(leg["leg"]), 0)  # fmt: skip


def leg_tracks(
    bags: Iterable[str | os.PathLike] | str | os.PathLike,
    setup: Setup | str | os.PathLike,
    *,
    length: float | None = None,
    every: float | None = None,
    odometry: str = "filtered",
    side: str = "LEFT",
) -> tuple[pd.DataFrame, list[CheckpointTrack]]:
    """The legs of pose-referenced bags and their tracks, with checkpoints every ``every`` metres.

    Parameters
    ----------
    bags : path or paths
        ROS bags; each is a trajectory of its own, named by its file stem (as ``jou extract``).
    setup : Setup or path
        A setup with a ``pose`` reference and a ``distance`` leg split.
    length : float, optional
        Leg length (m) instead of the setup's ``legs.length`` (the legs' ``d0`` column follows it).
    every : float, optional
        Checkpoint spacing (m) along the reference's path; default: the setup's leg length d0 (so
        legs of ``length`` 1.5 m have checkpoints at 0.5, 1.0 and 1.5 m with a 0.5 m setup).
    odometry : {'filtered', 'raw'}
        The odometry the tracks follow (the legs table carries both, ``e_*`` and ``raw_e_*``).
    side : str
        The ``side`` of every track: a pose reference has one reference point, so a physical model
        (:mod:`jou_lib.models.physical`) is used with the one lever arm of this side.

    Returns
    -------
    legs : DataFrame
        One row per leg, columns :data:`jou_lib.io.formats.legs.LEG_COLUMNS` (``loop`` 0), with
        ``attrs['notes']`` (the clock offsets found), ``attrs['skipped']`` (legs not used, with the
        reason) and ``attrs['clock_offset_s']`` (bag stem → the offset applied to the reference, s).
    tracks : list of CheckpointTrack
        ``tracks[i]`` follows row ``i``; its checkpoints' ``distance`` is the odometry's path length.

    Raises
    ------
    JouError
        Not a pose reference or not a distance split, a missing topic, an unreadable bag.
    """
    setup = as_setup(setup)
    if not _is_pose(setup.reference) or setup.legs.split != "distance":
        raise JouError(setup.where("reference"), "leg tracks need a pose reference (kind: pose: a position has no orientation) and legs.split: distance")
    if odometry not in ODOMETRIES:
        raise ValueError(f"odometry must be one of {ODOMETRIES}, got {odometry!r}")
    if odometry == "raw" and setup.topics.odom_raw is None:
        raise JouError(setup.where("topics"), "no odom_raw to follow")
    every = float(every) if every is not None else setup.d0  # the setup's d0, before a length override
    if length is not None:
        setup = replace(setup, legs=replace(setup.legs, length=float(length)))
    bags = [bags] if isinstance(bags, (str, os.PathLike)) else list(bags)
    rows, tracks, notes, skipped, offsets = [], [], [], [], {}
    for bag in map(Path, bags):
        tables = _read(bag, setup)
        ref = reference_track(bag, setup, tables=tables)
        notes.extend(ref.notes)
        if setup.reference.topic is not None and ref.clock_offset_ns is not None:  # the shift applied at the first stamp
            offsets[bag.stem] = ref.clock_offset_ns * 1e-9
        legs, skip = extract_bag_legs(bag, tables=tables, setup=setup, reference=ref)
        skipped.extend(skip)
        topic = setup.topics.odom_filtered if odometry == "filtered" else setup.topics.odom_raw
        odo = OdometryTrack(tables[topic])
        path = reference_path(ref, setup) if ref.step_m > 0 else None
        for leg in legs:
            rows.append({"trajectory": bag.stem, "side": "", "baglist": "", "loop": 0, **leg})
            tracks.append(_track(leg, ref, odo, every, setup.legs.min_step, side, bag.stem, path))
    if not rows:
        raise JouError(", ".join(str(b) for b in bags), "no usable leg")
    df = pd.DataFrame(rows, columns=list(LEG_COLUMNS))
    df = df.astype({c: "int64" for c in ("leg", "loop", "t_start_ns", "t_end_ns")} | {"imu_ok": bool})
    df.attrs.update(notes=notes, skipped=skipped, setup=setup.name, length=setup.d0, every=every, clock_offset_s=offsets)
    return df, tracks


def _reference_poses(df: pd.DataFrame, body_in_base) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Stamps (the reference's clock) and [x, y, yaw] of base_link from a pose table."""
    t = df["stamp_ns"].to_numpy(np.int64)
    yaw = yaw_from_quaternion(*(df[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw")))
    T = se2(df["x"].to_numpy(float), df["y"].to_numpy(float), yaw) @ se2_inv(se2(*body_in_base))
    order = np.argsort(t, kind="stable")
    t, pose = t[order], p(T[order])
    keep = np.concatenate([[True], np.diff(t) > 0]) & np.all(np.isfinite(pose), axis=1)
    return t[keep], pose[keep]


def clock_offsets(bags: Iterable[str | os.PathLike] | str | os.PathLike, setup: Setup | str | os.PathLike) -> pd.DataFrame:
    """The reference's clock offset per bag, estimated from the motion against each odometry.

    :func:`jou_lib.pipeline.clock.estimate_clock` of the reference (base_link through
    ``body_in_base``, a topic reference; the setup's ``clock_rate`` and ``clock_search``) against
    the filtered odometry — what extraction applies with ``clock_offset: auto`` and a stated
    ``body_in_base`` — and against the raw one, when the setup has it.

    Returns
    -------
    DataFrame
        One row per (bag, odometry): ``offset_s`` (at the reference's first stamp), ``precision_s``
        (1σ), ``rate``, ``correlation``, ``overlap_s``, ``period_s``, ``yaw_rate_s`` / ``speed_s``
        (each signal's own offset — the speed's is that of the squared speed —, NaN when a signal
        was not used), ``runner_up_s`` (NaN when none), ``summary`` (the report line).
    """
    from .clock import estimate_clock

    setup = as_setup(setup)
    ref = setup.reference
    if not _is_pose(ref) or ref.topic is None:
        raise JouError(setup.where("reference"), "clock offsets need a pose reference on a topic")
    if ref.body_in_base is None:
        raise JouError(setup.where("reference.body_in_base"), "clock offsets of base_link need a stated body_in_base, not auto")
    bags = [bags] if isinstance(bags, (str, os.PathLike)) else list(bags)
    rows = []
    for bag in map(Path, bags):
        tables = _read(bag, setup)
        t_ref, pose_ref = _reference_poses(tables[ref.topic], ref.body_in_base)
        odoms = [("filtered", setup.topics.odom_filtered)] + ([("raw", setup.topics.odom_raw)] if setup.topics.odom_raw else [])
        for name, topic in odoms:
            odo = OdometryTrack(tables[topic])
            model = estimate_clock(t_ref, pose_ref, odo.t_ns, odo.pose, rate=ref.clock_rate, search_s=ref.clock_search,
                                   where=f"{bag.name}: {ref.topic}", leg_length_m=setup.d0)  # fmt: skip
            est = model.alignment
            sig = {s.name: s.offset_ns * 1e-9 for s in est.signals}
            rows.append({"bag": bag.name, "trajectory": bag.stem, "odometry": name, "offset_s": model.offset_ns * 1e-9,
                         "precision_s": model.offset_precision_s, "rate": model.rate, "correlation": est.correlation,
                         "overlap_s": est.overlap_s, "period_s": est.period_s, "yaw_rate_s": sig.get("yaw_rate", np.nan),
                         "speed_s": sig.get("speed2", np.nan),
                         "runner_up_s": np.nan if est.runner_up_offset_ns is None else est.runner_up_offset_ns * 1e-9,
                         "summary": model.summary()})  # fmt: skip
    return pd.DataFrame(rows)


def _is_pose(ref) -> bool:
    """A reference with orientation (``kind: pose``): a position reference (``kind: position``) has none."""
    return isinstance(ref, PoseReference) and not isinstance(ref, PositionReference)


def _pose_setup(setup: Setup | str | os.PathLike, what: str) -> Setup:
    setup = as_setup(setup)
    if not _is_pose(setup.reference) or setup.reference.topic is None:
        raise JouError(setup.where("reference"), f"{what} need a pose reference on a topic")
    return setup


def body_motions(bags: Iterable[str | os.PathLike] | str | os.PathLike, setup: Setup | str | os.PathLike) -> dict:
    """The rows of the no-lateral-velocity constraint of each bag
    (:func:`jou_lib.pipeline.body_offset.body_motion`), keyed by the bag's stem (its trajectory).

    The reference's body poses (not through the setup's ``body_in_base``) and the signed driven
    distance of the raw odometry (the filtered one without a raw; increments projected on its
    heading), on the odometry's clock by the offset estimated against that odometry — as ``jou
    import turtlebot`` does for one trial.
    """
    from .body_offset import body_motion
    from .clock import estimate_clock

    setup = _pose_setup(setup, "body offsets")
    ref = setup.reference
    bags = [bags] if isinstance(bags, (str, os.PathLike)) else list(bags)
    out = {}
    for bag in map(Path, bags):
        tables = _read(bag, setup)
        t_ref, body = _reference_poses(tables[ref.topic], (0.0, 0.0, 0.0))
        odo = OdometryTrack(tables[setup.topics.odom_raw or setup.topics.odom_filtered])
        step = np.diff(odo.pose[:, :2], axis=0)
        ds = step[:, 0] * np.cos(odo.pose[:-1, 2]) + step[:, 1] * np.sin(odo.pose[:-1, 2])  # signed, along the heading
        where = f"{bag.name}: {ref.topic}"
        model = estimate_clock(t_ref, body, odo.t_ns, odo.pose, rate=ref.clock_rate, search_s=ref.clock_search, where=where,
                               leg_length_m=setup.d0)  # fmt: skip
        out[bag.stem] = body_motion(model.to_odometry(t_ref), body, odo_t_ns=odo.t_ns,
                                    odo_distance=np.concatenate([[0.0], np.cumsum(ds)]), where=where)  # fmt: skip
    return out


def _stated_yaw(setup: Setup) -> float:
    """The setup's body yaw (0 where ``body_in_base: auto``: each bag's own estimate is compared with 0)."""
    return float((setup.reference.body_in_base or (0.0, 0.0, 0.0))[2])


def _body_row(b, stated_yaw: float) -> dict:
    return {"x": b.x, "y": b.y, "yaw": b.yaw, "sd_x": b.sd_x, "sd_y": b.sd_y, "sd_yaw": b.sd_yaw,
            "x_identified": b.x_identified, "y_identified": b.y_identified, "lateral_rms": b.lateral_rms,
            "scale": b.scale, "yaw_minus_setup": float(np.angle(np.exp(1j * (b.yaw - stated_yaw))))}  # fmt: skip


def body_offsets(bags: Iterable[str | os.PathLike] | str | os.PathLike, setup: Setup | str | os.PathLike) -> pd.DataFrame:
    """The tracked body's pose in base_link estimated from each bag alone.

    :func:`jou_lib.pipeline.body_offset.solve_body_in_base` on each bag's rows of :func:`body_motions`
    (what :func:`jou_lib.pipeline.body_offset.estimate_body_in_base` does for one log).

    Returns
    -------
    DataFrame
        One row per bag: ``x``, ``y`` (m), ``yaw`` (rad), their jackknife ``sd_*``,
        ``x_identified``, ``y_identified``, ``lateral_rms`` (m/s), ``scale`` (reference per odometry
        distance), ``yaw_minus_setup`` (rad, this bag's yaw minus the setup's, wrapped).
    """
    from .body_offset import solve_body_in_base

    setup = _pose_setup(setup, "body offsets")
    bags = [bags] if isinstance(bags, (str, os.PathLike)) else list(bags)
    motions = body_motions(bags, setup)
    return pd.DataFrame([{"bag": Path(b).name, "trajectory": Path(b).stem,
                          **_body_row(solve_body_in_base([motions[Path(b).stem]]), _stated_yaw(setup))}
                         for b in bags])  # fmt: skip


def loto_body_offsets(bags: Iterable[str | os.PathLike] | str | os.PathLike, setup: Setup | str | os.PathLike) -> pd.DataFrame:
    """The body's pose in base_link for each bag estimated from the **other** bags pooled, and from
    all of them pooled.

    A body offset pooled over every trial, the held-out one included, lets the held-out trial shape
    the frame its own errors are measured in; estimated without it
    (:func:`jou_lib.pipeline.body_offset.leave_one_out_body_in_base` on :func:`body_motions`) it
    does not.

    Returns
    -------
    DataFrame
        One row per bag (``trajectory``: the bag held out; the columns of :func:`body_offsets`, the
        estimate from the others), then one row ``trajectory='all'`` (``bag`` empty): all bags
        pooled, what a setup's one stated ``body_in_base`` estimated from these logs would be.
    """
    from .body_offset import leave_one_out_body_in_base, solve_body_in_base

    setup = _pose_setup(setup, "body offsets")
    bags = [bags] if isinstance(bags, (str, os.PathLike)) else list(bags)
    motions = body_motions(bags, setup)
    loo = leave_one_out_body_in_base(motions)
    yaw = _stated_yaw(setup)
    rows = [{"bag": Path(b).name, "trajectory": Path(b).stem, **_body_row(loo[Path(b).stem], yaw)} for b in bags]
    rows.append({"bag": "", "trajectory": "all", **_body_row(solve_body_in_base(list(motions.values()), "all bags"), yaw)})
    return pd.DataFrame(rows)


def body_frame_change(stated: Sequence[float], other: Sequence[float]) -> NDArray[np.float64]:
    """``D = se2(stated) · se2(other)⁻¹``: what turns the reference's base frame under the stated
    ``body_in_base`` into the one under another.

    The reference gives base_link as ``T_base = T_body · se2(b)⁻¹``; with ``b'`` instead it is
    ``T_base · D``, so a reference motion ``T_L`` (4.51) becomes ``D⁻¹ T_L D``
    (:func:`reframe_tracks`). ``D`` (3, 3).
    """
    return se2(*np.asarray(stated, dtype=float)) @ se2_inv(se2(*np.asarray(other, dtype=float)))


def reframe_tracks(tracks: Sequence[CheckpointTrack], frames) -> list[CheckpointTrack]:
    """Tracks whose reference motions are re-expressed in another base frame: ``T_ref → D⁻¹ T_ref D``.

    ``frames``: one ``D`` (3, 3) for every track (:func:`body_frame_change`), or a mapping trajectory
    → ``D`` (a track whose trajectory is not in it is kept as it is). The odometry and the legs'
    cuts are unchanged: exact for a body yaw (the base's path is the body's turned), and for an
    offset of the body's position to the first order of its effect on where a leg is cut. The heading
    error e_θ does not change.
    """
    if isinstance(frames, Mapping):
        get = lambda t: frames.get(t.trajectory)  # noqa: E731
    else:
        D = np.asarray(frames, dtype=float)
        if D.shape != (3, 3):
            raise ValueError(f"a frame change is (3, 3), got {D.shape}")
        get = lambda t: D  # noqa: E731
    out = []
    for t in tracks:
        D = get(t)
        out.append(t if D is None else replace(t, T_ref=se2_inv(D) @ t.T_ref @ D))
    return out
