"""``jou annotate`` (jou_lib.pipeline.annotate): the odometry under test carries the model's covariances in its
standard fields, every other message byte for byte — ROS1, ROS2 sqlite3 and ROS2 MCAP — read back
with rosbags and evo; the covariance conventions, the §7 IMU gate and the fitted-range gate; the
command line and its one-line errors."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from jou_lib.pipeline.annotate import REASONS, AnnotationOptions, annotate_bag, annotation_covariances, set_points
from jou_lib.io.bags import read_topics
from jou_lib.io.bags.rewrite import bag_storage, convert_to_ros2, read_covariances
from jou_lib.cli import main
from jou_lib.io.formats import read_stats, write_model
from jou_lib.core.geometry import yaw_from_quaternion
from jou_lib.models.quadratic import fit_model
from jou_lib.studies.published import PUBLISHED_STATISTICS
from jou_lib.models.ros_covariance import UNUSED_VARIANCE, ros_to_planar
from jou_lib.io.setup import DEFAULT_SETUP, setup_from_dict
from jou_lib.simulate import simulate_uncertainty
from jou_lib.core.statistics import vec_to_cov

ODOM = "/odometry/filtered"


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One loop of each trajectory (the thesis's statistics as truth: vθ = −0.2 starts with the IMU not
    initialised), the refit model, and ROS2 copies (sqlite3, MCAP) of the vθ = 0.2 bag."""
    d = tmp_path_factory.mktemp("annotate")
    model = fit_model(read_stats(PUBLISHED_STATISTICS))
    write_model(model, d / "model.yaml")
    res = simulate_uncertainty(d / "sim", seed=4, loops=1)
    bags = {b.name: b for b in res.bags}
    src = bags["vtheta_+0.2_1.bag"]
    copies = {"ros1": src, "sqlite3": convert_to_ros2(src, d / "r2_sqlite3", "sqlite3"),
              "mcap": convert_to_ros2(src, d / "r2_mcap", "mcap")}  # fmt: skip
    return d, model, bags, copies


def _raw(path):
    with AnyReader([Path(path)]) as r:
        return [(c.topic, c.msgtype, c.msgdef.data, c.digest, c.ext, t, bytes(raw)) for c, t, raw in r.messages()], r.typestore, r.is2


def _psd(C):
    w = np.linalg.eigvalsh(C)
    return bool((w[..., 0] >= -1e-12 * np.abs(w).max()).all())


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_annotated_copy_reads_back_with_rosbags_and_evo(sim, storage, tmp_path):
    from evo.tools import file_interface
    from rosbags.rosbag1 import Reader as Reader1
    from rosbags.rosbag2 import Reader as Reader2

    _, model, _, copies = sim
    src = copies[storage]
    out = tmp_path / ("out.bag" if storage == "ros1" else "out")
    res = annotate_bag(model, src, out)
    ann = res.annotation
    n = len(ann.valid)
    assert bag_storage(out) == storage == res.storage and res.n_edited == n == ann.counts["annotated"]
    assert set(ann.counts) == set(REASONS) and ann.imu_ok is True and ann.period_s == pytest.approx(0.02)

    # every message: same topic, connection and receive time in the same order; the others byte for byte
    a, ts, is2 = _raw(src)
    b, _, _ = _raw(out)
    assert [m[:6] for m in a] == [m[:6] for m in b]
    des = ts.deserialize_cdr if is2 else ts.deserialize_ros1
    ser = (lambda m: ts.serialize_cdr(m, "nav_msgs/msg/Odometry")) if is2 else (lambda m: ts.serialize_ros1(m, "nav_msgs/msg/Odometry"))
    k = 0
    for ma, mb in zip(a, b, strict=True):
        if ma[0] != ODOM:
            assert ma[6] == mb[6]
            continue
        new, old = des(mb[6], "nav_msgs/msg/Odometry"), des(ma[6], "nav_msgs/msg/Odometry")
        assert not old.pose.covariance.any()  # the simulator writes zeros
        np.testing.assert_array_equal(new.pose.covariance, ann.pose[k].reshape(36))
        np.testing.assert_array_equal(new.twist.covariance, ann.twist[k].reshape(36))
        new.pose.covariance, new.twist.covariance = old.pose.covariance, old.twist.covariance
        assert bytes(ser(new)) == ma[6]  # nothing but the covariance fields changed
        k += 1
    assert k == n

    # the written matrices: 6 × 6 row-major, symmetric PSD, unused axes at the small variance
    cov = read_covariances(out, ODOM)
    for field in ("pose", "twist"):
        C = cov[field].reshape(-1, 6, 6)
        assert np.array_equal(C, np.swapaxes(C, 1, 2)) and _psd(C)
        assert np.array_equal(C[:, [2, 3, 4], [2, 3, 4]], np.full((n, 3), UNUSED_VARIANCE))
        mask = np.ones((6, 6), bool)
        mask[np.ix_([0, 1, 5], [0, 1, 5])] = False
        mask[[2, 3, 4], [2, 3, 4]] = False
        assert not C[:, mask].any()

    # evo reads the trajectory back unchanged
    reader = Reader1(out) if storage == "ros1" else Reader2(out)
    ref_reader = Reader1(src) if storage == "ros1" else Reader2(src)
    with reader, ref_reader:
        tr, tr0 = file_interface.read_bag_trajectory(reader, ODOM), file_interface.read_bag_trajectory(ref_reader, ODOM)
    assert tr.num_poses == n
    np.testing.assert_array_equal(tr.positions_xyz, tr0.positions_xyz)
    np.testing.assert_array_equal(tr.timestamps, tr0.timestamps)


