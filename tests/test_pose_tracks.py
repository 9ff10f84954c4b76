"""jou_lib.pipeline.pose_tracks on tiny pose-referenced bags with a known answer: checkpoint errors in closed
form, a known clock offset and a known body offset recovered, the leg ends those of jou_lib.pipeline.legs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.io.bags import write_bag
from jou_lib.errors import JouError
from jou_lib.core.geometry import p, quaternion_from_yaw, se2
from jou_lib.pipeline.extract import extract_legs
from jou_lib.pipeline.pose_tracks import OdometryTrack, body_offsets, checkpoint_samples, clock_offsets, leg_tracks
from jou_lib.io.setup import setup_from_dict

NS = 1_000_000_000
T0 = 1_000 * NS


def _pose_table(t_ns, pose, odometry: bool) -> pd.DataFrame:
    q = quaternion_from_yaw(pose[:, 2])
    z = np.zeros(len(t_ns))
    cols = {"stamp_ns": t_ns, "time_ns": t_ns, "x": pose[:, 0], "y": pose[:, 1], "z": z,
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]}  # fmt: skip
    if odometry:
        cols |= {k: z for k in ("vx", "vy", "vz", "wx", "wy", "wz")}
    return pd.DataFrame(cols)


def _setup(clock_offset="auto", body=(0.0, 0.0, 0.0), length=0.5):
    return setup_from_dict({
        "name": "test-pose",
        "topics": {"odom_filtered": "/odometry/filtered", "odom_raw": "/odom"},
        "reference": {"kind": "pose", "topic": "/ref/pose", "body_in_base": list(body), "clock_offset": clock_offset},
        "legs": {"split": "distance", "length": length},
        "groups": {"by": "measured", "vx_edges": [-0.5, -0.1, 0.1, 0.5], "vtheta_edges": [-3.0, -0.1, 0.1, 3.0]},
    }, source="test.yaml")  # fmt: skip


def _write(path, t_true_s, base, odo_filt, odo_raw, *, body=(0.0, 0.0, 0.0), ref_lag_s=0.0):
    """A bag: odometries at 50 Hz, the tracked body (base · body) at 100 Hz with stamps ``ref_lag_s``
    behind the odometry's clock (the setup's offset is then +ref_lag_s). ``base``, ``odo_*``:
    functions of the true time (s) → [x, y, θ] arrays."""
    t_odo = np.arange(0.0, t_true_s, 0.02)
    t_ref = np.arange(0.0, t_true_s, 0.01)
    B = se2(*base(t_ref).T) @ se2(*body)
    write_bag(path, {
        "/odometry/filtered": ("nav_msgs/msg/Odometry", _pose_table(T0 + np.rint(t_odo * NS).astype(np.int64), odo_filt(t_odo), True)),
        "/odom": ("nav_msgs/msg/Odometry", _pose_table(T0 + np.rint(t_odo * NS).astype(np.int64), odo_raw(t_odo), True)),
        "/ref/pose": ("geometry_msgs/msg/PoseStamped", _pose_table(T0 + np.rint((t_ref - ref_lag_s) * NS).astype(np.int64), p(B), False)),
    })  # fmt: skip
    return path


V, EPS, ETA = 0.25, 0.02, 0.01  # m/s; the filtered odometry's scale error and heading gain (rad/m)


def _straight(t):
    return np.column_stack([V * t, np.zeros_like(t), np.zeros_like(t)])


def _filtered(t):  # positions (1 + ε) s along x, heading η s: e = (ε s, 0, η s) exactly (4.54)
    return np.column_stack([(1 + EPS) * V * t, np.zeros_like(t), ETA * V * t])


def _raw(t):  # 2 % short, no heading error: e = (−ε s, 0, 0)
    return np.column_stack([(1 - EPS) * V * t, np.zeros_like(t), np.zeros_like(t)])


@pytest.fixture(scope="module")
def straight_bag(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("pt") / "run_a.bag", 7.5, _straight, _filtered, _raw,
                  body=(0.05, -0.02, 0.4), ref_lag_s=0.3)  # fmt: skip


def test_checkpoint_samples():
    s = np.array([0.0, 0.2, 0.5, 0.7, 0.99, 1.0, 1.3, 1.52])
    np.testing.assert_array_equal(checkpoint_samples(s, 0.5), [2, 5, 7])  # ≥ 0.5, ≥ 1.0, the end
    np.testing.assert_array_equal(checkpoint_samples(s, 2.0), [7])  # only the end
    np.testing.assert_array_equal(checkpoint_samples(np.array([0.0, 0.6, 1.0]), 0.5), [1, 2])  # 1.0 reached at the end
    with pytest.raises(ValueError):
        checkpoint_samples(s, 0.0)


def test_checkpoint_errors_in_closed_form(straight_bag):
    setup = _setup(clock_offset=0.3, body=(0.05, -0.02, 0.4))
    legs, tracks = leg_tracks(straight_bag, setup, length=1.5)
    assert len(legs) == 1 and len(tracks) == 1  # 1.875 m driven: one leg of 1.5 m
    t = tracks[0]
    assert len(t.index) == 3
    s_ref = np.hypot(*t.T_ref[:, :2, 2].T)  # the reference's distance at each checkpoint (straight)
    assert s_ref[0] == pytest.approx(0.5, abs=V * 0.01 + 1e-9) and s_ref[1] == pytest.approx(1.0, abs=V * 0.01 + 1e-9)
    want = np.column_stack([EPS * s_ref, np.zeros(3), ETA * s_ref])
    np.testing.assert_allclose(t.errors, want, atol=1e-9)
    np.testing.assert_allclose(t.distance, (1 + EPS) * s_ref, atol=1e-9)  # the odometry's own path
    np.testing.assert_allclose(t.T_odo[0], np.eye(3), atol=1e-12)
    assert legs.attrs["clock_offset_s"] == {"run_a": pytest.approx(0.3, abs=1e-9)}
    # the raw odometry's track: e = (−ε s, 0, 0)
    _, raw = leg_tracks(straight_bag, setup, length=1.5, odometry="raw")
    np.testing.assert_allclose(raw[0].errors, np.column_stack([-EPS * s_ref, np.zeros(3), np.zeros(3)]), atol=1e-9)


def test_leg_ends_are_those_of_extract_legs(straight_bag):
    setup = _setup(clock_offset=0.3, body=(0.05, -0.02, 0.4))
    legs, tracks = leg_tracks(straight_bag, setup)
    ref = extract_legs(straight_bag, setup=setup)
    assert len(legs) == len(ref) == 3
    cols = ["t_start_ns", "t_end_ns", "vx", "vtheta", "e_x", "e_y", "e_theta", "raw_e_x", "d0"]
    pd.testing.assert_frame_equal(legs[cols].reset_index(drop=True), ref[cols].reset_index(drop=True))
    np.testing.assert_allclose([t.errors[-1] for t in tracks], ref[["e_x", "e_y", "e_theta"]].to_numpy(), atol=1e-12)
    assert all(len(t.index) == 1 for t in tracks)  # every = d0 = the leg length


def test_wrong_body_yaw_shows_as_a_lateral_error(tmp_path):
    """A body yaw stated δ too small turns the reference: a straight leg of a perfect odometry shows
    e_y = δ·d (odometry_checks.frame_yaw_error's closed form, here from the bag)."""
    bag = _write(tmp_path / "b.bag", 5.0, _straight, _straight, _straight, body=(0.0, 0.0, 0.3))
    delta = 0.01
    _, tracks = leg_tracks(bag, _setup(clock_offset=0.0, body=(0.0, 0.0, 0.3 - delta)), length=1.0)
    e, d = tracks[0].errors[-1], np.hypot(*tracks[0].T_ref[-1, :2, 2])
    assert e[1] == pytest.approx(np.sin(delta) * d, rel=1e-3)  # (R(δ) − I) t, t ≈ (d, 0) in the reference frame
    assert e[2] == pytest.approx(0.0, abs=1e-12)


def _turning(t):
    """A base driving at v(t) = 0.2 + 0.05 sin(0.7 t) m/s and turning with a chirp, ω(t) = 0.6 sin(0.1 π t²)
    rad/s — no period, so one clock offset fits (integrated finely)."""
    fine = np.arange(0.0, t.max() + 0.02, 0.001)
    w = 0.6 * np.sin(0.1 * np.pi * fine**2)
    v = 0.2 + 0.05 * np.sin(0.7 * fine)
    th = np.concatenate([[0.0], np.cumsum((w[1:] + w[:-1]) / 2 * 0.001)])
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(th[:-1]) * 0.001)])
    y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(th[:-1]) * 0.001)])
    return np.column_stack([np.interp(t, fine, x), np.interp(t, fine, y), np.interp(t, fine, th)])


