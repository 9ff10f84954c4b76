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
from jou_lib.pipeline.extract import extract_legs
from jou_lib.pipeline.track import path_length, reference_track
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


# --- a robot nobody here has seen (issue 18, items 4-7): recordings of tests/synth_robot.py, whose
# truth (the clock model, the body pose, every leg's error, path and mean velocity) is known ---

import synth_robot as S  # noqa: E402


def _setup(**reference) -> dict:
    doc = S.pose_setup(**reference)
    return doc


def _bag(rec: S.Recording, path: Path, **tables) -> Path:
    return rec.write(path, **tables)


def _close(got, want, tol) -> None:
    """Each component within its own tolerance (0.5 mm / 2 mrad of jitter at both ends, 4σ and more)."""
    d = np.abs(np.asarray(got, float) - np.asarray(want, float))
    assert np.all(d <= np.asarray(tol)), (got, want)


@pytest.mark.parametrize(
    "hz, jitter, v",
    [(100, 5e-4, 0.05), (200, 1e-4, 0.02), (50, 2e-3, 0.02), (200, 2e-3, 1.0), (50, 1e-4, 1.0)],
)
def test_jitter_does_not_lengthen_the_legs(tmp_path, hz, jitter, v):
    # a robot already moving at v along a line and then an arc of 0.5 m radius, the reference jittered;
    # the leg length is the robot's path, and so its measured speed: the vx bin is v ± 1 % only
    d0 = max(0.5, 200 * v / hz)  # one reference step is at most 0.5 % of a leg
    drive = S.Drive(((v, 0.0, 1.2 * d0 / v + 1.0), (v, v / 0.5, 1.2 * d0 / v)), ramp_s=0.5)
    T = drive.duration
    rec = S.record(drive, jitter_m=jitter, jitter_rad=jitter * 4, mocap_hz=hz, mocap_span=(1.0, T), odom_span=(1.0, T), seed=hz)
    bag = _bag(rec, tmp_path / "j.bag")
    doc = _setup(body_in_base=[0.0, 0.0, 0.0], clock_offset=0.0, clock_rate=1.0)
    doc["legs"] = {"split": "distance", "length": d0, "min_step": 0.002}
    doc["groups"] = {"by": "measured", "vx_edges": [0.99 * v, 1.01 * v], "vtheta_edges": [-2.0, 2.0]}
    legs = extract_legs(bag, setup=setup_from_dict(doc, "j.yaml"))
    assert legs.attrs["skipped"] == [], legs.attrs["skipped"]  # none outside the v ± 1 % bin
    assert len(legs) == 2
    step = v / hz
    for leg in legs.itertuples():
        path = rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["path"]
        assert 0.99 * d0 <= path <= 1.01 * d0 + step, (path, d0)
        assert leg.distance == pytest.approx(path * 1.01, rel=0.011)  # the odometry's own path (+1 % scale)


