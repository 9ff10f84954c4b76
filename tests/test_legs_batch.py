"""A pose reference's legs computed for all intervals at once (:class:`jou_lib.pipeline.legs._PoseLegs`)
and the legs' heading changes (:class:`jou_lib.core.geometry.HeadingChanges`) against the leg-by-leg
computation they replace (written out here as the oracle: the odometries interpolated at each leg's
two ends, the samples inside it selected by a mask over the whole track, ``np.unwrap`` over the leg's
own samples): the same numbers to the bit, on random tracks with and without a raw odometry, stamps
sorted or not, legs beyond the odometries' span and legs without a sample inside."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from jou_lib.core.geometry import HeadingChanges, compose, p, quaternion_from_yaw, se2, se2_inv
from jou_lib.pipeline.legs import _imu_state, _Odometries, _PoseLegs
from jou_lib.pipeline.recording import Track
from jou_lib.pipeline.track import ReferenceTrack

NS = 1_000_000_000


def _oracle_leg(odo: _Odometries, T_L, t0: int, t1: int) -> dict | str:
    """One leg at a time: each odometry interpolated to the leg's ends, masks over the whole track."""
    raw, filt = odo.raw, odo.filt
    F = filt.interp(np.array([t0, t1]))
    if not np.all(np.isfinite(F)):
        return "the filtered odometry does not cover the leg (its stamps end before or start after it)"
    T_filt = compose(se2_inv(F[0]), F[1])
    T_raw, track, imu_ok = None, filt, True
    if raw is not None:
        R = raw.interp(np.array([t0, t1]))
        if not np.all(np.isfinite(R)):
            return "the raw odometry does not cover the leg (its stamps end before or start after it)"
        T_raw = compose(se2_inv(R[0]), R[1])
        track = raw
        ts, fs = raw.stamp_ns, filt.stamp_ns
        sel, fsel = (ts > t0) & (ts < t1), (fs > t0) & (fs < t1)
        raw_xy = np.vstack([[0.0, 0.0], compose(se2_inv(R[0]), raw.T[sel])[:, :2, 2], T_raw[:2, 2]])
        f_xy = np.vstack([[0.0, 0.0], compose(se2_inv(F[0]), filt.T[fsel])[:, :2, 2], T_filt[:2, 2]])
        imu_ok = _imu_state(raw_xy, np.concatenate([[t0], ts[sel], [t1]]), f_xy, np.concatenate([[t0], fs[fsel], [t1]]))
        if imu_ok is None:
            return "IMU state undecided: the raw odometry drove less than 5 cm during the leg"
    ts = track.stamp_ns
    sel = (ts > t0) & (ts < t1)
    ends = track.interp(np.array([t0, t1]))[:, :2, 2]
    xy = np.vstack([ends[:1], track.xy[sel], ends[1:]])
    nan3 = np.full(3, np.nan)
    return {"imu_ok": bool(imu_ok), "distance": float(np.sum(np.hypot(*np.diff(xy, axis=0).T))),
            "ref": p(T_L), "e": p(compose(se2_inv(T_L), T_filt)),
            "e_raw": p(compose(se2_inv(T_L), T_raw)) if T_raw is not None else nan3,
            "filt": p(T_filt), "raw": p(T_raw) if T_raw is not None else nan3}  # fmt: skip