def test_clock_offset_and_body_offset_recovered(tmp_path):
    body = (0.06, -0.03, 0.5)
    bag = _write(tmp_path / "turns.bag", 20.0, _turning, _turning, _turning, body=body, ref_lag_s=0.137)
    setup = _setup(clock_offset="auto", body=(0.0, 0.0, 0.45))
    off = clock_offsets(bag, setup).set_index("odometry")
    assert off.loc["filtered", "offset_s"] == pytest.approx(0.137, abs=2e-3)
    assert off.loc["raw", "offset_s"] == pytest.approx(0.137, abs=2e-3)
    assert off.loc["filtered", "yaw_rate_s"] == pytest.approx(0.137, abs=2e-3)
    legs, _ = leg_tracks(bag, setup)
    assert legs.attrs["clock_offset_s"]["turns"] == pytest.approx(off.loc["filtered", "offset_s"], abs=1e-9)  # the one applied
    b = body_offsets(bag, setup).iloc[0]
    assert b["x"] == pytest.approx(body[0], abs=2e-3) and b["y"] == pytest.approx(body[1], abs=2e-3)
    assert b["yaw"] == pytest.approx(body[2], abs=2e-3)
    assert b["yaw_minus_setup"] == pytest.approx(body[2] - 0.45, abs=2e-3)