def test_legs_start_where_both_streams_cover(tmp_path):
    # the reference starts 4 s before the odometry (and ends after it): the first leg is not lost
    drive = S.straight_run(0.1, 2.0, still_s=2.0, back=False)
    T = drive.duration
    rec = S.record(drive, jitter_m=2e-4, mocap_span=(0.0, T), odom_span=(4.0, T - 1.0))
    legs = extract_legs(_bag(rec, tmp_path / "c.bag"), setup=setup_from_dict(_setup(body_in_base=[0, 0, 0], clock_offset=0.0, clock_rate=1.0), "c.yaml"))
    assert not [s for s in legs.attrs["skipped"] if "cover" in s["reason"]]
    t_odo0 = int(rec.odom["stamp_ns"].iloc[0])
    assert legs["t_start_ns"].iloc[0] >= t_odo0 and legs["t_start_ns"].iloc[0] - t_odo0 <= 10_000_000  # one mocap sample
    covered = rec.leg_truth(t_odo0, int(rec.odom["stamp_ns"].iloc[-1]))["path"]
    assert len(legs) == int(covered // 0.5) == 3  # 2 m driven, 0.2 m before the odometry starts: three 0.5 m legs
    for leg in legs.itertuples():
        np.testing.assert_allclose([leg.e_x, leg.e_y, leg.e_theta], rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["e"], atol=1.5e-3)


SYN_BODY = (0.04, -0.015, 2.7)


@pytest.fixture(scope="module")
def body_bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("body")
    cal = S.record(S.calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3, body=SYN_BODY, seed=1)
    straight = S.record(S.straight_run(0.1, 2.0), jitter_m=5e-4, jitter_rad=2e-3, body=SYN_BODY, seed=2)
    return {"cal": (cal, _bag(cal, d / "cal.bag")), "straight": (straight, _bag(straight, d / "straight.bag"))}


def test_body_in_base_auto_per_bag_within_its_precision(body_bags):
    setup = setup_from_dict(_setup(clock_offset=0.0, clock_rate=1.0), "b.yaml")
    rec, bag = body_bags["cal"]
    ref = reference_track(bag, setup)
    b = ref.body_fit
    assert ref.undetermined == () and ref.body == pytest.approx((b.x, b.y, b.yaw))
    assert abs(b.x - SYN_BODY[0]) < 4 * b.sd_x and abs(b.y - SYN_BODY[1]) < 4 * b.sd_y
    assert abs(np.angle(np.exp(1j * (b.yaw - SYN_BODY[2])))) < 4 * b.sd_yaw
    assert max(b.sd_x, b.sd_y) < 1e-3 and b.sd_yaw < 1e-3
    assert any("body_in_base auto: x +40.0 ± 0.0 mm, y -15.0 ± 0.0 mm, yaw +154.69" in n for n in ref.notes)  # 2.7 rad
    legs = extract_legs(bag, setup=setup)
    for leg in legs.itertuples():
        _close([leg.e_x, leg.e_y, leg.e_theta], rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["e"], [3e-3, 3e-3, 1.2e-2])


def test_a_straight_run_fixes_the_yaw_not_the_offsets(body_bags):
    setup = setup_from_dict(_setup(clock_offset=0.0, clock_rate=1.0), "b.yaml")
    rec, bag = body_bags["straight"]
    ref = reference_track(bag, setup)
    b = ref.body_fit
    assert ref.undetermined == ("x", "y") and ref.body[:2] == (0.0, 0.0)
    assert abs(np.angle(np.exp(1j * (b.yaw - SYN_BODY[2])))) < 4 * b.sd_yaw
    note = next(n for n in ref.notes if "body_in_base auto" in n)
    assert "x undetermined by this bag's motion (no turning): 0 used" in note and "2 sin(|Δθ|/2)" in note
    # its legs are straight: the offsets do not enter their errors, which match the truth
    legs = extract_legs(bag, setup=setup)
    assert len(legs) >= 7 and not legs.attrs["skipped"]  # 4 m driven: 7 or 8 legs of 0.5 m after the first sample
    for leg in legs.itertuples():
        _close([leg.e_x, leg.e_y, leg.e_theta], rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["e"], [3e-3, 3e-3, 1.2e-2])


def test_with_undetermined_offsets_a_turning_leg_is_skipped(tmp_path):
    # driving straight with one short, gentle turn (rms yaw rate 0.03 rad/s): too little turning to
    # locate the body (x, y), and the leg with the turn would depend on them: it is skipped and
    # listed; with body_in_base given it is used
    drive = S.Drive(((0.0, 0.0, 2.0), (0.2, 0.0, 15.0), (0.2, 0.15, 1.0), (0.2, 0.0, 15.0), (0.0, 0.0, 2.0)))
    rec = S.record(drive, jitter_m=3e-4, jitter_rad=1e-3, body=SYN_BODY)
    bag = _bag(rec, tmp_path / "t.bag")
    legs = extract_legs(bag, setup=setup_from_dict(_setup(clock_offset=0.0, clock_rate=1.0), "t.yaml"))
    turned = [s for s in legs.attrs["skipped"] if "undetermined" in s["reason"]]
    assert len(turned) == 1 and "give body_in_base in the setup" in turned[0]["reason"]
    assert abs(rec.leg_truth(turned[0]["t_start_ns"], turned[0]["t_end_ns"])["turn"]) > 0.05
    given = extract_legs(bag, setup=setup_from_dict(_setup(body_in_base=list(SYN_BODY), clock_offset=0.0, clock_rate=1.0), "t.yaml"))
    assert not given.attrs["skipped"]
    assert max(abs(rec.leg_truth(r.t_start_ns, r.t_end_ns)["turn"]) for r in given.itertuples()) > 0.05


def test_a_single_circle_cannot_fix_the_body(tmp_path):
    rec = S.record(S.Drive(((0.0, 0.0, 3.0), (0.1, 0.25, 40.0), (0.0, 0.0, 3.0))), jitter_m=5e-4, jitter_rad=2e-3, body=SYN_BODY)
    with pytest.raises(JouError, match=r"body_in_base auto: this bag's motion fixes the body's yaw only to .* give body_in_base"):
        extract_legs(_bag(rec, tmp_path / "o.bag"), setup=setup_from_dict(_setup(clock_offset=0.0, clock_rate=1.0), "o.yaml"))


# --- end to end: a folder of bags from several sessions, auto everywhere, jou extract then jou stats ---

SESSIONS = {  # bag -> (drive, reference epoch, rate, body): other clock offsets, rates and body yaws
    "s0_cal.bag": (S.calibration_run(0.1, 0.4), S.T0 - 4_200_000_000, 1.0, (0.04, -0.01, 0.3)),
    "s1_cal.bag": (S.calibration_run(0.2, 0.6), 0, 1.024, (-0.03, 0.02, -3.2)),  # mocap stamps from 0, 2.4 % rate
    "s1_straight.bag": (S.straight_run(0.1, 2.0), 0, 1.024, (-0.03, 0.02, -3.2)),
    "s2_cal.bag": (S.calibration_run(0.1, 0.4), S.T0 + 7_700_000_000, 0.99, (0.0, 0.03, 1.6)),  # 7.7 s ahead
}


@pytest.fixture(scope="module")
def session_folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("sessions")
    recs = {}
    for i, (name, (drive, epoch, rate, body)) in enumerate(SESSIONS.items()):
        T = drive.duration
        recs[name] = S.record(drive, jitter_m=5e-4, jitter_rad=2e-3, rate=rate, ref_epoch_ns=epoch, body=body,
                              mocap_span=(0.0, T), odom_span=(1.5, T), seed=30 + i)  # fmt: skip
        recs[name].write(d / "bags" / name) if (d / "bags").mkdir(exist_ok=True) is None else None
    doc = _setup(clock_search=10.0)
    doc["groups"] = {"by": "measured", "vx_edges": [-0.3, -0.05, 0.05, 0.15, 0.3], "vtheta_edges": [-1.0, -0.1, 0.1, 1.0]}
    (d / "setup.yaml").write_text(yaml.safe_dump(doc))
    return d, recs


def test_a_folder_of_sessions_with_auto_everywhere(session_folder, capsys):
    d, recs = session_folder
    assert cli.main(["extract", str(d / "bags"), "--setup", str(d / "setup.yaml"), "--out", str(d / "LEGS.csv"), "--jobs", "1"]) == 0
    err = capsys.readouterr().err
    assert "jou extract: s1_cal.bag: /mocap/robot/pose: clock offset +1700000000" in err and "from the motion onset" in err
    assert "rate 1.02" in err and "ppm, fitted on" in err and "body_in_base auto" in err
    assert "s1_straight.bag: /mocap/robot/pose: body_in_base auto: x undetermined" in err
    legs = read_legs(d / "LEGS.csv")
    assert set(legs["bag"]) == set(SESSIONS) and set(legs["trajectory"]) == {"newcomer"}
    dev = []
    for leg in legs.itertuples():
        truth = recs[leg.bag].leg_truth(leg.t_start_ns, leg.t_end_ns)
        dev.append(np.array([leg.e_x, leg.e_y, leg.e_theta]) - truth["e"])
    dev = np.array(dev)
    assert np.max(np.abs(dev[:, :2])) < 3e-3 and np.max(np.abs(dev[:, 2])) < 1.2e-2
    assert np.sqrt(np.mean(dev[:, 2] ** 2)) < 4e-3  # the jitter's 2 mrad at both ends: ≈ 2.8 mrad
    # jou stats pools the bins over every bag (one trajectory): groups hold legs of several sessions
    assert cli.main(["stats", str(d / "LEGS.csv"), "--out", str(d / "STATS.csv")]) == 0
    stats = pd.read_csv(d / "STATS.csv")
    assert (stats["trajectory"] == "newcomer").all() and (stats["d0"] == 0.5).all()
    straight = stats[(stats["vx"] == 0.1) & (stats["vtheta"] == 0)].iloc[0]
    sel = legs[(legs["vx"] == 0.1) & (legs["vtheta"] == 0)]
    assert sel["bag"].nunique() >= 3 and straight["n"] == len(sel)
    # the straight legs' mean e_x is the odometry's 1 % distance error over 0.5 m, within 3 standard errors
    truth_ex = np.mean([recs[r.bag].leg_truth(r.t_start_ns, r.t_end_ns)["e"][0] for r in sel.itertuples()])
    assert abs(straight["e_x"] - truth_ex) < 3 * np.sqrt(straight["c_xx"] / straight["n"]) + 2e-4
    assert truth_ex == pytest.approx(0.005, rel=0.1)


def test_a_folder_without_bags_is_an_error(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(JouError, match="a folder with no bag in it"):
        extract_legs(tmp_path, setup=setup_from_dict(_setup(), "e.yaml"))


def test_a_stated_clock_rate_is_applied(tmp_path):
    # clock_offset and clock_rate given (SPEC §5): t_odo = t_ref + offset + (1/rate − 1)(t_ref − t_first)
    rec = S.record(S.straight_run(0.2, 2.0), jitter_m=2e-4, rate=1.024, ref_epoch_ns=S.T0 - 3_000_000_000)
    bag = _bag(rec, tmp_path / "r.bag")
    setup = setup_from_dict(_setup(body_in_base=[0, 0, 0], clock_offset=rec.offset_at_anchor_ns * 1e-9, clock_rate=1.024), "r.yaml")
    ref = reference_track(bag, setup)
    np.testing.assert_allclose(ref.t_ns, rec.to_odometry_clock(rec.mocap["stamp_ns"].to_numpy()), atol=2)
    legs = extract_legs(bag, setup=setup)
    assert len(legs) >= 7
    for leg in legs.itertuples():
        _close([leg.e_x, leg.e_y, leg.e_theta], rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["e"], [1.5e-3, 1.5e-3, 1e-2])
