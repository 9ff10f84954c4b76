"""How much a real-robot result moves with what was chosen to produce it — the numbers that hold
partly by construction, and their sensitivity.

* :func:`clock_offset_sensitivity` — the reference's clock offset is chosen by correlating the
  reference's motion with the odometry's (``clock_offset: auto``): the fused odometry's yaw rate makes
  its own heading error a best case. The legs are re-extracted with every bag's offset shifted by each
  δ (:func:`jou_lib.pipeline.legs.extract_bag_legs`, the setup's ``clock_offset`` given in seconds
  per bag) and the RMS leg errors reported per shift. With the odometry time-shifted by δ against a
  reference it otherwise matches, a leg's heading error becomes ``θ(t₁+δ) − θ(t₀+δ) − (θ(t₁) − θ(t₀))
  ≈ (ω₁ − ω₀) δ``.
* :func:`frame_decomposition` — a body yaw δ of the reference's base frame turns every leg's error
  (:func:`jou_lib.studies.odometry_checks.frame_yaw_error`: ``e_y = ±δ·d`` on a straight leg), and
  each trial has its own. Where the velocity groups are driven in different trials, group means then
  differ by the trials' frames: per group and trial the mean errors as extracted and re-expressed in
  the trial's own body frame (:func:`jou_lib.pipeline.pose_tracks.reframe_tracks`), and per group the
  spread before and after, with the trials as the independent units.

Reads bags through :mod:`jou_lib.pipeline` (:func:`clock_offset_sensitivity` only); the rest is
computation on legs tables and tracks.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import JouError
from ..pipeline.pose_tracks import CheckpointTrack, reframe_tracks
from .clustered import cluster_robust_mean

__all__ = ["clock_offset_sensitivity", "frame_decomposition"]

_E = ("e_x", "e_y", "e_theta")


def _rms(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.sqrt(np.mean(a**2))) if len(a) else np.nan


def clock_offset_sensitivity(
    runs: Iterable[tuple[str, str | os.PathLike, object]],
    offsets_s: Mapping[str, float],
    shifts_s: Sequence[float],
) -> pd.DataFrame:
    """RMS leg errors with each bag's reference clock offset shifted by each δ.

    Parameters
    ----------
    runs : iterable of (trajectory, bag, setup)
        Pose-referenced bags with their setups and the names their legs go by
        (:func:`jou_lib.pipeline.sessions.session_runs`; one setup: ``(Path(b).stem, b, setup)``). Each
        setup's ``clock_offset`` is replaced per bag.
    offsets_s : mapping
        Trajectory → the offset used (s), e.g. ``legs.attrs['clock_offset_s']`` of
        :func:`jou_lib.pipeline.pose_tracks.leg_tracks`.
    shifts_s : sequence of float
        The shifts δ (s); 0 is added when missing (the legs as used).

    Returns
    -------
    DataFrame
        One row per (shift, trajectory) and per shift one row ``trajectory='all'`` (every leg of every
        bag): ``shift_s``, ``n`` (legs; a shift can leave a leg without odometry at an end), ``rms_e_x``,
        ``rms_e_y``, ``rms_e_theta`` (the filtered odometry's) and ``raw_rms_e_theta`` (the raw one's,
        NaN without it), SI units; sorted by shift. Each bag is read once.
    """
    from ..io.bags import read_topics
    from ..io.setup import PoseReference, as_setup
    from ..pipeline.legs import extract_bag_legs

    runs = [(str(name), Path(bag), as_setup(setup)) for name, bag, setup in runs]
    for _, _, setup in runs:
        if not isinstance(setup.reference, PoseReference):
            raise JouError(setup.where("reference"), "a clock offset belongs to a pose reference")
    missing = [name for name, _, _ in runs if name not in offsets_s]
    if missing:
        raise ValueError(f"no clock offset given for {', '.join(missing)}")
    shifts = sorted({0.0, *(float(s) for s in shifts_s)})
    legs = {shift: {} for shift in shifts}
    for name, bag, setup in runs:
        t = setup.topics
        topics = [t.odom_filtered] + ([t.odom_raw] if t.odom_raw else []) + ([setup.reference.topic] if setup.reference.topic else [])
        tables = read_topics(bag, list(dict.fromkeys(topics)))
        for shift in shifts:
            s = replace(setup, reference=replace(setup.reference, clock_offset=float(offsets_s[name]) + shift))
            rows, _ = extract_bag_legs(bag, tables=tables, setup=s)
            legs[shift][name] = (pd.DataFrame(rows, columns=["e_x", "e_y", "e_theta", "raw_e_theta"]), t.odom_raw is not None)
    out = []
    for shift in shifts:
        for name, (df, has_raw) in legs[shift].items():
            out.append(_sensitivity_row(shift, name, df, has_raw))
        every = list(legs[shift].values())
        out.append(_sensitivity_row(shift, "all", pd.concat([df for df, _ in every], ignore_index=True),
                                    all(h for _, h in every)))  # fmt: skip
    return pd.DataFrame(out)


def _sensitivity_row(shift: float, name: str, legs: pd.DataFrame, has_raw: bool) -> dict:
    return {"shift_s": shift, "trajectory": name, "n": len(legs), **{f"rms_{c}": _rms(legs[c]) for c in _E},
            "raw_rms_e_theta": _rms(legs["raw_e_theta"]) if has_raw else np.nan}  # fmt: skip


def frame_decomposition(
    legs: pd.DataFrame,
    tracks: Sequence[CheckpointTrack],
    frames: Mapping[str, np.ndarray],
    keys: Sequence[str] = ("direction", "vx", "vtheta"),
    level: float = 0.95,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Group means of the leg errors as extracted and in each trial's own base frame.

    Parameters
    ----------
    legs : DataFrame
        The legs (``trajectory`` naming the trial, and the group ``keys``), row for row with ``tracks``.
    tracks : sequence of CheckpointTrack
        Their tracks; the errors are each track's last checkpoint (the leg's ``e_*``).
    frames : mapping
        Trajectory → the change ``D`` (3, 3) from the stated base frame to the trial's own
        (:func:`jou_lib.pipeline.pose_tracks.body_frame_change` of the stated and the trial's own
        ``body_in_base``); a trajectory not in it keeps the stated frame.
    keys : the group columns.
    level : of the groups' cluster-robust intervals.

    Returns
    -------
    per_group : DataFrame
        One row per group: ``n`` legs, ``trials``, and per component c: ``mean_c``, ``sd_c`` (as
        extracted), ``own_mean_c``, ``own_sd_c`` (in the trials' own frames), ``own_se_c`` (the
        cluster-robust standard error of ``own_mean_c`` over the group's trials,
        :func:`jou_lib.studies.clustered.cluster_robust_mean`; NaN with one trial: its mean cannot be
        told from that trial's own frame and conditions).
    per_trial : DataFrame
        One row per (group, trajectory): ``n``, ``mean_c`` and ``own_mean_c``.
    """
    if len(legs) != len(tracks):
        raise ValueError(f"{len(legs)} legs but {len(tracks)} tracks")
    keys = list(keys)
    E = np.array([t.errors[-1] for t in tracks])
    own = np.array([t.errors[-1] for t in reframe_tracks(tracks, frames)])
    df = legs[keys + ["trajectory"]].reset_index(drop=True).copy()
    for j, c in enumerate(_E):
        df[c], df[f"own_{c}"] = E[:, j], own[:, j]
    per_trial = df.groupby(keys + ["trajectory"], sort=True).agg(
        n=("e_x", "size"), **{f"{p}mean_{c}": (f"{p}{c}", "mean") for p in ("", "own_") for c in _E}).reset_index()
    rows = []
    for key, sub in df.groupby(keys, sort=True):
        row = dict(zip(keys, key if isinstance(key, tuple) else (key,)))
        row.update(n=len(sub), trials=int(sub["trajectory"].nunique()))
        for c in _E:
            row[f"mean_{c}"] = float(sub[c].mean())
            row[f"sd_{c}"] = float(sub[c].std(ddof=1)) if len(sub) > 1 else np.nan
            row[f"own_mean_{c}"] = float(sub[f"own_{c}"].mean())
            row[f"own_sd_{c}"] = float(sub[f"own_{c}"].std(ddof=1)) if len(sub) > 1 else np.nan
            row[f"own_se_{c}"] = cluster_robust_mean(sub[f"own_{c}"], sub["trajectory"], level)["se"]
        rows.append(row)
    return pd.DataFrame(rows), per_trial