def test_odometry_track_interpolates_by_stamp_and_unwraps():
    t = np.array([0, 10, 10, 20, 5], dtype=np.int64) * NS  # unsorted, a repeated stamp (the first kept)
    pose = np.array([[0, 0, 3.1], [1, 0, -3.1], [9, 9, 0.0], [2, 0, -3.0], [0.5, 0, 3.13]])
    df = _pose_table(t, pose, True)
    tr = OdometryTrack(df)
    np.testing.assert_array_equal(tr.t_ns, np.array([0, 5, 10, 20]) * NS)
    got = tr.at(np.array([15 * NS, 25 * NS]))
    assert got[0, 0] == pytest.approx(1.5)
    assert got[0, 2] == pytest.approx((2 * np.pi - 3.1 + 2 * np.pi - 3.0) / 2)  # along the continuous angle
    assert np.all(np.isnan(got[1]))  # outside the stamps


def test_errors(straight_bag, tmp_path):
    triplets = setup_from_dict({"topics": {"odom_filtered": "/odometry/filtered", "cmd_vel": "/cmd_vel"},
                                "reference": {"kind": "triplets", "topic": "/leica", "reflectors": {
                                    "LEFT": [[0.2, 0.2, 0.3], [-0.2, 0.2, 0.3], [-0.1, 0.2, 0.36]]}}})  # fmt: skip
    with pytest.raises(JouError, match="pose reference"):
        leg_tracks(straight_bag, triplets)
    with pytest.raises(ValueError, match="odometry"):
        leg_tracks(straight_bag, _setup(0.3), odometry="wheels")
    no_raw = setup_from_dict({"topics": {"odom_filtered": "/odometry/filtered"},
                              "reference": {"kind": "pose", "topic": "/missing/pose"},
                              "legs": {"split": "distance", "length": 0.5},
                              "groups": {"by": "measured", "vx_edges": [0.1, 0.5], "vtheta_edges": [-1, 1]}})  # fmt: skip
    with pytest.raises(JouError, match="no odom_raw"):
        leg_tracks(straight_bag, no_raw, odometry="raw")
    with pytest.raises(JouError, match="/missing/pose"):
        leg_tracks(straight_bag, no_raw)
