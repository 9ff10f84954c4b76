"""Tests of jou_lib.pipeline.legs: leg extraction from tiny bags with known errors (closed-form oracles)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jou_lib.io.bags import write_bag
from jou_lib.errors import JouError
from jou_lib.io.formats.legs import LEG_COLUMNS
from jou_lib.core.geometry import p, quaternion_from_yaw, se2
from jou_lib.core.geometry import triplet_problem
from jou_lib.pipeline.legs import LegTrack, leg_track, pair_loops
from jou_lib.pipeline.extract import extract_legs
from jou_lib.io.setup import SIDES, default_setup

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml
REFLECTORS_R = np.vstack([JACKAL.reference.triplet(s) for s in SIDES])  # reflectors 1-6


NS = 1_000_000_000

# --- tiny bags with a known error ------------------------------------------------------------

#: Reflectors in the triplet frame C (reflector 3 at the origin, 1–2 along x), m.
_TRIPLET_C = np.array([[0.30, 0.0, -0.06], [-0.10, 0.0, -0.06], [0.0, 0.0, 0.0]])


def _triplet_in_L(C: np.ndarray) -> np.ndarray:
    """Reflector positions in L of a triplet frame with planar pose C (3 × 3), at height 1 m."""
    xy = (C[:2, :2] @ _TRIPLET_C[:, :2].T).T + C[:2, 2]
    return np.column_stack([xy, 1.0 + _TRIPLET_C[:, 2]])


def _odom_table(t_ns: np.ndarray, T: np.ndarray) -> pd.DataFrame:
    pose = p(T)
    q = quaternion_from_yaw(pose[:, 2])
    z = np.zeros(len(t_ns))
    return pd.DataFrame(
        {"stamp_ns": t_ns, "time_ns": t_ns, "x": pose[:, 0], "y": pose[:, 1], "z": z,
         "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
         "vx": z, "vy": z, "vz": z, "wx": z, "wy": z, "wz": z}
    )  # fmt: skip


def make_legs_bag(
    path, legs, *, vive=True, leica_override=None, seed=0, t0_s=1000.0, drop_topic=None, filt_offset_s=0.0, T_V_W=None
):
    """Write a bag of consecutive legs with known reference motions and errors.

    ``legs``: dicts with ``ref`` (the triplet frame's motion [x, y, θ]), ``e`` (filtered error),
    ``e_raw`` (raw error), ``vx``, ``vtheta`` (commands, ±0.5 etc.; vx = 0 means no motion
    command at all) and ``imu_ok`` (False: the filtered odometry is the raw one, up to a
    constant frame offset and 1e-9 m noise). The odometry ends each leg at T_L · se2(e) (4.54).
    Timeline per leg (8 s): Leica message, 0.5 s still, 6 s motion (smoothstep profile, peak
    acceleration 0.5 m/s²), 1.5 s still. ``filt_offset_s`` shifts the filtered odometry's sample
    grid; ``T_V_W`` (4 × 4) is the pose of the floor frame in the Vive frame (default identity).
    Returns the expected rows (dict per leg).
    """
    rng = np.random.default_rng(seed)
    dt = 0.02
    C = se2(5.0, 2.0, 0.3)  # triplet frame in L at the first measurement
    A = se2(0.1, -0.2, 0.05)  # raw odometry pose there
    G = se2(0.7, 0.3, -0.4)  # the filtered odometry's frame offset (/set_pose), used when imu fails
    B = G @ A
    t = t0_s
    leica_t, leica_r = [t], [_triplet_in_L(C)]
    raw_t, raw_T, filt_T, vive_T, filt_t = [], [], [], [], []
    cmd_rows = []
    expected = []
    # still before the first measurement
    for s in np.arange(t - 1.0, t, dt):
        raw_t.append(s), raw_T.append(A), filt_T.append(B), vive_T.append(C), filt_t.append(s + filt_offset_s)
    for leg in legs:
        T_L = se2(*leg["ref"])
        T_O = T_L @ se2(*leg["e"])
        T_Or = T_L @ se2(*leg["e_raw"])
        if not leg["imu_ok"]:
            T_O = T_Or
        ts = np.arange(t + dt / 2, t + 8.0, dt)

        def frac(s_):
            u = np.clip((s_ - (t + 0.5)) / 6.0, 0.0, 1.0)  # noqa: B023
            return 3 * u**2 - 2 * u**3

        for s_ in ts:
            Tr = A @ se2(*(frac(s_) * p(T_Or)))
            raw_t.append(s_), raw_T.append(Tr), vive_T.append(C @ se2(*(frac(s_) * leg["ref"])))
            sf = s_ + filt_offset_s
            filt_t.append(sf)
            if leg["imu_ok"]:
                Tf = B @ se2(*(frac(sf) * p(T_O)))
            else:
                Tf = G @ A @ se2(*(frac(sf) * p(T_Or)))
                Tf[:2, 2] += rng.normal(0, 1e-9, 2)
            filt_T.append(Tf)
        for s_ in np.arange(t + 0.05, t + 8.0, 0.05):  # /cmd_vel at 20 Hz, zeros when still
            moving = t + 0.5 <= s_ <= t + 6.5 and leg["vx"] != 0
            ramp = 0.5 if (s_ < t + 0.7 or s_ > t + 6.3) else 1.0
            v = (leg["vx"] * ramp, leg["vtheta"] * ramp) if moving else (0.0, 0.0)
            cmd_rows.append((s_, *v))
        A = A @ T_Or
        B = B @ T_O if leg["imu_ok"] else G @ A
        C = C @ T_L
        t += 8.0
        leica_t.append(t), leica_r.append(_triplet_in_L(C))
        expected.append(leg | {"dist": float(np.hypot(*T_Or[:2, 2]))})
    # a few still samples after the last measurement
    for s_ in np.arange(t + dt / 2, t + 0.5, dt):
        raw_t.append(s_), raw_T.append(A), filt_T.append(B), vive_T.append(C), filt_t.append(s_ + filt_offset_s)
    if leica_override:
        for k, r in leica_override.items():
            leica_r[k] = np.asarray(r, float)
    ns = lambda a: np.round(np.asarray(a) * NS).astype(np.int64)  # noqa: E731
    raw_ns = ns(raw_t)
    topics = {
        JACKAL.topics.odom_raw: ("nav_msgs/msg/Odometry", _odom_table(raw_ns, np.array(raw_T))),
        JACKAL.topics.odom_filtered: ("nav_msgs/msg/Odometry", _odom_table(ns(filt_t), np.array(filt_T))),
    }
    cmd = np.array(cmd_rows)
    z = np.zeros(len(cmd))
    topics[JACKAL.topics.cmd_vel] = (
        "geometry_msgs/msg/Twist",
        pd.DataFrame({"stamp_ns": ns(cmd[:, 0]), "time_ns": ns(cmd[:, 0]), "vx": cmd[:, 1], "vy": z,
                      "vz": z, "wx": z, "wy": z, "wz": cmd[:, 2]}),
    )  # fmt: skip
    lr = np.array(leica_r).reshape(len(leica_r), 9)
    lt = ns(np.array(leica_t) + 0.003)  # the message arrives a little after the measurement
    leica = pd.DataFrame({"stamp_ns": lt, "time_ns": lt})
    for i in range(3):
        for j, c in enumerate("xyz"):
            leica[f"{c}{i + 1}"] = lr[:, 3 * i + j]
    topics[JACKAL.reference.topic] = ("geometry_msgs/msg/PoseArray", leica)
    if vive:
        from scipy.spatial.transform import Rotation

        W = np.zeros((len(vive_T), 4, 4))  # the tracker (above the robot) in the floor frame
        W[:, :2, :2], W[:, :2, 3] = np.array(vive_T)[:, :2, :2], np.array(vive_T)[:, :2, 2]
        W[:, 2, 2], W[:, 2, 3], W[:, 3, 3] = 1.0, 0.45, 1.0
        V = (np.eye(4) if T_V_W is None else T_V_W) @ W
        q = Rotation.from_matrix(V[:, :3, :3]).as_quat()
        topics[JACKAL.topics.vive] = (
            "geometry_msgs/msg/PoseStamped",
            pd.DataFrame({"stamp_ns": raw_ns, "time_ns": raw_ns, "x": V[:, 0, 3], "y": V[:, 1, 3],
                          "z": V[:, 2, 3], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]}),
        )  # fmt: skip
    if drop_topic:
        topics.pop(drop_topic)
    write_bag(path, topics)
    return expected


def _random_loops(rng, n_loops, vtheta=0.1, imu_ok=True):
    legs = []
    for _ in range(n_loops):
        for sign in (1, -1):
            legs.append(
                {
                    "ref": np.array([sign * 3.0 + rng.normal(0, 0.02), rng.normal(0, 0.05), rng.normal(0, 0.05)]),
                    "e": rng.normal(0, [0.01, 0.02, 0.01]),
                    "e_raw": rng.normal(0, [0.01, 0.02, 0.03]) + [0.0, 0.05, 0.0],
                    "vx": 0.5 * sign,
                    "vtheta": vtheta * sign,
                    "imu_ok": imu_ok,
                }
            )
    return legs


def _baglist(folder: Path, name: str, lines: list[str], side="LEFT", title="traj") -> Path:
    f = folder / name
    f.write_text(f'{side} "{title}"\n' + "".join(ln + "\n" for ln in lines))
    return f


def test_extract_recovers_known_errors(tmp_path):
    rng = np.random.default_rng(1)
    legs = _random_loops(rng, 3)
    exp = make_legs_bag(tmp_path / "a.bag", legs)
    df = extract_legs([_baglist(tmp_path, "a.baglist", ["a.bag 3"], side="RIGHT")])
    assert list(df.columns) == list(LEG_COLUMNS)
    assert len(df) == 6 and df.attrs["skipped"] == [] and df.attrs["notes"] == []
    assert df["leg"].tolist() == [1, 2, 3, 4, 5, 6]
    assert df["loop"].tolist() == [1, 1, 2, 2, 3, 3]
    assert df["direction"].tolist() == ["forward", "backward"] * 3
    assert (df["side"] == "RIGHT").all() and (df["trajectory"] == "traj").all()
    assert (df["bag"] == "a.bag").all() and (df["baglist"] == "a.baglist").all()
    for row, leg in zip(df.itertuples(), exp, strict=True):
        np.testing.assert_allclose([row.e_x, row.e_y, row.e_theta], leg["e"], atol=1e-9)
        np.testing.assert_allclose([row.raw_e_x, row.raw_e_y, row.raw_e_theta], leg["e_raw"], atol=1e-9)
        np.testing.assert_allclose([row.ref_x, row.ref_y, row.ref_theta], leg["ref"], atol=1e-9)
        np.testing.assert_allclose([row.vive_x, row.vive_y, row.vive_theta], leg["ref"], atol=1e-9)
        filt = p(se2(*leg["ref"]) @ se2(*leg["e"]))
        np.testing.assert_allclose([row.filt_x, row.filt_y, row.filt_theta], filt, atol=1e-9)
        assert row.distance == pytest.approx(leg["dist"], abs=1e-9)
        assert (row.vx, row.vtheta) == (leg["vx"], leg["vtheta"])  # median of non-zero commands
        assert row.imu_ok is True or row.imu_ok == True  # noqa: E712
        assert row.t_end_ns - row.t_start_ns == 8 * NS


def test_imu_state_both_ways_and_loops_across_bags(tmp_path):
    rng = np.random.default_rng(2)
    make_legs_bag(tmp_path / "a.bag", _random_loops(rng, 2, vtheta=-0.2, imu_ok=True), vive=False)
    make_legs_bag(tmp_path / "b.bag", _random_loops(rng, 2, vtheta=-0.2, imu_ok=False), vive=False, seed=3)
    df = extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 2", "b.bag 2"], title="vtheta -0.2")])
    assert df["imu_ok"].dtype == bool
    assert df["imu_ok"].tolist() == [True] * 4 + [False] * 4
    assert df["loop"].tolist() == [1, 1, 2, 2, 3, 3, 4, 4]  # counted across the bags
    assert df["bag"].tolist() == ["a.bag"] * 4 + ["b.bag"] * 4
    assert df[["vive_x", "vive_y", "vive_theta"]].isna().all().all()
    assert sorted(set(zip(df.vx, df.vtheta))) == [(-0.5, 0.2), (0.5, -0.2)]
    # an improper IMU: the filtered error is the raw one
    b = df[df.bag == "b.bag"]
    e, e_raw = b[["e_x", "e_y", "e_theta"]].to_numpy(), b[["raw_e_x", "raw_e_y", "raw_e_theta"]].to_numpy()
    np.testing.assert_allclose(e, e_raw, atol=1e-8)


def test_tracks_are_the_reset_odometries_of_each_row(tmp_path):
    # the tracks come from the same pass over the bags: one per row, starting at the null pose
    # and ending at the row's final poses; an improper IMU gives identical raw and filtered tracks
    rng = np.random.default_rng(22)
    make_legs_bag(tmp_path / "a.bag", _random_loops(rng, 2, vtheta=0.2, imu_ok=True))
    make_legs_bag(tmp_path / "b.bag", _random_loops(rng, 1, vtheta=0.2, imu_ok=False), seed=5)
    lists = [_baglist(tmp_path, "l.baglist", ["a.bag 2", "b.bag 1"])]
    df, tracks = extract_legs(lists, return_tracks=True)
    pd.testing.assert_frame_equal(df, extract_legs(lists))
    assert len(tracks) == len(df) == 6 and all(isinstance(t, LegTrack) for t in tracks)
    for row, tr in zip(df.itertuples(), tracks, strict=True):
        assert (tr.bag, tr.leg, tr.t_start_ns) == (row.bag, row.leg, row.t_start_ns)
        for series, times, cols in ((tr.raw, tr.raw_time_ns, ("raw_x", "raw_y", "raw_theta")),
                                    (tr.filt, tr.filt_time_ns, ("filt_x", "filt_y", "filt_theta"))):  # fmt: skip
            assert series.shape == (len(times), 3) and len(times) > 300
            np.testing.assert_allclose(series[0], 0.0, atol=1e-12)
            np.testing.assert_allclose(series[-1], [getattr(row, c) for c in cols], atol=1e-12)
            assert times[0] <= row.t_start_ns < times[1] and times[-1] <= row.t_end_ns
            assert np.all(np.diff(times) > 0)
        if not row.imu_ok:
            np.testing.assert_allclose(tr.filt, tr.raw, atol=1e-8)
        else:
            assert np.abs(tr.filt[:, :2] - tr.raw[:, :2]).max() > 1e-3
    # the single-leg function on tables gives the same track
    from jou_lib.io.bags import read_topics

    tables = read_topics(tmp_path / "a.bag", [JACKAL.topics.odom_raw, JACKAL.topics.odom_filtered])
    one = leg_track(tables, int(df.t_start_ns[1]), int(df.t_end_ns[1]), bag="a.bag", leg=2)
    np.testing.assert_array_equal(one.filt, tracks[1].filt)
    np.testing.assert_array_equal(one.raw_time_ns, tracks[1].raw_time_ns)


def test_imu_state_with_offset_sample_grids(tmp_path):
    # the EKF publishes on its own grid (7 ms after the encoders): the rule compares the filtered
    # positions interpolated to the raw stamps; the interpolation error a·dt²/8 ≈ 2.5e-5 m stays
    # below the 0.1 mm threshold, so an uninitialised IMU is still recognised
    rng = np.random.default_rng(20)
    legs = _random_loops(rng, 1, imu_ok=False) + _random_loops(rng, 1, imu_ok=True)
    make_legs_bag(tmp_path / "a.bag", legs, filt_offset_s=0.007)
    df = extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 2"])])
    assert df["imu_ok"].tolist() == [False, False, True, True]


def test_vive_in_a_y_up_frame(tmp_path):
    # SteamVR's frame is y-up: the projection goes through the tracker's own (z-up) frame
    c, s = np.cos(2.2), np.sin(2.2)
    T_V_W = np.array([[c, s, 0.0, -1.8], [0.0, 0.0, 1.0, 1.3], [s, -c, 0.0, 4.6], [0, 0, 0, 1.0]])
    assert np.isclose(np.linalg.det(T_V_W[:3, :3]), 1.0)
    rng = np.random.default_rng(21)
    exp = make_legs_bag(tmp_path / "a.bag", _random_loops(rng, 1), T_V_W=T_V_W)
    df = extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 1"])])
    for row, leg in zip(df.itertuples(), exp, strict=True):
        np.testing.assert_allclose([row.vive_x, row.vive_y, row.vive_theta], leg["ref"], atol=1e-9)


def test_loop_counts_honoured_and_reported(tmp_path):
    rng = np.random.default_rng(4)
    make_legs_bag(tmp_path / "a.bag", _random_loops(rng, 3))
    make_legs_bag(tmp_path / "b.bag", _random_loops(rng, 1), seed=5)
    df = extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 2", "b.bag 4"])])
    assert df["bag"].tolist() == ["a.bag"] * 4 + ["b.bag"] * 2
    assert df["loop"].tolist() == [1, 1, 2, 2, 3, 3]
    notes = " | ".join(df.attrs["notes"])
    assert "a.bag has 3 complete loops, the first 2 taken" in notes
    assert "l.baglist:3: b.bag has 1 complete loops, 4 wanted" in notes


@pytest.mark.parametrize(
    "bad",
    [
        np.full((3, 3), np.nan),
        [[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.2, 1.0, 1.0]],  # 1 and 2 coincide
        [[1.0, 1.0, 1.0], [1.4, 1.0, 1.0], [1.2, 1.0, 1.0]],  # collinear
    ],
)
def test_degenerate_triplet_skips_and_counts(tmp_path, bad):
    rng = np.random.default_rng(6)
    make_legs_bag(tmp_path / "a.bag", _random_loops(rng, 3), leica_override={2: bad})
    df = extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 3"])])
    # Leica message 3 (index 2) ends leg 2 and starts leg 3: loop 1 (legs 1–2) and leg 3 are
    # lost; legs 3–4 no longer form a loop, so leg 4 is left out too; loop 3 (legs 5–6) stays.
    assert df["leg"].tolist() == [5, 6] and df["loop"].tolist() == [1, 1]
    reasons = {s["leg"]: s["reason"] for s in df.attrs["skipped"]}
    assert set(reasons) == {1, 2, 3, 4}
    assert "degenerate Leica triplet at the leg end" in reasons[2]
    assert "degenerate Leica triplet at the leg start" in reasons[3]
    assert "no complete loop" in reasons[1] and "no complete loop" in reasons[4]


def test_triplet_problem():
    C = se2(1.0, 2.0, 0.4)
    assert triplet_problem(_triplet_in_L(C)) is None
    # the thesis layout is collinear in xy but not in 3-D: it must be accepted
    assert triplet_problem(REFLECTORS_R[:3]) is None
    assert "coincide" in triplet_problem([[0, 0, 0], [0, 0, 0.0005], [1, 1, 0]])
    assert "xy" in triplet_problem([[0, 0, 0], [0, 0, 0.5], [1, 1, 0]])
    assert "collinear" in triplet_problem([[0, 0, 0], [1, 0, 0], [2, 0, 0.0002]])


def test_leg_without_motion_is_skipped(tmp_path):
    rng = np.random.default_rng(7)
    legs = _random_loops(rng, 2)
    legs[2] = dict(legs[2], vx=0.0, vtheta=0.0)  # no command on leg 3
    make_legs_bag(tmp_path / "a.bag", legs)
    df = extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 2"])])
    assert df["leg"].tolist() == [1, 2]
    reasons = {s["leg"]: s["reason"] for s in df.attrs["skipped"]}
    assert "no motion command" in reasons[3] and "no complete loop" in reasons[4]
    assert any("1 complete loops, 2 wanted" in n for n in df.attrs["notes"])


def test_remeasurement_at_a_standstill_does_not_break_a_loop(tmp_path):
    rng = np.random.default_rng(22)
    legs = _random_loops(rng, 2)
    still = {"ref": np.zeros(3), "e": np.zeros(3), "e_raw": np.zeros(3), "vx": 0.0, "vtheta": 0.0, "imu_ok": True}
    exp = make_legs_bag(tmp_path / "a.bag", [legs[0], still, legs[1], still, legs[2], legs[3]])
    df = extract_legs(_baglist(tmp_path, "l.baglist", ["a.bag 2"]))  # one baglist, not a list
    assert df["leg"].tolist() == [1, 3, 5, 6] and df["loop"].tolist() == [1, 1, 2, 2]
    assert {s["leg"] for s in df.attrs["skipped"]} == {2, 4}
    got = df[["e_x", "e_y", "e_theta"]].to_numpy()
    np.testing.assert_allclose(got, [exp[i]["e"] for i in (0, 2, 4, 5)], atol=1e-9)


def test_missing_topic_names_bag_topic_and_present_topics(tmp_path):
    rng = np.random.default_rng(8)
    make_legs_bag(tmp_path / "a.bag", _random_loops(rng, 1), drop_topic=JACKAL.topics.odom_filtered)
    with pytest.raises(JouError) as info:
        extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 1"])])
    assert info.value.where == f"a.bag: {JACKAL.topics.odom_filtered}"
    assert JACKAL.topics.odom_raw in info.value.what and JACKAL.reference.topic in info.value.what


def test_no_legs_is_an_error(tmp_path):
    rng = np.random.default_rng(9)
    legs = _random_loops(rng, 1)
    legs[0] = dict(legs[0], vx=0.0)
    make_legs_bag(tmp_path / "a.bag", legs)
    with pytest.raises(JouError, match="no complete loop"):
        extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 1"])])


def test_pair_loops():
    spec = [(1, "backward"), (2, "forward"), (3, "backward"), (4, "forward"), (6, "backward")]
    legs = [{"leg": k, "direction": d} for k, d in spec]
    loops, orphans = pair_loops(legs)
    assert [(a["leg"], b["leg"]) for a, b in loops] == [(2, 3)]
    assert [o["leg"] for o in orphans] == [1, 4, 6]