def test_pose_covariance_is_the_linear_sum_rotated_into_the_header_frame(sim):
    """Oracle, linear scaling, no reset: Σ_k = Σ_i Σ_model(set point i)/d0 · Δd_i (4.68, 7.3) in the robot frame,
    then J(θ_k) Σ J(θ_k)ᵀ; with resets every 0.15 m, the sum restarts after each update."""
    _, model, bags, _ = sim
    tables = read_topics(bags["vtheta_+0.1_1.bag"], [ODOM, "/jackal_velocity_controller/odom", "/cmd_vel"])
    filt, raw, cmd = tables[ODOM], tables["/jackal_velocity_controller/odom"], tables["/cmd_vel"]
    ann = annotation_covariances(model, filt, raw, cmd, options=AnnotationOptions(update_distance=np.inf))
    vx_m, vt_m = set_points(filt["time_ns"].to_numpy(), filt["vx"].to_numpy(), filt["wz"].to_numpy(), cmd)
    xy = filt[["x", "y"]].to_numpy()
    dd = np.concatenate([[0.0], np.hypot(*np.diff(xy, axis=0).T)])
    per_m = np.array([vec_to_cov(model.side(v).evaluate(w)[3:]) / model.d0 for v, w in zip(vx_m, vt_m)])
    S = _floored(np.cumsum(per_m * dd[:, None, None], axis=0), model, vx_m, vt_m)
    yaw = yaw_from_quaternion(*(filt[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
    c, s = np.cos(yaw), np.sin(yaw)
    J = np.zeros((len(yaw), 3, 3))
    J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1], J[:, 2, 2] = c, -s, s, c, 1
    np.testing.assert_allclose(ros_to_planar(ann.pose), J @ S @ np.swapaxes(J, 1, 2), rtol=1e-9, atol=1e-15)
    assert ann.n_updates == 0 and ann.n_projected == 0

    reset = annotation_covariances(model, filt, raw, cmd, options=AnnotationOptions(update_distance=0.15))
    upd = np.flatnonzero(reset.update)
    assert reset.n_updates == len(upd) > 20
    seg = np.cumsum(dd)
    # between updates the covariance is the sum over the segment since the last update
    for i in upd[3:6]:
        j = upd[upd < i].max()
        expect = (per_m[j + 1 : i + 1] * dd[j + 1 : i + 1, None, None]).sum(axis=0)
        np.testing.assert_allclose(reset.pose_robot[i], _floored(expect[None], model, vx_m[i : i + 1], vt_m[i : i + 1])[0], rtol=1e-9, atol=1e-15)
        assert seg[i] - seg[j] >= 0.15
    # right after an update the sum restarts from 0: the floor, one message period at 0.5 m/s, holds there
    k = upd[3] + 1
    floor = np.diag(_per_metre(model, vx_m[k], vt_m[k])) * 0.5 * 0.02
    assert np.all(np.diag(reset.pose_robot[k]) >= floor * (1 - 1e-12)) and np.all(floor > 1e-9)
    # include_mean adds ē ēᵀ, ē the model's accumulated mean error (7.2) since the update
    wm = annotation_covariances(model, filt, raw, cmd, options=AnnotationOptions(update_distance=np.inf, include_mean=True))
    e = np.cumsum(np.array([model.side(v).evaluate(w)[:3] / model.d0 for v, w in zip(vx_m, vt_m)]) * dd[:, None], axis=0)
    np.testing.assert_allclose(wm.mean_error, e, rtol=1e-7, atol=1e-12)
    late = seg > 0.05  # beyond the floor (which applies to each sum on its own)
    np.testing.assert_allclose((wm.pose_robot - ann.pose_robot)[late], np.einsum("ni,nj->nij", e, e)[late], rtol=1e-6, atol=1e-15)


def _per_metre(model, vx, vt):
    from jou_lib.models.accumulator import per_metre_noise

    return per_metre_noise(model, vx, vt)


def _floored(S, model, vx_m, vt_m, v_ref=0.5, dt=0.02):
    """The pose covariance's floor (docs/commands.md, issue 20 item 12), spelt out: each planar variance at least
    the compounded per-metre noise over one message period at the model's speed, Q · v_ref · Δt, by a
    diagonal added to the sum (so its correlations stay)."""
    out = np.array(S, dtype=float)
    for i in range(len(out)):
        f = np.diag(_per_metre(model, vx_m[i], vt_m[i])) * v_ref * dt
        for a in range(3):
            out[i, a, a] = max(out[i, a, a], f[a])
    return out


def test_twist_covariance_is_per_metre_noise_times_speed_over_period(sim):
    _, model, bags, _ = sim
    from jou_lib.models.accumulator import per_metre_noise

    tables = read_topics(bags["vtheta_+0.2_1.bag"], [ODOM, "/jackal_velocity_controller/odom", "/cmd_vel"])
    filt, raw, cmd = tables[ODOM], tables["/jackal_velocity_controller/odom"], tables["/cmd_vel"]
    ann = annotation_covariances(model, filt, raw, cmd)
    vx_m, vt_m = set_points(filt["time_ns"].to_numpy(), filt["vx"].to_numpy(), filt["wz"].to_numpy(), cmd)
    speed = np.hypot(filt["vx"].to_numpy(), filt["vy"].to_numpy())
    moving = np.flatnonzero(speed > 0.4)
    for i in moving[::97]:
        np.testing.assert_allclose(ros_to_planar(ann.twist[i]), per_metre_noise(model, vx_m[i], vt_m[i]) * speed[i] / 0.02, rtol=1e-12)
    # the stops carry the floor: the model's twist covariance at 1 mm/s (docs/commands.md, issue 20 item 12), not an exact 0
    still = np.flatnonzero(speed < 1e-6)
    assert len(still)
    for i in still[::53]:
        np.testing.assert_allclose(ros_to_planar(ann.twist[i]), per_metre_noise(model, vx_m[i], vt_m[i]) * 1e-3 / 0.02, rtol=1e-12)
    assert np.diagonal(ros_to_planar(ann.twist[still]), axis1=1, axis2=2).min() > 1e-9


def test_no_annotated_variance_is_an_exact_zero(sim, tmp_path):
    """Issue 20 item 12: at standstill the twist and right after an update the pose had variance exactly 0
    in x, y, yaw, which robot_localization raises to 1e-9 and then takes for an exact measurement. Every
    annotated message now has planar variances above that: the floors of docs/commands.md (the twist at
    1 mm/s, the pose over one message period at the model's speed), here with an update every 0.15 m."""
    _, model, bags, _ = sim
    out = tmp_path / "out.bag"
    res = annotate_bag(model, bags["vtheta_+0.1_1.bag"], out)
    cov = read_covariances(out, ODOM)
    edited = res.annotation.valid
    assert edited.sum() > 100 and res.annotation.n_updates > 20
    speed = np.hypot(*read_topics(bags["vtheta_+0.1_1.bag"], [ODOM])[ODOM][["vx", "vy"]].to_numpy().T)
    assert (speed[edited] < 1e-6).sum() > 50  # the standstills between the legs are among them
    for field in ("pose", "twist"):
        d = cov[field].reshape(-1, 6, 6)[edited][:, [0, 1, 5], [0, 1, 5]]
        assert d.min() > 1e-9, (field, d.min())


def test_imu_gate_keeps_the_original_messages(sim, tmp_path):
    _, model, bags, _ = sim
    src = bags["vtheta_-0.2_1.bag"]  # the thesis: the first loops of vθ = −0.2 had no initialised IMU
    res = annotate_bag(model, src, tmp_path / "out.bag")
    n = len(res.annotation.valid)
    assert res.annotation.imu_ok is False and res.n_edited == 0
    assert res.annotation.counts == {"annotated": 0, "imu_not_initialised": n, "imu_undecided": 0, "missing_side": 0, "outside_range": 0}
    assert [m[6] for m in _raw(src)[0]] == [m[6] for m in _raw(tmp_path / "out.bag")[0]]


def test_undecided_imu_keeps_everything(sim):
    _, model, bags, _ = sim
    tables = read_topics(bags["vtheta_+0.1_1.bag"], [ODOM, "/jackal_velocity_controller/odom", "/cmd_vel"])
    filt, raw = tables[ODOM].head(30), tables["/jackal_velocity_controller/odom"].head(30)  # standing still: < 5 cm
    ann = annotation_covariances(model, filt, raw, tables["/cmd_vel"])
    assert ann.imu_ok is None and not ann.valid.any() and ann.counts["imu_undecided"] == 30


def test_messages_outside_the_fitted_range_keep_their_covariance(sim, tmp_path):
    _, model, bags, _ = sim
    narrow = dataclasses.replace(model, forward=dataclasses.replace(model.forward, vtheta=(0.0, 0.1)))
    src = bags["vtheta_+0.2_1.bag"]
    res = annotate_bag(narrow, src, tmp_path / "out.bag")
    tables = read_topics(src, [ODOM, "/cmd_vel"])
    filt = tables[ODOM]
    vx_m, vt_m = set_points(filt["time_ns"].to_numpy(), filt["vx"].to_numpy(), filt["wz"].to_numpy(), tables["/cmd_vel"])
    outside = (vx_m >= 0) & (vt_m > 0.1 + 1e-9)
    assert outside.sum() > 100 and res.annotation.counts["outside_range"] == int(outside.sum())
    assert res.n_edited == len(filt) - int(outside.sum())
    cov = read_covariances(tmp_path / "out.bag", ODOM)
    assert not cov["pose"][outside].any() and not cov["twist"][outside].any()  # the simulator's zeros kept
    assert cov["pose"][~outside, 35].max() > 0


def test_a_setup_without_raw_odometry_or_commands(sim, tmp_path):
    _, model, bags, _ = sim
    setup = setup_from_dict({"name": "odom-only", "topics": {"odom_filtered": ODOM},
                             "reference": {"kind": "pose", "topic": "/vive/pose"}, "legs": {"split": "distance", "length": 3.0},
                             "groups": {"by": "measured",
                             "vx_edges": [-1, 0, 1], "vtheta_edges": [-1, 0, 1]}}, source="odom_only.yaml")  # fmt: skip
    res = annotate_bag(model, bags["vtheta_-0.2_1.bag"], tmp_path / "out.bag", setup)
    assert res.annotation.imu_rule is False and res.annotation.velocity_source == "odometry"
    assert any("IMU rule" in note for note in res.notes) and res.n_edited > 0  # no rule: annotated


def test_cli_annotate_and_its_errors(sim, capsys, tmp_path):
    d, _, bags, copies = sim
    model = d / "model.yaml"
    out = tmp_path / "cli"
    assert main(["annotate", str(model), str(copies["mcap"]), "--out", str(out), "--update-distance", "inf", "--scaling", "compounded"]) == 0
    text = capsys.readouterr().out
    assert "growing from the start" in text and "mcap" in text and (out / "metadata.yaml").is_file()
    bad_setup = tmp_path / "bad.yaml"
    bad_setup.write_text(DEFAULT_SETUP.read_text().replace("odom_filtered: /odometry/filtered", "odom_filtered: /odom/nope"))
    bag = str(bags["vtheta_+0.1_1.bag"])
    for args, expect in (
        ([str(d / "nope.yaml"), bag, "--out", "x.bag"], "nope.yaml: no such file"),
        ([str(model), str(d / "nope.bag"), "--out", "x.bag"], "nope.bag: no such file"),
        ([str(model), bag, "--out", "x"], "name it *.bag"),
        ([str(model), str(copies["sqlite3"]), "--out", "x.bag"], "folder name without .bag"),
        ([str(model), bag, "--out", "x.bag", "--update-distance", "0"], "update distance"),
        ([str(model), bag, "--out", "x.bag", "--setup", str(bad_setup)], "/odom/nope: topic missing from the bag"),
        ([str(model), bag, "--out", bag], "is also an input"),
    ):
        args = [a if a not in ("x.bag", "x") else str(tmp_path / a) for a in args]
        assert main(["annotate", *args]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("jou: error: ") and re.search(re.escape(expect), err), err
        assert not (tmp_path / "x.bag").exists() and not (tmp_path / "x").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "cli"]  # no temporary files left


@pytest.mark.slow
def test_cli_on_the_default_data(tmp_path, capsys):
    """The default data (``make data``) and a ROS2 MCAP copy of it: every message annotated, read back."""
    bag = Path(__file__).resolve().parents[1] / "data" / "sim" / "uncertainty" / "vtheta_+0.2_1.bag"
    if not bag.exists():
        pytest.skip("make data first")
    model = tmp_path / "model.yaml"
    write_model(fit_model(read_stats(PUBLISHED_STATISTICS)), model)
    r2 = convert_to_ros2(bag, tmp_path / "r2", "mcap")
    for src, out in ((bag, tmp_path / "a.bag"), (r2, tmp_path / "a2")):
        assert main(["annotate", str(model), str(src), "--out", str(out)]) == 0
        n = len(read_topics(src, [ODOM])[ODOM])
        assert f"{n} of {n} {ODOM} messages annotated" in capsys.readouterr().out
        cov = read_covariances(out, ODOM)
        assert len(cov["pose"]) == n and cov["pose"][:, 35].max() > 0 and _psd(cov["twist"].reshape(-1, 6, 6))
