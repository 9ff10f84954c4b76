"""jou_lib.io.bags.rewrite: a bag copied with some messages edited — every other message byte for byte
with its connection (ROS1 incl. callerid, latching and lz4 chunks; ROS2 sqlite3 and MCAP incl. QoS
profiles, custom data and zstd compression), nothing left behind on failure. Tiny bags written with
rosbags' own writers into tmp_path, read back with rosbags."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore

from jou_lib.io.bags.rewrite import _ros1_compression, bag_storage, read_covariances, rewrite_bag
from jou_lib.errors import JouError

ODOM, IMU, CMD = "/odom", "/imu", "/cmd_vel"


def _messages(ts, n=30, seed=0):
    """(topic, msgtype, time ns, message) in time order: odometry, IMU and Twist with random values."""
    rng = np.random.default_rng(seed)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    out = []
    for i in range(n):
        t = 1_600_000_000_000_000_000 + i * 20_000_000
        sec, ns = divmod(t - 3_000_000, 1_000_000_000)
        hdr = Header(seq=i, stamp=Time(sec, ns), frame_id="odom") if "seq" in ts.fielddefs["std_msgs/msg/Header"][1][0] else Header(stamp=Time(sec, ns), frame_id="odom")
        pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](*rng.normal(size=3)), Q(0.0, 0.0, 0.0, 1.0))
        twist = T["geometry_msgs/msg/Twist"](V3(*rng.normal(size=3)), V3(*rng.normal(size=3)))
        odom = T["nav_msgs/msg/Odometry"](hdr, "base_link", T["geometry_msgs/msg/PoseWithCovariance"](pose, rng.normal(size=36)),
                                          T["geometry_msgs/msg/TwistWithCovariance"](twist, rng.normal(size=36)))  # fmt: skip
        out.append((ODOM, "nav_msgs/msg/Odometry", t, odom))
        imu = T["sensor_msgs/msg/Imu"](hdr, Q(0.0, 0.0, 0.0, 1.0), rng.normal(size=9), V3(*rng.normal(size=3)), rng.normal(size=9),
                                       V3(*rng.normal(size=3)), rng.normal(size=9))  # fmt: skip
        out.append((IMU, "sensor_msgs/msg/Imu", t + 5_000_000, imu))
        if i % 3 == 0:
            out.append((CMD, "geometry_msgs/msg/Twist", t + 7_000_000, twist))
    return out


def _ros1(path: Path, compression: str | None = None) -> Path:
    ts = get_typestore(Stores.ROS1_NOETIC)
    w = Writer1(path)
    if compression:
        w.set_compression(Writer1.CompressionFormat[compression.upper()])
    with w:
        conns = {ODOM: w.add_connection(ODOM, "nav_msgs/msg/Odometry", typestore=ts, callerid="/ekf", latching=0),
                 IMU: w.add_connection(IMU, "sensor_msgs/msg/Imu", typestore=ts, callerid="/imu_driver"),
                 CMD: w.add_connection(CMD, "geometry_msgs/msg/Twist", typestore=ts, latching=1)}  # fmt: skip
        for topic, mt, t, msg in _messages(ts):
            w.write(conns[topic], t, ts.serialize_ros1(msg, mt))
    return path


QOS = [Qos(QosHistory.KEEP_LAST, 10, QosReliability.BEST_EFFORT, QosDurability.VOLATILE, QosTime(0, 0), QosTime(0, 0),
           QosLiveliness.AUTOMATIC, QosTime(0, 0), False)]  # fmt: skip


def _ros2(path: Path, storage: str, compression: str | None = None) -> Path:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    w = Writer2(path, version=9, storage_plugin=StoragePlugin[storage.upper()])
    if compression:
        w.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    w.set_custom_data("robot", "jackal")
    with w:
        conns = {ODOM: w.add_connection(ODOM, "nav_msgs/msg/Odometry", typestore=ts, offered_qos_profiles=QOS),
                 IMU: w.add_connection(IMU, "sensor_msgs/msg/Imu", typestore=ts),
                 CMD: w.add_connection(CMD, "geometry_msgs/msg/Twist", typestore=ts, offered_qos_profiles=QOS)}  # fmt: skip
        for topic, mt, t, msg in _messages(ts):
            w.write(conns[topic], t, ts.serialize_cdr(msg, mt))
    return path


def _edit_every_other(k, time_ns, msg):
    if k % 2:
        return False
    msg.pose.covariance = np.full(36, float(k))
    return True


def _read(path):
    with AnyReader([Path(path)]) as r:
        conns = {c.id: c for c in r.connections}
        msgs = [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]
        return conns, msgs, r.typestore, r.is2


def _conn_key(c):
    return (c.topic, c.msgtype, c.msgdef.data, c.digest, c.ext)


CASES = [("ros1", None), ("ros1", "lz4"), ("ros1", "bz2"), ("sqlite3", None), ("mcap", None), ("sqlite3", "file"), ("mcap", "message")]


@pytest.mark.parametrize("storage,compression", CASES)
def test_copy_is_byte_for_byte_except_the_edited_messages(tmp_path, storage, compression):
    src = _ros1(tmp_path / "in.bag", compression) if storage == "ros1" else _ros2(tmp_path / "in", storage, compression)
    dst = tmp_path / ("out.bag" if storage == "ros1" else "out")
    rep = rewrite_bag(src, dst, {ODOM: _edit_every_other})
    assert rep.storage == storage == bag_storage(dst) and rep.n_edited == {ODOM: 15} and rep.n_messages == 70
    c_in, m_in, ts, is2 = _read(src)
    c_out, m_out, _, is2_out = _read(dst)
    assert is2 == is2_out == (storage != "ros1")
    assert sorted(map(_conn_key, c_in.values()), key=str) == sorted(map(_conn_key, c_out.values()), key=str)
    assert [(t, tm) for t, tm, _ in m_in] == [(t, tm) for t, tm, _ in m_out]  # topics and receive times, in order
    k = 0
    for (topic, _, a), (_, _, b) in zip(m_in, m_out, strict=True):
        if topic != ODOM:
            assert a == b
            continue
        if k % 2:
            assert a == b
        else:
            assert a != b and len(a) == len(b)
            des = ts.deserialize_cdr if is2 else ts.deserialize_ros1
            new = des(b, "nav_msgs/msg/Odometry")
            assert np.array_equal(new.pose.covariance, np.full(36, float(k)))
            new.pose.covariance = des(a, "nav_msgs/msg/Odometry").pose.covariance  # only the covariance differs
            again = ts.serialize_cdr(new, "nav_msgs/msg/Odometry") if is2 else ts.serialize_ros1(new, "nav_msgs/msg/Odometry")
            assert bytes(again) == a
        k += 1
    if storage == "ros1":
        assert _ros1_compression(dst) == (compression or "none") == rep.compression
    else:
        meta = yaml.safe_load((dst / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["storage_identifier"] == storage and meta["custom_data"] == {"robot": "jackal"}
        assert (meta["compression_mode"] or "none") == (compression or "none")
        assert rep.compression == (f"zstd {compression}" if compression else "none")
    cov = read_covariances(dst, ODOM)
    assert cov["pose"].shape == (30, 36) and np.array_equal(cov["pose"][2], np.full(36, 2.0))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_a_single_storage_file_gives_a_bag_folder(tmp_path, storage):
    folder = _ros2(tmp_path / "in", storage)
    (single,) = [p for p in folder.iterdir() if p.suffix in (".db3", ".mcap")]
    rep = rewrite_bag(single, tmp_path / "out", {ODOM: _edit_every_other})
    assert rep.storage == storage == bag_storage(tmp_path / "out") and rep.n_edited == {ODOM: 15}
    assert [m[:2] for m in _read(single)[1]] == [m[:2] for m in _read(tmp_path / "out")[1]]


def test_replaces_an_existing_output_and_leaves_nothing_on_failure(tmp_path):
    src = _ros2(tmp_path / "in", "mcap")
    dst = tmp_path / "out"
    rewrite_bag(src, dst, {ODOM: _edit_every_other})
    first = sorted(p.name for p in dst.iterdir())
    rewrite_bag(src, dst, {})  # replaced
    assert sorted(p.name for p in dst.iterdir()) == first
    _, m_in, _, _ = _read(src)
    _, m_out, _, _ = _read(dst)
    assert m_in == m_out

    def boom(k, t, msg):
        if k == 10:
            raise JouError("edit", "stop here")
        return False

    with pytest.raises(JouError, match="stop here"):
        rewrite_bag(src, tmp_path / "new", {ODOM: boom})
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "out"]  # no temporary folder left


@pytest.mark.parametrize("make,out,message", [
    (lambda p: _ros1(p / "in.bag"), "out", "name it *.bag"),
    (lambda p: _ros2(p / "in", "sqlite3"), "out.bag", "folder name without .bag"),
    (lambda p: _ros1(p / "in.bag"), "in.bag", "must not be the input"),
    (lambda p: p / "missing.bag", "out.bag", "no such file"),
])  # fmt: skip
def test_bad_names(tmp_path, make, out, message):
    src = make(tmp_path)
    with pytest.raises(JouError, match=re.escape(message)):
        rewrite_bag(src, tmp_path / out, {})


def test_topic_must_exist_and_a_non_bag_folder_is_not_replaced(tmp_path):
    src = _ros1(tmp_path / "in.bag")
    with pytest.raises(JouError, match="/nope: topic not in the bag"):
        rewrite_bag(src, tmp_path / "out.bag", {"/nope": _edit_every_other})
    assert not (tmp_path / "out.bag").exists()
    r2 = _ros2(tmp_path / "in2", "sqlite3")
    keep = tmp_path / "notes"
    keep.mkdir()
    (keep / "a.txt").write_text("x")
    with pytest.raises(JouError, match="not a ROS2 bag folder"):
        rewrite_bag(r2, keep, {})
    assert (keep / "a.txt").read_text() == "x"
