"""Legs of a pose reference (a motion-capture-style bag): legs by ``distance``, groups by
``measured`` velocity, the reference's clock shifted and recovered from the motion, the tracked body
off base_link. Oracle: a robot driven along exact arcs, its odometry with a known scale error and
heading drift (also exact arcs), so every leg's error has a closed form at any two instants."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from jou_lib import cli
from jou_lib.io.bags import write_bag
from jou_lib.errors import JouError
from jou_lib.io.formats import read_legs, write_tum
from jou_lib.core.geometry import p, quaternion_from_yaw, se2, se2_inv
from jou_lib.pipeline.groups import group_statistics
from jou_lib.pipeline.legs import extract_legs, path_length, reference_track
from jou_lib.io.setup import setup_from_dict

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
#: (v m/s, ω rad/s, duration s): driven continuously, velocity changes are steps
SEGMENTS = [(0.0, 0.0, 2.0), (0.4, 0.0, 8.0), (0.4, 0.3, 8.0), (0.3, -0.4, 7.0), (-0.3, 0.0, 6.0),
            (0.5, 0.2, 8.0), (0.2, -0.6, 6.0), (0.4, 0.0, 8.0), (0.0, 0.0, 2.0)]  # fmt: skip
SCALE = 0.03  # the odometry counts 3 % too much distance
DRIFT = 0.02  # rad per metre driven, turning left
BODY = (0.12, -0.05, 0.4)  # the tracked body in base_link (x, y, yaw)
SHIFT_S = 0.1373  # the reference's clock runs this much behind the odometry's


def _arc(v: float, w: float, t: np.ndarray) -> np.ndarray:
    """Pose (n, 3) after driving at (v, ω) for times t from the origin (exact)."""
    th = w * t
    if abs(w) < 1e-12:
        return np.column_stack([v * t, np.zeros_like(t), th])
    return np.column_stack([v / w * np.sin(th), v / w * (1 - np.cos(th)), th])


def _pose(t_s: np.ndarray, odometry: bool) -> np.ndarray:
    """SE(2) poses (n, 3, 3) of the true robot (or of its odometry) at times t (s from T0)."""
    t_s = np.asarray(t_s, float)
    out = np.empty((len(t_s), 3, 3))
    start, T = 0.0, np.eye(3)
    for v, w, dur in SEGMENTS:
        if odometry:
            v, w = v * (1 + SCALE), w + DRIFT * abs(v)
        sel = (t_s >= start) & (t_s <= start + dur)
        if sel.any():
            out[sel] = T @ se2(*_arc(v, w, t_s[sel] - start).T)
        T = T @ se2(*_arc(v, w, np.array([dur]))[0])
        start += dur
    after = t_s > start
    out[after] = T
    return out


DURATION = sum(d for *_, d in SEGMENTS)


def _odometry_table(rate: float = 50.0) -> pd.DataFrame:
    t = np.arange(0, DURATION, 1 / rate)
    P = p(_pose(t, odometry=True))
    q = quaternion_from_yaw(P[:, 2])
    ns = T0 + np.round(t * NS).astype(np.int64)
    z = np.zeros(len(t))
    df = pd.DataFrame({"stamp_ns": ns, "time_ns": ns, "x": P[:, 0], "y": P[:, 1], "z": z, "qx": q[:, 0], "qy": q[:, 1],
                       "qz": q[:, 2], "qw": q[:, 3], "vx": z, "vy": z, "vz": z, "wx": z, "wy": z, "wz": z})  # fmt: skip
    df.attrs.update(frame_id="odom", child_frame_id="base_link")
    return df


def _reference_table(rate: float = 100.0) -> pd.DataFrame:
    t = np.arange(0, DURATION, 1 / rate)
    W = se2(0.7, -1.2, 2.0)  # the mocap's world frame is not the odometry's
    B = p(W @ _pose(t, odometry=False) @ se2(*BODY))
    q = quaternion_from_yaw(B[:, 2])
    ns = T0 + np.round((t - SHIFT_S) * NS).astype(np.int64)  # stamped on the mocap's clock
    df = pd.DataFrame({"stamp_ns": ns, "time_ns": ns + int(SHIFT_S * NS), "x": B[:, 0], "y": B[:, 1], "z": 0.3,
                       "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]})  # fmt: skip
    df.attrs.update(frame_id="world")
    return df


SETUP = {
    "name": "mocap-test",
    "topics": {"odom_filtered": "/odom"},
    "reference": {"kind": "pose", "topic": "/mocap/robot", "body_in_base": list(BODY), "clock_offset": "auto"},
    "legs": {"split": "distance", "length": 1.0},
    "groups": {"by": "measured", "vx_edges": [-0.5, -0.1, 0.1, 0.6], "vtheta_edges": [-0.8, -0.25, -0.1, 0.1, 0.25, 0.8]},
}


@pytest.fixture(scope="module")
def mocap_bag(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("mocap")
    write_bag(d / "run.bag", {"/odom": ("nav_msgs/msg/Odometry", _odometry_table()),
                              "/mocap/robot": ("geometry_msgs/msg/PoseStamped", _reference_table())})  # fmt: skip
    return d / "run.bag"


def _expected(t0_ns: int, t1_ns: int) -> np.ndarray:
    """The closed-form error (4.54) of the odometry over [t0, t1] (odometry clock)."""
    t = (np.array([t0_ns, t1_ns]) - T0) / NS
    A, O = _pose(t, False), _pose(t, True)
    return p(se2_inv(se2_inv(A[0]) @ A[1]) @ (se2_inv(O[0]) @ O[1]))


def _mean_velocity(t0_ns: int, t1_ns: int) -> tuple[float, float]:
    """Signed distance / duration and heading change / duration of the true motion (exact)."""
    a, b = (t0_ns - T0) / NS, (t1_ns - T0) / NS
    dist = turn = 0.0
    start = 0.0
    for v, w, dur in SEGMENTS:
        overlap = max(0.0, min(b, start + dur) - max(a, start))
        dist, turn = dist + v * overlap, turn + w * overlap
        start += dur
    return dist / (b - a), turn / (b - a)


def _centre(value: float, edges: list[float]) -> float:
    i = int(np.digitize(value, edges)) - 1
    return (edges[i] + edges[i + 1]) / 2


def test_pose_reference_distance_legs_measured_groups_and_the_clock(mocap_bag):
    setup = setup_from_dict(SETUP, "mocap.yaml")
    ref = reference_track(mocap_bag, setup)
    offset = (ref.t_ns[0] - _reference_table()["stamp_ns"].iloc[0]) * 1e-9
    assert offset == pytest.approx(SHIFT_S, abs=2e-3)  # < 0.2 of a 10 ms sample
    legs = extract_legs(mocap_bag, setup=setup)
    notes = "\n".join(legs.attrs["notes"])
    assert "clock offset" in notes and "no odom_raw" in notes
    assert legs["imu_ok"].all() and (legs["d0"] == 1.0).all() and (legs["loop"] == 0).all()
    assert (legs["trajectory"] == "mocap-test").all() and (legs["bag"] == "run.bag").all() and (legs["side"] == "").all()
    total = sum(abs(v) * d for v, _, d in SEGMENTS)
    skipped = legs.attrs["skipped"]
    assert len(legs) + len(skipped) == int(total)  # consecutive 1 m legs over 18.7 m (the last 0.7 m: no leg)
    # the leg across the turn from forward to backward: its mean vx is near 0, in the bin around 0
    assert len(skipped) == 1 and "around 0" in skipped[0]["reason"]
    vx, _ = _mean_velocity(skipped[0]["t_start_ns"], skipped[0]["t_end_ns"])
    assert -0.1 < vx < 0.1
    for leg in legs.itertuples():
        np.testing.assert_allclose([leg.e_x, leg.e_y, leg.e_theta], _expected(leg.t_start_ns, leg.t_end_ns), atol=1e-4)
        # the reference's path over the leg: at least d0, at most one 10 ms step more
        t = np.arange(leg.t_start_ns, leg.t_end_ns + 1, NS // 100)
        s = path_length(p(_pose((t - T0) / NS, False))[:, :2])[-1]
        assert 1.0 - 1e-6 <= s <= 1.0 + 0.5 * 0.01 + 1e-6
        # its measured velocities, binned: the oracle's mean velocities fall in the same bins
        vx, vth = _mean_velocity(leg.t_start_ns, leg.t_end_ns)
        assert leg.vx == _centre(vx, SETUP["groups"]["vx_edges"]) and leg.vtheta == _centre(vth, SETUP["groups"]["vtheta_edges"])
    assert set(legs["direction"]) == {"forward", "backward"}
    groups, _ = group_statistics(legs, outlier_alpha=None)
    assert {g.d0 for g in groups} == {1.0}


def test_a_given_clock_offset_is_used_as_given(mocap_bag):
    doc = yaml.safe_load(yaml.safe_dump(SETUP))
    doc["reference"]["clock_offset"] = SHIFT_S
    ref = reference_track(mocap_bag, setup_from_dict(doc, "m.yaml"))
    assert (ref.t_ns[0] - _reference_table()["stamp_ns"].iloc[0]) == round(SHIFT_S * NS)
    doc["reference"]["clock_offset"] = 0.0  # a wrong offset: legs across a change of velocity go wrong

    def worst(legs):
        return max(np.max(np.abs([r.e_x, r.e_y, r.e_theta] - _expected(r.t_start_ns + (0 if legs is right else round(SHIFT_S * NS)),
                                                                       r.t_end_ns + (0 if legs is right else round(SHIFT_S * NS)))))
                   for r in legs.itertuples())  # fmt: skip

    right = extract_legs(mocap_bag, setup=setup_from_dict(SETUP, "m.yaml"))
    wrong = extract_legs(mocap_bag, setup=setup_from_dict(doc, "m.yaml"))
    assert worst(right) < 1e-4 < 1e-2 < worst(wrong)


@pytest.mark.parametrize("kind", ["tum", "nav_msgs/msg/Odometry", "geometry_msgs/msg/TransformStamped"])
def test_the_same_legs_from_a_tum_file_an_odometry_or_a_transform_topic(mocap_bag, tmp_path, kind):
    ref = _reference_table()
    doc = yaml.safe_load(yaml.safe_dump(SETUP))
    bag = tmp_path / "run.bag"
    topics = {"/odom": ("nav_msgs/msg/Odometry", _odometry_table())}
    if kind == "tum":
        write_tum(tmp_path / "run_mocap.tum", ref["stamp_ns"], np.column_stack([ref["x"], ref["y"], 2 * np.arctan2(ref["qz"], ref["qw"])]))
        doc["reference"] = {k: v for k, v in doc["reference"].items() if k != "topic"} | {"file": "{stem}_mocap.tum"}
    else:
        table = ref.copy()
        if kind.endswith("Odometry"):
            for c in ("vx", "vy", "vz", "wx", "wy", "wz"):
                table[c] = 0.0
        table.attrs.update(frame_id="world", child_frame_id="robot")
        topics["/mocap/robot"] = (kind, table)
    write_bag(bag, topics)
    got = extract_legs(bag, setup=setup_from_dict(doc, "m.yaml"))
    want = extract_legs(mocap_bag, setup=setup_from_dict(SETUP, "m.yaml"))
    assert len(got) == len(want)
    tol = 1e-6 if kind == "tum" else 1e-12  # TUM keeps positions to 17 digits, stamps to the ns
    np.testing.assert_allclose(got[["e_x", "e_y", "e_theta"]].to_numpy(), want[["e_x", "e_y", "e_theta"]].to_numpy(), atol=tol)


def test_pose_reference_errors(mocap_bag, tmp_path):
    doc = yaml.safe_load(yaml.safe_dump(SETUP))
    doc["reference"]["topic"] = "/vicon/other"
    with pytest.raises(JouError, match="/vicon/other: topic missing from the bag"):
        extract_legs(mocap_bag, setup=setup_from_dict(doc, "m.yaml"))
    doc = yaml.safe_load(yaml.safe_dump(SETUP))
    doc["reference"] = {"kind": "pose", "file": "missing.tum", "clock_offset": 0.0}
    with pytest.raises(JouError, match="missing.tum: no such file"):
        extract_legs(mocap_bag, setup=setup_from_dict(doc, "m.yaml"))
    # a reference whose motion has nothing to do with the odometry: the clock cannot be aligned
    ref = _reference_table()
    rng = np.random.default_rng(4)
    ref["x"] = np.cumsum(rng.normal(0, 0.004, len(ref)))
    ref["y"] = np.cumsum(rng.normal(0, 0.004, len(ref)))
    write_bag(tmp_path / "bad.bag", {"/odom": ("nav_msgs/msg/Odometry", _odometry_table()),
                                     "/mocap/robot": ("geometry_msgs/msg/PoseStamped", ref)})  # fmt: skip
    with pytest.raises(JouError, match="/mocap/robot"):
        extract_legs(tmp_path / "bad.bag", setup=setup_from_dict(SETUP, "m.yaml"))


def test_cli_extract_stats_on_a_mocap_bag(mocap_bag, tmp_path, capsys):
    f = tmp_path / "mocap.yaml"
    f.write_text(yaml.safe_dump(SETUP))
    assert cli.main(["extract", str(mocap_bag), "--setup", str(f), "--out", str(tmp_path / "L.csv")]) == 0
    err = capsys.readouterr().err
    assert "clock offset +0.13" in err
    legs = read_legs(tmp_path / "L.csv")
    assert (legs["d0"] == 1.0).all()
    # d0 travels with the legs: no --d0 needed
    assert cli.main(["stats", str(tmp_path / "L.csv"), "--out", str(tmp_path / "S.csv")]) == 0
    assert set(pd.read_csv(tmp_path / "S.csv")["d0"]) == {1.0}
