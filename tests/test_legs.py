"""Tests of jou_lib.legs: baglists, leg extraction from tiny bags, LEGS.csv, group statistics
and the outlier rule. Oracles: closed-form bags with known errors, numpy.cov, scipy's F."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from jou_lib import robot
from jou_lib.bags import write_bag
from jou_lib.errors import JouError
from jou_lib.geometry import p, quaternion_from_yaw, se2
from jou_lib.legs import (
    LEG_COLUMNS,
    REMOVAL_COLUMNS,
    Baglist,
    LegTrack,
    extract_legs,
    group_d0,
    group_statistics,
    leave_one_out_outlier_test,
    leg_track,
    pair_loops,
    parse_baglist,
    read_legs,
    triplet_problem,
    write_legs,
)

NS = 1_000_000_000

# --- baglists --------------------------------------------------------------------------------


def _touch(folder: Path, *names: str) -> None:
    for n in names:
        (folder / n).write_bytes(b"")


def test_parse_baglist_format(tmp_path):
    _touch(tmp_path, "a.bag", "b c.bag")
    sub = tmp_path / "lists"
    sub.mkdir()
    (sub / "x.bag").write_bytes(b"")
    f = tmp_path / "straight.baglist"
    f.write_text(
        "# a comment\n\n"
        '   LEFT "straight # 1"   # trailing comment\n'
        "a.bag 13\n"
        "# b.bag 5\n"
        '"b c.bag" 2 # spaces in the name\n'
        "lists/x.bag\t7\n"
    )
    bl = parse_baglist(f)
    assert isinstance(bl, Baglist)
    assert bl.side == "LEFT" and bl.title == "straight # 1"
    assert [(e.bag, e.loops, e.line) for e in bl.entries] == [
        (tmp_path / "a.bag", 13, 4),
        (tmp_path / "b c.bag", 2, 6),
        (tmp_path / "lists" / "x.bag", 7, 7),
    ]
    bag, loops, line = bl.entries[0]  # entries unpack as (bag, loops, line)
    assert loops == 13 and line == 4
    with pytest.raises(AttributeError):
        bl.side = "RIGHT"  # frozen


def test_parse_baglist_unquoted_title_and_right(tmp_path):
    _touch(tmp_path, "a.bag")
    f = tmp_path / "t.txt"
    f.write_text("right vtheta 0.1 forward\na.bag 1\n")
    bl = parse_baglist(f)
    assert bl.side == "RIGHT" and bl.title == "vtheta 0.1 forward"
    f.write_text("LEFT\na.bag 1\n")
    assert parse_baglist(f).title == "t"  # no title: the file's stem


@pytest.mark.parametrize(
    "text, line, what",
    [
        ('MIDDLE "x"\na.bag 1\n', 1, "LEFT or RIGHT"),
        ('a.bag 3\n', 1, "LEFT or RIGHT"),
        ('# c\nLEFT "x" extra\na.bag 1\n', 2, "extra fields"),
        ('LEFT "x"\na.bag\n', 2, "missing the count"),
        ('LEFT "x"\n\na.bag 0\n', 3, "positive integer"),
        ('LEFT "x"\na.bag -2\n', 2, "positive integer"),
        ('LEFT "x"\na.bag 2.5\n', 2, "positive integer"),
        ('LEFT "x"\na.bag three\n', 2, "positive integer"),
        ('LEFT "x"\na.bag 1\nmissing.bag 4\n', 3, "bag file missing"),
        ('LEFT "x"\na.bag 1 2\n', 2, "extra fields"),
        ('LEFT "x"\na.bag 1\na.bag 2\n', 3, "listed twice"),
        ("# only comments\n\n", 2, "empty baglist"),
        ("", 1, "empty baglist"),
        ('# c\nLEFT "x"\n# a.bag 1\n', 2, "no bags"),
        ('LEFT "x\na.bag 1\n', 1, "cannot parse"),
    ],
)
def test_parse_baglist_errors(tmp_path, text, line, what):
    _touch(tmp_path, "a.bag")
    f = tmp_path / "bad.baglist"
    f.write_text(text)
    with pytest.raises(JouError) as info:
        parse_baglist(f)
    assert info.value.where == f"{f}:{line}"
    assert what in info.value.what
    assert str(info.value).startswith(f"{f}:{line}: ")


def test_parse_baglist_missing_file(tmp_path):
    with pytest.raises(JouError, match="no such baglist"):
        parse_baglist(tmp_path / "nope.baglist")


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
        robot.TOPIC_ODOM_RAW: ("nav_msgs/msg/Odometry", _odom_table(raw_ns, np.array(raw_T))),
        robot.TOPIC_ODOM_FILTERED: ("nav_msgs/msg/Odometry", _odom_table(ns(filt_t), np.array(filt_T))),
    }
    cmd = np.array(cmd_rows)
    z = np.zeros(len(cmd))
    topics[robot.TOPIC_CMD_VEL] = (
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
    topics[robot.TOPIC_LEICA] = ("geometry_msgs/msg/PoseArray", leica)
    if vive:
        from scipy.spatial.transform import Rotation

        W = np.zeros((len(vive_T), 4, 4))  # the tracker (above the robot) in the floor frame
        W[:, :2, :2], W[:, :2, 3] = np.array(vive_T)[:, :2, :2], np.array(vive_T)[:, :2, 2]
        W[:, 2, 2], W[:, 2, 3], W[:, 3, 3] = 1.0, 0.45, 1.0
        V = (np.eye(4) if T_V_W is None else T_V_W) @ W
        q = Rotation.from_matrix(V[:, :3, :3]).as_quat()
        topics[robot.TOPIC_VIVE] = (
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
    from jou_lib.bags import read_topics

    tables = read_topics(tmp_path / "a.bag", [robot.TOPIC_ODOM_RAW, robot.TOPIC_ODOM_FILTERED])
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
    assert triplet_problem(robot.REFLECTORS_R[:3]) is None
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
    make_legs_bag(tmp_path / "a.bag", _random_loops(rng, 1), drop_topic=robot.TOPIC_ODOM_FILTERED)
    with pytest.raises(JouError) as info:
        extract_legs([_baglist(tmp_path, "l.baglist", ["a.bag 1"])])
    assert info.value.where == f"a.bag: {robot.TOPIC_ODOM_FILTERED}"
    assert robot.TOPIC_ODOM_RAW in info.value.what and robot.TOPIC_LEICA in info.value.what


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


# --- LEGS.csv --------------------------------------------------------------------------------


def _legs_frame(rng, n=6) -> pd.DataFrame:
    rows = []
    for k in range(n):
        row = {c: rng.normal() for c in LEG_COLUMNS}
        row |= {"trajectory": "straight, \"q\"", "side": "LEFT", "baglist": "b.baglist", "bag": "a.bag",
                "leg": k + 1, "loop": k // 2 + 1, "direction": ("forward", "backward")[k % 2],
                "t_start_ns": 10**18 + k, "t_end_ns": 10**18 + k + 1, "imu_ok": bool(k % 3)}  # fmt: skip
        rows.append(row)
    df = pd.DataFrame(rows, columns=list(LEG_COLUMNS))
    df.loc[1, ["vive_x", "vive_y", "vive_theta"]] = np.nan
    return df


def test_legs_csv_round_trip(tmp_path):
    df = _legs_frame(np.random.default_rng(10))
    f = tmp_path / "out" / "LEGS.csv"
    write_legs(df, f)
    back = read_legs(f)
    pd.testing.assert_frame_equal(back, df, check_exact=True)
    assert back.attrs["source_files"] == ["LEGS.csv"]
    assert not [x for x in f.parent.iterdir() if x.name != "LEGS.csv"]  # no temporary left


def test_write_legs_atomic_on_error(tmp_path):
    df = _legs_frame(np.random.default_rng(11)).drop(columns=["e_x"])
    with pytest.raises(JouError, match="e_x"):
        write_legs(df, tmp_path / "LEGS.csv")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "edit, where, what",
    [
        (lambda t: t.replace("e_theta,", "e_thet,", 1), "header", "e_theta"),
        (lambda t: _field(t, 2, "e_x", "abc"), "row 2", "could not convert"),
        (lambda t: _field(t, 3, "e_y", "inf"), "row 3", "e_y is not finite"),
        (lambda t: _field(t, 1, "imu_ok", "maybe"), "row 1", "imu_ok"),
        (lambda t: _field(t, 4, "leg", "1.5"), "row 4", "invalid literal"),
        (lambda t: _field(t, 2, "side", "UP"), "row 2", "LEFT or RIGHT"),
        (lambda t: _field(t, 5, "direction", "sideways"), "row 5", "forward or backward"),
        (lambda t: t.rstrip("\n").rsplit(",", 1)[0] + "\n", "row 6", "fields"),
    ],
)
def test_read_legs_errors(tmp_path, edit, where, what):
    f = tmp_path / "LEGS.csv"
    write_legs(_legs_frame(np.random.default_rng(12)), f)
    f.write_text(edit(f.read_text()))
    with pytest.raises(JouError) as info:
        read_legs(f)
    assert info.value.where == f"{f}: {where}"
    assert what in info.value.what


def _field(text: str, row: int, col: str, value: str) -> str:
    import csv
    import io

    rows = list(csv.reader(io.StringIO(text)))
    rows[row][rows[0].index(col)] = value
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    return out.getvalue()


def test_read_legs_empty_and_missing(tmp_path):
    f = tmp_path / "LEGS.csv"
    with pytest.raises(JouError, match="no such file"):
        read_legs(f)
    f.write_text("# comment only\n")
    with pytest.raises(JouError, match="empty"):
        read_legs(f)
    f.write_text(",".join(LEG_COLUMNS) + "\n")
    with pytest.raises(JouError, match="no data rows"):
        read_legs(f)


# --- group statistics and the outlier rule ---------------------------------------------------

SIGMA = np.array([[10.5, -1.8, -3.0], [-1.8, 28.2, 13.2], [-3.0, 13.2, 19.7]]) * 1e-6  # thesis-like
MU = np.array([0.048, -0.009, -0.007])


def _group(rng, n, traj="straight", vx=0.5, vtheta=0.0, imu_ok=True, dist=3.01):
    e = rng.multivariate_normal(MU, SIGMA, size=n)
    return pd.DataFrame(
        {"trajectory": traj, "vx": vx, "vtheta": vtheta, "imu_ok": imu_ok,
         "e_x": e[:, 0], "e_y": e[:, 1], "e_theta": e[:, 2], "distance": dist + rng.normal(0, 0.01, n),
         "bag": "a.bag", "leg": np.arange(1, n + 1), "loop": np.arange(1, n + 1),
         "direction": "forward" if vx > 0 else "backward"}
    )  # fmt: skip


def test_leave_one_out_statistic_is_exactly_F():
    # the p-value of one leg against the others is uniform for Gaussian legs (Hotelling)
    rng = np.random.default_rng(13)
    n = 8
    pv = np.array([leave_one_out_outlier_test(rng.multivariate_normal(MU, SIGMA, n))[3][0] for _ in range(3000)])
    assert sps.kstest(pv, "uniform").pvalue > 1e-3
    with pytest.raises(ValueError):
        leave_one_out_outlier_test(np.zeros((4, 3)))


def test_leave_one_out_matches_direct_formula():
    rng = np.random.default_rng(14)
    X = rng.multivariate_normal(MU, SIGMA, 12)
    d2, T2, F, pv = leave_one_out_outlier_test(X)
    o = np.delete(X, 5, axis=0)
    diff = X[5] - o.mean(axis=0)
    ref = diff @ np.linalg.inv(np.cov(o, rowvar=False)) @ diff
    m, dim = 11, 3
    assert d2[5] == pytest.approx(ref, rel=1e-10)
    assert T2[5] == pytest.approx(ref * m / (m + 1), rel=1e-10)
    assert F[5] == pytest.approx(T2[5] * (m - dim) / (dim * (m - 1)), rel=1e-10)
    assert pv[5] == pytest.approx(sps.f.sf(F[5], dim, m - dim), rel=1e-10)


def test_gross_outlier_removed_exactly():
    rng = np.random.default_rng(15)
    legs = _group(rng, 40)
    legs.loc[17, "e_y"] += 0.05  # ≈ 9 standard deviations
    groups, rem = group_statistics(legs)
    assert list(rem.columns) == list(REMOVAL_COLUMNS)
    out = rem[rem.reason == "outlier"]
    assert out["leg"].tolist() == [18]
    assert out["p_value"].iloc[0] < out["threshold"].iloc[0] == pytest.approx(0.01 / 40)
    (g,) = groups
    assert g.n == 39 and g.n_outliers == 1
    kept = legs.drop(index=17)[["e_x", "e_y", "e_theta"]].to_numpy()
    np.testing.assert_allclose(g.mean, kept.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(g.cov, np.cov(kept, rowvar=False), rtol=1e-12)
    # ddof = 0: the 1/n normalisation of (4.56)
    g0 = group_statistics(legs, ddof=0)[0][0]
    np.testing.assert_allclose(g0.cov, np.cov(kept, rowvar=False, ddof=0), rtol=1e-12)
    # alpha None: no removal
    gn = group_statistics(legs, outlier_alpha=None)[0][0]
    assert gn.n == 40 and gn.n_outliers == 0


def test_false_removal_rate_is_calibrated():
    rng = np.random.default_rng(16)
    frames = [_group(rng, 30, traj=f"t{k}") for k in range(200)]
    groups, rem = group_statistics(pd.concat(frames, ignore_index=True), outlier_alpha=0.01)
    assert len(groups) == 200
    rate = rem[rem.reason == "outlier"]["trajectory"].nunique() / 200
    assert 0.0 <= rate <= 0.06


def test_stats_equal_numpy_cov_and_keys():
    rng = np.random.default_rng(17)
    legs = pd.concat(
        [_group(rng, 20, vtheta=0.1), _group(rng, 15, vx=-0.5, vtheta=-0.1), _group(rng, 12, vtheta=0.1, imu_ok=False)],
        ignore_index=True,
    )
    groups, _ = group_statistics(legs, outlier_alpha=0)
    assert [(g.vx, g.vtheta, g.imu_ok, g.n) for g in groups] == [
        (0.5, 0.1, True, 20),
        (-0.5, -0.1, True, 15),
        (0.5, 0.1, False, 12),
    ]
    for g in groups:
        sel = legs[(legs.vx == g.vx) & (legs.vtheta == g.vtheta) & (legs.imu_ok == g.imu_ok)]
        e = sel[["e_x", "e_y", "e_theta"]].to_numpy()
        np.testing.assert_allclose(g.mean, e.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(g.cov, np.cov(e, rowvar=False), rtol=1e-12)
        assert g.d0 == 3.0
        assert g.source == "jou stats from legs"


def test_small_groups_reported_not_fitted(tmp_path):
    rng = np.random.default_rng(18)
    legs = pd.concat([_group(rng, 10), _group(rng, 3, vtheta=0.2), _group(rng, 4, vtheta=-0.2)], ignore_index=True)
    f = tmp_path / "LEGS.csv"
    full = pd.DataFrame({c: legs[c] if c in legs else 0.0 for c in LEG_COLUMNS})
    full["side"], full["baglist"], full["t_start_ns"], full["t_end_ns"] = "LEFT", "x", 0, 1
    write_legs(full, f)
    groups, rem = group_statistics([f])
    assert [(g.vtheta, g.n) for g in groups] == [(0.0, 10), (-0.2, 4)]
    assert groups[0].source == "jou stats from LEGS.csv"
    small = rem[rem.reason == "too few legs"]
    assert small[["vtheta", "n_group"]].values.tolist() == [[0.2, 3]]
    assert rem[rem.reason == "no outlier test"]["vtheta"].tolist() == [-0.2]
    with pytest.raises(JouError, match="no group has 4 or more legs"):
        group_statistics(_group(rng, 3))


def test_group_d0():
    assert group_d0([2.9, 3.05, 3.1]) == 3.0
    assert group_d0([2.74, 2.75, 2.76]) == 3.0  # the triplet frame's path on an arc at vθ = 0.2
    assert group_d0([2.0004, 2.0006, 2.0], d0=2.0) == 2.0
    assert group_d0([1.2342, 1.2341, 1.2343], d0=None) == 1.234
    with pytest.raises(JouError, match="not near d0 = 3 m"):
        group_d0([2.0, 2.0])