def _track(rng, t_ns: np.ndarray, shuffle: bool) -> Track:
    """A random odometry: a wandering path sampled at t_ns (header stamps; receive times a little later)."""
    n = len(t_ns)
    th = np.cumsum(rng.normal(0, 0.05, n)) + rng.uniform(-math.pi, math.pi)
    v = rng.choice([0.0, 0.01, 0.3], n) * rng.choice([-1.0, 1.0])
    xy = np.cumsum(np.column_stack([np.cos(th), np.sin(th)]) * v[:, None], axis=0) + rng.normal(0, 1e-4, (n, 2))
    q = quaternion_from_yaw(th)
    df = pd.DataFrame({"time_ns": t_ns + 3_000_000, "stamp_ns": t_ns, "x": xy[:, 0], "y": xy[:, 1],
                       "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]})  # fmt: skip
    if shuffle:  # stamps out of order in the bag: a few swapped neighbours
        k = rng.choice(n - 1, size=max(1, n // 50), replace=False)
        order = np.arange(n)
        order[k], order[k + 1] = order[k + 1], order[k]
        df = df.iloc[order].reset_index(drop=True)
    return Track(df)


def _case(seed: int):
    rng = np.random.default_rng(seed)
    with_raw, shuffle = seed % 2 == 0, seed % 3 == 0
    n_ref = int(rng.integers(3, 400))
    t_ref = np.cumsum(rng.integers(NS // 200, NS // 2, n_ref)).astype(np.int64)
    span = (int(t_ref[0] - NS), int(t_ref[-1] + NS))
    if seed % 4 == 1:  # the odometries start late and end early: legs beyond them
        span = (int(t_ref[n_ref // 5]), int(t_ref[-1 - n_ref // 5]))
    period = int(rng.choice([NS // 100, NS // 20, NS]))  # 1 s: many legs without a sample inside
    t_filt = np.arange(span[0], span[1], period, dtype=np.int64)
    t_raw = np.arange(span[0] + period // 3, span[1], int(period * rng.choice([0.5, 1.0, 2.0])), dtype=np.int64)
    filt = _track(rng, t_filt, shuffle)
    raw = _track(rng, t_raw, shuffle) if with_raw else None
    ref_th = np.cumsum(rng.normal(0, 0.4, n_ref))
    T = se2(np.cumsum(rng.normal(0, 0.2, n_ref)), np.cumsum(rng.normal(0, 0.2, n_ref)), ref_th)
    reference = ReferenceTrack(t_ref, T, [None] * n_ref, False, "", [])
    a = np.sort(rng.choice(n_ref - 1, size=min(n_ref - 1, int(rng.integers(1, 60))), replace=False))
    b = np.minimum(a + rng.integers(1, 6, len(a)), n_ref - 1)
    return _Odometries(raw, filt, None), reference, [(int(i), int(j)) for i, j in zip(a, b)]


def _same(x, y) -> bool:
    return np.array_equal(np.asarray(x, float), np.asarray(y, float), equal_nan=True)


@pytest.mark.parametrize("seed", range(36))
def test_the_legs_at_once_equal_the_legs_one_by_one_to_the_bit(seed):
    odo, reference, intervals = _case(seed)
    batch = _PoseLegs(odo, reference, intervals)
    kinds = set()
    for k, (a, b) in enumerate(intervals):
        T_L = compose(se2_inv(reference.T[a]), reference.T[b])
        want = _oracle_leg(odo, T_L, int(reference.t_ns[a]), int(reference.t_ns[b]))
        got = batch.leg(k, (0.3, 0.0), 0.5)
        if isinstance(want, str):
            assert got == want
            kinds.add(want[:12])
            continue
        kinds.add("leg")
        assert got["imu_ok"] == want["imu_ok"] and got["distance"] == want["distance"]
        for name, key in (("ref", "ref"), ("e", "e"), ("e_raw", "raw_e"), ("filt", "filt"), ("raw", "raw")):
            assert _same([got[f"{key}_{c}"] for c in ("x", "y", "theta")], want[name]), (k, name)
    assert "leg" in kinds or seed % 4 == 1


def test_the_cases_reach_every_branch():
    """The random cases above hold legs beyond the odometries, legs without a sample inside and
    unsorted stamps, with and without a raw odometry (else the test would not show the batch's
    selection and its fallback to be right)."""
    empty = beyond = unsorted = 0
    for seed in range(36):
        odo, reference, intervals = _case(seed)
        batch = _PoseLegs(odo, reference, intervals)
        unsorted += batch.inner["filt"] is None
        for k in range(len(intervals)):
            beyond += not batch.covered["filt"][k]
            if batch.inner["filt"] is not None:
                empty += batch.inner["filt"][1][k] == batch.inner["filt"][0][k]
    assert empty > 0 and beyond > 0 and unsorted > 0


def _oracle_turn(T, a: int, b: int) -> float:
    return float(np.unwrap(np.arctan2(T[a : b + 1, 1, 0], T[a : b + 1, 0, 0]))[-1] - np.arctan2(T[a, 1, 0], T[a, 0, 0]))


@pytest.mark.parametrize("seed", range(12))
def test_the_heading_changes_equal_unwrap_over_each_leg_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 3000))
    th = np.cumsum(rng.normal(0, float(rng.choice([0.05, 0.8, 2.5])), n))  # slow turns, fast ones, jumps past π
    if seed % 3 == 0:
        th[rng.integers(0, n)] = np.nan  # a sample with no heading
    if seed % 4 == 0:  # steps of exactly +π and −π (unwrap's boundary case)
        th[: n // 2] = 0.0
        th[1 : n // 2 : 2] = math.pi
    T = se2(np.zeros(n), np.zeros(n), th)
    turns = HeadingChanges(T)
    for a in rng.integers(0, n - 1, 200):
        b = int(rng.integers(a + 1, min(n, a + 400) + 1)) if a + 1 < n else a + 1
        b = min(b, n - 1)
        got, want = turns.change(int(a), b), _oracle_turn(T, int(a), b)
        assert got == want or (math.isnan(got) and math.isnan(want)), (a, b)
