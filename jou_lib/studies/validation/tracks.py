"""Leg tracks with checkpoints along them: from physics-mode bags, from the simulator's physics or a
quadratic truth without bags, and their leg-end and checkpoint statistics.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ...models.accumulator import nearest_psd
from ...errors import JouError
from ...core.geometry import pose_from_triplet, se2, se2_inv, yaw_from_quaternion
from ...models.quadratic import THESIS_D0_M
from ...models.physical import PhysicsParams, arc, odometry_paths
from ...pipeline.pose_tracks import CheckpointTrack
from ...core.statistics import GroupStats, cov_to_vec, mean_and_covariance

__all__ = [
    "extract_tracks",
    "physics_dataset",
    "simulate_tracks",
    "quadratic_tracks",
    "tracks_legs",
    "checkpoint_groups",
]


def extract_tracks(baglists: Iterable, intermediate_topic: str | None = None, cmd_decimals: int = 3, *,
                   setup=None) -> list[CheckpointTrack]:  # fmt: skip
    """Leg tracks of the baglists' bags: the filtered odometry during each leg and the reference at
    the Leica measurements made during it (``intermediate_topic``, default
    :data:`jou_lib.simulate.uncertainty.TOPIC_LEICA_INTERMEDIATE`, when the bag has it) and at its end.

    Legs, loops and their commanded velocities and IMU states are those of
    :func:`jou_lib.pipeline.legs.extract_bag_legs` and :func:`jou_lib.pipeline.legs.pair_loops` (the wanted loops of
    each baglist line). The odometry pose at a Leica message is its last message received at or
    before it, as for the leg ends; the intermediate reference is ``T_LO⁻¹ T_L(s)`` of the leg's
    start triplet and the intermediate triplet. Each bag is read once. ``setup``: a triplet setup
    (default: the thesis's Jackal).
    """
    from ...io.bags import list_topics, read_topics
    from ...io.baglist import Baglist, parse_baglist
    from ...pipeline.legs import extract_bag_legs, pair_loops
    from ...pipeline.track import _triplets
    from ...io.setup import as_setup
    from ...simulate.uncertainty import TOPIC_LEICA_INTERMEDIATE

    setup = as_setup(setup)
    tp = setup.topics

    topic_i = intermediate_topic or TOPIC_LEICA_INTERMEDIATE
    if isinstance(baglists, (str, os.PathLike, Baglist)):
        baglists = [baglists]
    lists = [b if isinstance(b, Baglist) else parse_baglist(b) for b in baglists]
    tracks: list[CheckpointTrack] = []
    for bl in lists:
        loop_no = 0
        for entry in bl.entries:
            present = list_topics(entry.bag)
            required = (tp.odom_raw, tp.odom_filtered, tp.cmd_vel, setup.reference.topic)
            for topic in required:
                if topic not in present:
                    raise JouError(f"{entry.bag.name}: {topic}", f"topic missing from the bag (topics present: {', '.join(sorted(present)) or 'none'})")
            tables = read_topics(entry.bag, list(required) + ([topic_i] if topic_i in present else []))  # one pass
            legs, _ = extract_bag_legs(entry.bag, cmd_decimals=cmd_decimals, tables=tables, setup=setup, side=bl.side)
            loops, _ = pair_loops(legs)
            filt = tables[tp.odom_filtered]
            t_f = filt["time_ns"].to_numpy(np.int64)
            yaw = yaw_from_quaternion(*(filt[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw")))
            T = se2(filt["x"].to_numpy(float), filt["y"].to_numpy(float), yaw)
            leica = tables[setup.reference.topic]
            r_main, _ = _triplets(leica)
            if topic_i in tables and len(tables[topic_i]):
                r_int, _ = _triplets(tables[topic_i])
                t_int = tables[topic_i]["time_ns"].to_numpy(np.int64)
            else:
                r_int, t_int = np.zeros((0, 3, 3)), np.zeros(0, np.int64)
            for pair in loops[: entry.loops]:
                loop_no += 1
                for leg in pair:
                    k = leg["leg"]
                    t0, t1 = leg["t_start_ns"], leg["t_end_ns"]
                    i0 = int(np.searchsorted(t_f, t0, side="right")) - 1
                    i1 = int(np.searchsorted(t_f, t1, side="right")) - 1
                    T_odo = se2_inv(T[i0]) @ T[i0 : i1 + 1]
                    path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(T_odo[:, :2, 2], axis=0).T))])
                    P0 = pose_from_triplet(r_main[k - 1])
                    sel = np.flatnonzero((t_int > t0) & (t_int < t1))
                    idx = [int(np.searchsorted(t_f, t_int[j], side="right")) - 1 - i0 for j in sel] + [i1 - i0]
                    ends = [pose_from_triplet(r_int[j]) for j in sel] + [pose_from_triplet(r_main[k])]
                    T_ref = se2_inv(P0) @ np.array(ends)
                    idx = np.array(idx, dtype=np.int64)
                    tracks.append(CheckpointTrack(bl.title, bl.side, leg["vx"], leg["vtheta"], leg["imu_ok"], T_odo, idx,
                                           T_ref, path[idx], entry.bag.name, k, loop_no))  # fmt: skip
    if not tracks:
        raise JouError(", ".join(str(b.path) for b in lists), "no complete loop of legs found")
    return tracks


def physics_dataset(out_dir: str | os.PathLike, params: PhysicsParams, seed: int, loops: int,
                    checkpoints: Sequence[float] = (1.0, 2.0)) -> list[Path]:  # fmt: skip
    """A physics-mode simulation of experiment 3 in ``out_dir``, made once: the baglists.

    Reused when ``out_dir/.complete`` records the same parameters, seed, loops and checkpoints and
    the same simulator code (:func:`jou_lib.simulate.source_fingerprint`; the simulator is
    byte-deterministic); otherwise simulated anew (:func:`jou_lib.simulate.simulate_uncertainty`
    with ``physics=params``).
    """
    from ...simulate import simulate_uncertainty, source_fingerprint

    out = Path(out_dir)
    key = repr((params, int(seed), int(loops), tuple(float(c) for c in checkpoints), source_fingerprint()))
    marker = out / ".complete"
    if not (marker.is_file() and marker.read_text(encoding="utf-8") == key):
        if marker.exists():
            marker.unlink()
        res = simulate_uncertainty(out, seed=seed, physics=params, loops=loops, checkpoints=tuple(checkpoints))
        marker.write_text(key, encoding="utf-8")
        return sorted(res.baglists)
    return sorted(out.glob("*.baglist"))


def simulate_tracks(
    params: PhysicsParams,
    loops: int,
    rng: np.random.Generator,
    checkpoints: Sequence[float] = (1.0, 2.0),
    d: float = THESIS_D0_M,
    n_steps: int = 300,
) -> list[CheckpointTrack]:
    """Leg tracks of the five trajectories from the simulator's physics, without bags (a noise-free
    reference; the odometry on ``n_steps`` equal steps instead of 50 Hz samples)."""
    from ...simulate.uncertainty import MODEL_TRAJECTORIES

    runs = [(name, "LEFT" if vt >= 0 else "RIGHT", vx, v) for name, vt in MODEL_TRAJECTORIES for vx, v in ((0.5, vt), (-0.5, -vt))]
    # every run's loops in one call, drawn as one call per run
    vx_all, v_all = (np.repeat([r[i] for r in runs], loops) for i in (2, 3))
    A_all, T_all = odometry_paths(params, vx_all, v_all, d, rng, n_steps, blocks=[loops] * len(runs))
    idx = np.array([int(round(c / d * n_steps)) for c in checkpoints if 0 < c < d] + [n_steps])
    out = []
    for i, (name, side, vx, v) in enumerate(runs):
        A, T = A_all[i * loops:(i + 1) * loops], T_all[i * loops:(i + 1) * loops]
        lv = params.lever(side)
        G = se2(lv[0], lv[1], 0.0)
        for k in range(loops):
            T_ref = se2_inv(G) @ A[k, idx] @ G
            path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(T[k, :, :2, 2], axis=0).T))])
            out.append(CheckpointTrack(name, side, vx, v, True, T[k], idx, T_ref, path[idx], "", 0, k + 1))
    return out


def quadratic_tracks(
    model,
    loops: int,
    rng: np.random.Generator,
    checkpoints: Sequence[float] = (1.0, 2.0),
    d: float = THESIS_D0_M,
    n_steps: int = 300,
) -> list[CheckpointTrack]:
    """Leg tracks of the five trajectories with a quadratic model as the truth, without bags.

    A quadratic model (4.58) states the error only at d0, and (4.68) scales it linearly with the
    distance the odometry reports (7.1). Taken as a truth along the leg, the error e(s) =
    p(T_L(s)⁻¹ T_O(s)) after s metres of odometry is a Gaussian random walk with drift: independent
    increments of mean µ Δ/d0 and covariance Σ Δ/d0 per step Δ = d/``n_steps`` (µ, Σ the model's at
    the leg's (vx, vθ), Σ made PSD as the simulator draws it), so that e(s) ~ N(µ s/d0, Σ s/d0) —
    exactly N(µ, Σ) at the leg end, and at every distance what (4.68) says. The odometry drives the
    commanded arc (κ = vθ/vx) for exactly d metres, ``T_O(s)``; the reference is
    ``T_L(s) = T_O(s) se2(e(s))⁻¹`` (noise-free), so that the accumulator's distance is the one the
    truth is scaled with.

    This truth is the quadratic model's own account of the distance: it favours the linear scaling
    of (4.68)/(7.3) and carries no physics (a heading error does not turn into a lateral one).
    """
    from ...simulate.uncertainty import MODEL_TRAJECTORIES

    out = []
    idx = np.array([int(round(c / d * n_steps)) for c in checkpoints if 0 < c < d] + [n_steps])
    s = np.linspace(0.0, d, n_steps + 1)
    step = d / n_steps
    for name, vt in MODEL_TRAJECTORIES:
        side = "LEFT" if vt >= 0 else "RIGHT"
        for vx, v in ((0.5, vt), (-0.5, -vt)):
            mu, S = model.side(vx).mean_cov(v)
            mu = np.asarray(mu, dtype=float) / model.d0
            L = np.linalg.cholesky(nearest_psd(np.asarray(S, dtype=float) / model.d0) + 1e-18 * np.eye(3))
            incr = mu * step + rng.standard_normal((loops, n_steps, 3)) @ L.T * math.sqrt(step)
            E = np.concatenate([np.zeros((loops, 1, 3)), np.cumsum(incr, axis=1)], axis=1)[:, idx]  # (K, m, 3)
            T_O = arc(v / vx, s * np.sign(vx))  # (n + 1, 3, 3) the commanded arc, κ σ = (vθ/|vx|) s
            for k in range(loops):
                T_L = T_O[idx] @ se2_inv(se2(E[k, :, 0], E[k, :, 1], E[k, :, 2]))
                out.append(CheckpointTrack(name, side, vx, v, True, T_O, idx, T_L, s[idx], "", 0, k + 1))
    return out


def tracks_legs(tracks: Sequence[CheckpointTrack], d0: float = THESIS_D0_M) -> pd.DataFrame:
    """The leg-end errors of tracks as a legs table (trajectory, vx, vtheta, imu_ok, e_*, distance,
    d0, side, loop), e.g. for :func:`jou_lib.pipeline.groups.group_statistics`; ``d0`` (m) is the leg length
    the legs were driven for."""
    rows = []
    for t in tracks:
        e = t.errors[-1]
        rows.append({"trajectory": t.trajectory, "side": t.side, "bag": t.bag, "leg": t.leg, "loop": t.loop,
                     "direction": t.direction, "vx": t.vx, "vtheta": t.vtheta, "imu_ok": t.imu_ok,
                     "e_x": e[0], "e_y": e[1], "e_theta": e[2], "distance": float(t.distance[-1]), "d0": float(d0)})  # fmt: skip
    return pd.DataFrame(rows)


def checkpoint_groups(tracks: Sequence[CheckpointTrack], decimals: int = 1) -> list[GroupStats]:
    """Group statistics of the errors at the intermediate checkpoints of tracks (not the leg end), one
    per (trajectory, vx, vθ, checkpoint); ``d0`` is the checkpoint's median odometry distance rounded
    to ``decimals`` (m). For :func:`jou_lib.models.physical.fit_physical_model`'s ``cov_groups``."""
    buckets: dict = {}
    for t in tracks:
        for c in range(len(t.index) - 1):
            buckets.setdefault((t.trajectory, t.vx, t.vtheta, t.imu_ok, c), []).append((t.errors[c], t.distance[c]))
    out = []
    for (traj, vx, vt, ok, c), items in buckets.items():
        if len(items) < 4:
            continue
        E = np.array([e for e, _ in items])
        mu, S = mean_and_covariance(E)
        d = round(float(np.median([dd for _, dd in items])), decimals)
        out.append(GroupStats(traj, vx, vt, ok, len(E), 0, d, *mu, *cov_to_vec(S), source=f"checkpoint {c + 1}"))
    return out
