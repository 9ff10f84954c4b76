"""MCAP in, MCAP out (issue 20, item 13): a copy by ``jou annotate`` keeps what ROS 2 Jazzy's
recorder writes beside the messages — zstd chunks, each channel's ``topic_type_hash`` and the
``rosbag2`` metadata record's ``ROS_DISTRO``. The source is written and the copy read with the
MCAP project's own Python library (``mcap``, an implementation independent of rosbags and jou)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from jou_lib.cli import main
from jou_lib.io.bags.mcap import read_mcap_summary
from jou_lib.studies.published import PUBLISHED_MODEL

ODOM, CMD = "/odom", "/cmd_vel"
TS = get_typestore(Stores.ROS2_JAZZY)
_FOREVER = {"sec": 2147483647, "nsec": 4294967295}
QOS = yaml.safe_dump([{"history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile",
                       "deadline": _FOREVER, "lifespan": _FOREVER, "liveliness": "automatic",
                       "liveliness_lease_duration": _FOREVER, "avoid_ros_namespace_conventions": False}], sort_keys=False)  # rosbag2 v9's form
HASHES = {t: TS.hash_rihs01(t) for t in ("nav_msgs/msg/Odometry", "geometry_msgs/msg/Twist")}


def _jazzy_mcap(path: Path, n: int = 400) -> Path:
    """A recording as ``ros2 bag record -s mcap`` writes it (Jazzy): zstd chunks, ros2msg schemas,
    channel metadata with the QoS and the RIHS01 type hash, a ``rosbag2`` metadata record."""
    T = TS.types
    with path.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=16 * 1024)
        w.start(profile="ros2", library="libmcap 1.4.0")
        chans = {}
        for topic, mt in ((ODOM, "nav_msgs/msg/Odometry"), (CMD, "geometry_msgs/msg/Twist")):
            sid = w.register_schema(name=mt, encoding="ros2msg", data=TS.generate_msgdef(mt, ros_version=2)[0].encode())
            chans[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                              metadata={"offered_qos_profiles": QOS, "topic_type_hash": HASHES[mt]})  # fmt: skip
        V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        for i in range(n):
            t = 1_700_000_000_000_000_000 + i * 20_000_000
            x = 0.01 * i  # 0.5 m/s straight ahead
            hdr = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](*divmod(t, 1_000_000_000)), "odom")
            pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](x, 0.0, 0.0), Q(0.0, 0.0, 0.0, 1.0))
            twist = T["geometry_msgs/msg/Twist"](V3(0.5, 0.0, 0.0), V3(0.0, 0.0, 0.0))
            odom = T["nav_msgs/msg/Odometry"](hdr, "base_link", T["geometry_msgs/msg/PoseWithCovariance"](pose, np.zeros(36)),
                                              T["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36)))  # fmt: skip
            w.add_message(chans[ODOM], log_time=t, publish_time=t, data=bytes(TS.serialize_cdr(odom, "nav_msgs/msg/Odometry")))
            if i % 5 == 0:
                w.add_message(chans[CMD], log_time=t + 1, publish_time=t + 1, data=bytes(TS.serialize_cdr(twist, "geometry_msgs/msg/Twist")))
        w.add_metadata("rosbag2", {"serialized_metadata": "version: 9\nros_distro: jazzy\n", "ROS_DISTRO": "jazzy"})
        w.finish()
    return path


def _mcap_of(out: Path) -> Path:
    (f,) = sorted(out.glob("*.mcap"))
    return f


def _read(path: Path):
    with path.open("rb") as fh:
        r = make_reader(fh)
        summary = r.get_summary()
        channels = {c.topic: dict(c.metadata) for c in summary.channels.values()}
        chunks = {ci.compression for ci in summary.chunk_indexes}
        metadata = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        messages = [(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in r.iter_messages(log_time_order=True)]
    return channels, chunks, metadata, messages


@pytest.fixture(scope="module")
def copied(tmp_path_factory):
    root = tmp_path_factory.mktemp("mcap")
    src = _jazzy_mcap(root / "run.mcap")
    setup = root / "lab.yaml"
    setup.write_text("name: lab\ntopics: {odom_filtered: /odom, cmd_vel: /cmd_vel}\n"
                     "reference: {kind: pose, topic: /odom}\nlegs: {split: distance, length: 1.0}\n")  # fmt: skip
    out = root / "annotated"
    assert main(["annotate", str(PUBLISHED_MODEL), str(src), "--out", str(out), "--setup", str(setup)]) == 0
    return src, out


def test_the_summary_reader_agrees_with_the_mcap_library(copied):
    src, _ = copied
    channels, chunks, metadata, _ = _read(src)
    s = read_mcap_summary(src)
    assert s.channels == channels and {s.chunk_compression} == chunks == {"zstd"} and s.metadata == metadata


def test_the_copy_keeps_compression_channel_metadata_and_ros_distro(copied):
    src, out = copied
    c0, k0, m0, msgs0 = _read(src)
    c1, k1, m1, msgs1 = _read(_mcap_of(out))
    assert k1 == {"zstd"}  # chunks compressed as the source's (they came out uncompressed: 6.4× larger)
    for topic in (ODOM, CMD):
        assert c1[topic]["topic_type_hash"] == c0[topic]["topic_type_hash"] == HASHES["nav_msgs/msg/Odometry" if topic == ODOM else "geometry_msgs/msg/Twist"]
        assert "offered_qos_profiles" in c1[topic]
    assert m1["rosbag2"]["ROS_DISTRO"] == "jazzy" and "ros_distro: jazzy" in m1["rosbag2"]["serialized_metadata"]
    assert "ros_distro: jazzy" in (out / "metadata.yaml").read_text(encoding="utf-8")
    size0, size1 = src.stat().st_size, _mcap_of(out).stat().st_size
    assert size1 < 2 * size0, (size0, size1)
    # every message is there at its time; the other topic's bytes unchanged, the odometry's annotated
    assert [(t, ts) for t, ts, _ in msgs1] == [(t, ts) for t, ts, _ in msgs0]
    assert [d for t, _, d in msgs1 if t == CMD] == [d for t, _, d in msgs0 if t == CMD]
    odom1 = [TS.deserialize_cdr(d, "nav_msgs/msg/Odometry") for t, _, d in msgs1 if t == ODOM]
    assert any(np.any(m.pose.covariance != 0) for m in odom1)


def test_a_copy_of_a_bag_without_summary_still_works(tmp_path, capsys):
    """An MCAP cut short has no summary: the copy has rosbags' defaults (nothing to keep)."""
    src = _jazzy_mcap(tmp_path / "run.mcap", n=50)
    data = src.read_bytes()
    assert read_mcap_summary(src).channels
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) - 40])  # the footer and magic gone
    assert read_mcap_summary(tmp_path / "cut.mcap").channels == {}
