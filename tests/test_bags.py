"""Tests of jou_lib.io.bags: round trips through write_bag, the real bags, ROS2 storage, errors.

The oracle for the real Husky bag is written here with rosbags' own ROS1 ``Reader`` and
``typestore.deserialize_ros1``, independently of jou_lib.io.bags.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.typesys import Stores, get_typestore

from jou_lib.io import bags
from jou_lib.errors import JouError

REAL = Path(__file__).resolve().parents[1] / "data" / "real"
REAL_BAGS = sorted(REAL.glob("*.bag"))
HUSKY = REAL / "husky_robot_localization_test1.bag"
TURTLEBOT = REAL / "turtlebot3_gazebo_fuse.bag"
GROOVY = REAL / "odd_vehicle_robot_localization_test1_groovy.bag"

T0 = 1_600_000_000 * 10**9 + 123_456_789  # beyond 2**53 ns: float64 could not hold it exactly


# ---------------------------------------------------------------------------------------------
# Tiny synthetic tables
# ---------------------------------------------------------------------------------------------


def _table(msgtype: str, n: int, seed: int, period_ns: int, offset_ns: int = 0, **attrs: str) -> pd.DataFrame:
    """A table of random values with record times ``T0 + offset + i·period + jitter``."""
    rng = np.random.default_rng(seed)
    time_ns = T0 + offset_ns + np.arange(n, dtype=np.int64) * period_ns + rng.integers(0, 999, n)
    data: dict[str, object] = {"stamp_ns": time_ns - rng.integers(1, 50_000_000, n), "time_ns": time_ns}
    for c in bags.columns(msgtype, n_poses=3)[2:]:
        data[c] = rng.normal(size=n) * 10
    if msgtype == "sensor_msgs/msg/NavSatFix":
        data["status"] = rng.integers(-1, 3, n).astype(np.int8)
        data["service"] = rng.integers(0, 16, n).astype(np.uint16)
        data["covariance_type"] = rng.integers(0, 4, n).astype(np.uint8)
    if msgtype == "geometry_msgs/msg/Twist":
        data["stamp_ns"] = time_ns  # unstamped: the stamp is the record time
    df = pd.DataFrame(data)
    df.attrs.update(attrs)
    return df


def _all_types() -> dict[str, tuple[str, pd.DataFrame]]:
    pose_array = _table("geometry_msgs/msg/PoseArray", 6, 6, 90_000_000, frame_id="leica")
    # a varying pose count: row 1 has 2 poses, row 4 none (NaN padding of the trailing poses)
    pose_array.loc[1, ["x3", "y3", "z3"]] = np.nan
    pose_array.loc[4, [f"{c}{i}" for i in (1, 2, 3) for c in "xyz"]] = np.nan
    return {
        "/odom": ("nav_msgs/msg/Odometry", _table("nav_msgs/msg/Odometry", 40, 1, 20_000_000, 3,
                                                  frame_id="odom", child_frame_id="base_link")),
        "/imu/data": ("sensor_msgs/msg/Imu",
                      _table("sensor_msgs/msg/Imu", 50, 2, 13_000_000, 5, frame_id="imu_link")),
        "/cmd_vel": ("geometry_msgs/msg/Twist", _table("geometry_msgs/msg/Twist", 15, 3, 50_000_000, 7)),
        "/cmd_vel_stamped": ("geometry_msgs/msg/TwistStamped",
                             _table("geometry_msgs/msg/TwistStamped", 12, 4, 60_000_000, 11, frame_id="base_link")),
        "/vive/pose": ("geometry_msgs/msg/PoseStamped",
                       _table("geometry_msgs/msg/PoseStamped", 30, 5, 20_000_000, 1, frame_id="vive")),
        "/leica/reflectors": ("geometry_msgs/msg/PoseArray", pose_array),
        "/fix": ("sensor_msgs/msg/NavSatFix", _table("sensor_msgs/msg/NavSatFix", 8, 7, 400_000_000, 2, frame_id="gps")),
        "/prism": ("geometry_msgs/msg/PointStamped",
                   _table("geometry_msgs/msg/PointStamped", 9, 8, 50_000_000, 4, frame_id="tracker")),
        "/nmea_sentence": ("nmea_msgs/msg/Sentence", _sentences(7, 9, 100_000_000, 6)),
    }  # fmt: skip


def _sentences(n: int, seed: int, period_ns: int, offset_ns: int) -> pd.DataFrame:
    """nmea_msgs/Sentence rows of different lengths (one empty, one not ASCII, one with two '$')."""
    rng = np.random.default_rng(seed)
    time_ns = T0 + offset_ns + np.arange(n, dtype=np.int64) * period_ns + rng.integers(0, 999, n)
    text = ["$GPGGA,120000.00,4717.11399,N,00833.91590,E,4,12,0.6,500.2,M,48.0,M,1.0,0000*5B", "",
            "$GPRMC,x*00$GPGGA,y*11", "ä°", *(f"${'x' * int(k)}" for k in rng.integers(1, 90, n - 4))]
    df = pd.DataFrame({"stamp_ns": time_ns - rng.integers(1, 50_000_000, n), "time_ns": time_ns, "sentence": text})
    df.attrs["frame_id"] = "gps"
    return df


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, tuple[str, pd.DataFrame]]]:
    tables = _all_types()
    path = tmp_path_factory.mktemp("bags") / "all.bag"
    bags.write_bag(path, tables)
    return path, tables


# ---------------------------------------------------------------------------------------------
# Round trips
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
def test_round_trip_every_type(tmp_path: Path, compression: str | None) -> None:
    tables = _all_types()
    path = tmp_path / "rt.bag"
    bags.write_bag(path, tables, compression=compression)
    assert bags.list_topics(path) == {t: mt for t, (mt, _) in sorted(tables.items())}
    got = bags.read_topics(path, list(tables))
    assert list(got) == list(tables)
    for topic, (msgtype, want) in tables.items():
        df = got[topic]
        assert list(df.columns) == list(want.columns), topic
        assert df["stamp_ns"].dtype == np.int64 and df["time_ns"].dtype == np.int64
        np.testing.assert_array_equal(df["stamp_ns"].to_numpy(), want["stamp_ns"].to_numpy())
        np.testing.assert_array_equal(df["time_ns"].to_numpy(), want["time_ns"].to_numpy())
        values = [c for c in want.columns if c not in ("stamp_ns", "time_ns")]
        np.testing.assert_array_equal(df[values].to_numpy(), want[values].to_numpy())  # exact, NaN = NaN
        assert df.attrs["bag"] == "rt.bag"
        assert df.attrs["topic"] == topic and df.attrs["msgtype"] == msgtype
        assert df.attrs["frame_id"] == want.attrs.get("frame_id", "")
        assert df.attrs["child_frame_id"] == want.attrs.get("child_frame_id", "")
    assert got["/fix"]["status"].dtype == np.int8
    assert got["/leica/reflectors"].attrs["n_poses"] == 3


def test_messages_interleaved_in_time_order(written: tuple[Path, dict]) -> None:
    path, tables = written
    with Ros1Reader(path) as reader:
        assert [c.topic for c in reader.connections] == list(tables)  # created up front, in order
        times = [t for _, t, _ in reader.messages()]
    assert times == sorted(times)
    assert len(times) == sum(len(df) for _, df in tables.values())


def test_stamp_ns_is_the_header_stamp(written: tuple[Path, dict]) -> None:
    path, tables = written
    ts = get_typestore(Stores.ROS1_NOETIC)
    with Ros1Reader(path) as reader:
        conn = next(c for c in reader.connections if c.topic == "/odom")
        pairs = []
        for c, t, raw in reader.messages(connections=[conn]):
            stamp = ts.deserialize_ros1(raw, c.msgtype).header.stamp
            pairs.append((stamp.sec * 10**9 + stamp.nanosec, t))
    header, record = np.array(pairs).T
    assert np.all(header != record)  # the bag really has stamps different from record times
    df = bags.read_topic(path, "/odom")
    np.testing.assert_array_equal(df["stamp_ns"].to_numpy(), header)
    np.testing.assert_array_equal(df["time_ns"].to_numpy(), record)
    np.testing.assert_array_equal(df["stamp_ns"].to_numpy(), tables["/odom"][1]["stamp_ns"].to_numpy())
    twist = bags.read_topic(path, "/cmd_vel")  # unstamped: stamp_ns is the receive time
    np.testing.assert_array_equal(twist["stamp_ns"].to_numpy(), twist["time_ns"].to_numpy())


def test_write_defaults(tmp_path: Path) -> None:
    df = pd.DataFrame({"stamp_ns": T0 + np.arange(5, dtype=np.int64) * 10**7, "x": 1.0, "y": 2.0, "z": 3.0})
    bags.write_bag(tmp_path / "d.bag", {"/p": ("geometry_msgs/PoseStamped", df)})  # ROS1 spelling
    got = bags.read_topic(tmp_path / "d.bag", "/p")
    np.testing.assert_array_equal(got["time_ns"].to_numpy(), df["stamp_ns"].to_numpy())  # time_ns = stamp_ns
    np.testing.assert_array_equal(got[["qx", "qy", "qz", "qw"]].to_numpy(), [[0, 0, 0, 1.0]] * 5)  # identity
    assert got.attrs["frame_id"] == "" and got.attrs["child_frame_id"] == ""
    assert got.attrs["msgtype"] == "geometry_msgs/msg/PoseStamped"


def test_write_is_atomic_and_replaces(tmp_path: Path) -> None:
    path = tmp_path / "out.bag"
    path.write_bytes(b"old")
    good = {"/odom": _all_types()["/odom"]}
    bad = {**good, "/x": ("nav_msgs/msg/Odometry", pd.DataFrame({"stamp_ns": [T0]}))}  # columns missing
    with pytest.raises(JouError, match="missing column"):
        bags.write_bag(path, bad)
    assert path.read_bytes() == b"old"
    floats = pd.DataFrame({"stamp_ns": [1.5e18], "vx": 0.0, "vy": 0.0, "vz": 0.0, "wx": 0.0, "wy": 0.0, "wz": 0.0})
    with pytest.raises(JouError, match="integer nanoseconds"):
        bags.write_bag(path, {"/t": ("geometry_msgs/msg/TwistStamped", floats)})
    bags.write_bag(path, good)
    assert len(bags.read_topic(path, "/odom")) == len(good["/odom"][1])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bag"]  # no temporary left behind


def test_write_errors(tmp_path: Path) -> None:
    df = _all_types()["/odom"][1]
    with pytest.raises(JouError, match="cannot write message type sensor_msgs/msg/LaserScan"):
        bags.write_bag(tmp_path / "a.bag", {"/scan": ("sensor_msgs/msg/LaserScan", df)})
    with pytest.raises(JouError, match="compression"):
        bags.write_bag(tmp_path / "a.bag", {"/odom": ("nav_msgs/msg/Odometry", df)}, compression="zstd")
    with pytest.raises(JouError, match=r"\*\.bag"):
        bags.write_bag(tmp_path / "a.db3", {"/odom": ("nav_msgs/msg/Odometry", df)})
    assert list(tmp_path.iterdir()) == []


def test_empty_topic_and_empty_request(tmp_path: Path) -> None:
    empty = pd.DataFrame({c: pd.Series(dtype=np.int64 if c.endswith("_ns") else float)
                          for c in bags.columns("sensor_msgs/msg/Imu")})  # fmt: skip
    bags.write_bag(tmp_path / "e.bag", {"/imu": ("sensor_msgs/msg/Imu", empty)})
    df = bags.read_topic(tmp_path / "e.bag", "/imu")
    assert len(df) == 0 and list(df.columns) == bags.columns("sensor_msgs/msg/Imu")
    assert df["stamp_ns"].dtype == np.int64
    assert bags.read_topics(tmp_path / "e.bag", []) == {}


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_storage(written: tuple[Path, dict], tmp_path: Path, storage: str) -> None:
    from rosbags.convert.converter import convert

    path, tables = written
    dst = tmp_path / f"ros2_{storage}"
    convert([path], dst, storage, 9, None, "", None, None, [], [], [], [])
    ros1 = bags.read_topics(path, list(tables))
    for source in (dst, next(p for p in dst.iterdir() if p.suffix in (".db3", ".mcap"))):  # dir, one file
        assert bags.list_topics(source) == bags.list_topics(path)
        ros2 = bags.read_topics(source, list(tables))
        for topic in tables:
            pd.testing.assert_frame_equal(ros2[topic], ros1[topic], check_exact=True)
            assert ros2[topic].attrs["bag"] == source.name
            assert ros2[topic].attrs["frame_id"] == ros1[topic].attrs["frame_id"]


def test_progress_bar(written: tuple[Path, dict], capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = written
    bags.read_topics(path, ["/odom", "/imu/data"], progress=True)
    err = capsys.readouterr().err
    assert "all.bag" in err and "90" in err  # 40 + 50 messages
    bags.read_topics(path, ["/odom"])  # auto: small bag, not a tty -> no bar
    assert capsys.readouterr().err == ""


# ---------------------------------------------------------------------------------------------
# Real bags
# ---------------------------------------------------------------------------------------------


def _oracle(path: Path, topic: str) -> dict[str, np.ndarray]:
    """Per-message rosbags deserialisation, written independently of jou_lib.io.bags."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    rows, stamps, times = [], [], []
    with Ros1Reader(path) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for c, t, raw in reader.messages(connections=conns):
            m = ts.deserialize_ros1(raw, c.msgtype)
            times.append(t)
            stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
            if c.msgtype == "nav_msgs/msg/Odometry":
                p, q = m.pose.pose.position, m.pose.pose.orientation
                v, w = m.twist.twist.linear, m.twist.twist.angular
                rows.append([p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z, w.x, w.y, w.z])
            else:
                q, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
                rows.append([q.x, q.y, q.z, q.w, w.x, w.y, w.z, a.x, a.y, a.z])
    return {"stamp_ns": np.array(stamps, dtype=np.int64), "time_ns": np.array(times, dtype=np.int64),
            "values": np.array(rows)}  # fmt: skip


@pytest.fixture(scope="module")
def real_tables() -> dict[str, tuple[dict[str, str], dict[str, pd.DataFrame]]]:
    out = {}
    for path in REAL_BAGS:
        topics = bags.list_topics(path)
        supported = [t for t, mt in topics.items() if mt in bags.SUPPORTED_MSGTYPES]
        out[path.name] = (topics, bags.read_topics(path, supported))
    return out


def test_real_bags_present() -> None:
    assert [p.name for p in REAL_BAGS] == [
        "husky_robot_localization_test1.bag",
        "jackal_gazebo_robot_localization_test2.bag",
        "odd_vehicle_robot_localization_test1_groovy.bag",
        "turtlebot3_gazebo_fuse.bag",
    ]


@pytest.mark.parametrize("path", REAL_BAGS, ids=lambda p: p.stem)
def test_real_bag_every_supported_topic(path: Path, real_tables: dict) -> None:
    topics, tables = real_tables[path.name]
    with Ros1Reader(path) as reader:
        counts = {t: info.msgcount for t, info in reader.topics.items()}
    assert set(tables) == {t for t, mt in topics.items() if mt in bags.SUPPORTED_MSGTYPES}
    assert tables, "every real bag has supported topics"
    for topic, df in tables.items():
        assert len(df) == counts[topic] > 0
        assert list(df.columns) == bags.columns(topics[topic]), topic
        assert df["stamp_ns"].dtype == np.int64 and df["time_ns"].dtype == np.int64
        assert np.all(np.diff(df["time_ns"].to_numpy()) >= 0)
        assert df.attrs["bag"] == path.name and os.sep not in df.attrs["bag"]
        assert df.attrs["topic"] == topic and df.attrs["msgtype"] == topics[topic]
        assert isinstance(df.attrs["frame_id"], str) and isinstance(df.attrs["child_frame_id"], str)


def test_real_husky_equals_rosbags_oracle(real_tables: dict) -> None:
    _, tables = real_tables[HUSKY.name]
    for topic in ("/husky_velocity_controller/odom", "/imu/data"):
        want = _oracle(HUSKY, topic)
        df = tables[topic]
        np.testing.assert_array_equal(df["stamp_ns"].to_numpy(), want["stamp_ns"])
        np.testing.assert_array_equal(df["time_ns"].to_numpy(), want["time_ns"])
        np.testing.assert_array_equal(df.iloc[:, 2:].to_numpy(), want["values"])
    assert len(tables["/imu/data"]) == 11865 and len(tables["/husky_velocity_controller/odom"]) == 3952
    assert tables["/fix"].attrs["frame_id"] == "/gps" and len(tables["/fix"]) == 989


def test_real_bags_are_bz2_compressed() -> None:
    """The real bags exercise rosbags' bz2 chunk decompression (checked on the raw records)."""
    from rosbags.rosbag1.reader import Header, RecordType

    for path in REAL_BAGS:
        with Ros1Reader(path) as reader:
            methods = set()
            for info in reader.chunk_infos:
                reader.bio.seek(info.pos)
                methods.add(Header.read(reader.bio, RecordType.CHUNK).get_string("compression"))
        assert methods == {"bz2"}, path.name


def test_real_turtlebot_latched_unstamped_twist(real_tables: dict) -> None:
    with Ros1Reader(TURTLEBOT) as reader:
        conn = next(c for c in reader.connections if c.topic == "/cmd_vel")
        assert conn.ext.latching == 1
    topics, tables = real_tables[TURTLEBOT.name]
    assert topics["/cmd_vel"] == "geometry_msgs/msg/Twist"
    assert topics["/scan"] == "sensor_msgs/msg/LaserScan" and "/scan" not in tables
    cmd = tables["/cmd_vel"]
    assert len(cmd) == 2335
    np.testing.assert_array_equal(cmd["stamp_ns"].to_numpy(), cmd["time_ns"].to_numpy())
    assert cmd.attrs["frame_id"] == ""


def test_real_groovy_empty_frame_ids(real_tables: dict) -> None:
    _, tables = real_tables[GROOVY.name]
    assert set(tables) == {"/xsens/imu_data", "/my_odometry2imu/imu_data", "/wheel_odometry",
                           "/stereo_odometer/odometry"}  # fmt: skip
    wheel = tables["/wheel_odometry"]
    assert wheel.attrs["frame_id"] == "wheel_odometry" and wheel.attrs["child_frame_id"] == ""
    assert tables["/stereo_odometer/odometry"].attrs["child_frame_id"] == "/mustang_base"
    # header stamps of the second IMU go back now and then: kept as they are, rows in bag order
    stamps = tables["/my_odometry2imu/imu_data"]["stamp_ns"].to_numpy()
    assert np.any(np.diff(stamps) <= 0)


def test_real_bag_round_trip(tmp_path: Path, real_tables: dict) -> None:
    """Read, write back (lz4), read again: identical tables."""
    _, tables = real_tables[HUSKY.name]
    path = tmp_path / "husky_copy.bag"
    bags.write_bag(path, {t: (df.attrs["msgtype"], df) for t, df in tables.items()}, compression="lz4")
    again = bags.read_topics(path, list(tables))
    for topic, df in tables.items():
        pd.testing.assert_frame_equal(again[topic], df, check_exact=True)
        assert again[topic].attrs["frame_id"] == df.attrs["frame_id"]


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    missing = os.path.join(str(tmp_path), "nope.bag")
    for call in (lambda: bags.list_topics(missing), lambda: bags.read_topic(missing, "/odom")):
        with pytest.raises(JouError) as info:
            call()
        assert info.value.where == missing


def test_truncated_bag(tmp_path: Path) -> None:
    cut = tmp_path / "husky_cut.bag"
    data = HUSKY.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(JouError) as info:
        bags.read_topic(cut, "/imu/data")
    assert "husky_cut.bag" in str(info.value)
    assert "\n" not in str(info.value)
    assert info.value.__cause__ is not None  # raised from rosbags' error
    with pytest.raises(JouError, match="husky_cut.bag"):
        bags.list_topics(cut)


def test_not_a_bag(tmp_path: Path) -> None:
    for name, content in [("text.bag", b"hello\n"), ("empty.bag", b""), ("junk.mcap", b"x" * 100),
                          ("junk.db3", b"x" * 100), ("notes.txt", b"hi")]:  # fmt: skip
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(JouError, match="cannot read as a ROS bag") as info:
            bags.list_topics(path)
        assert info.value.where == str(path)
    renamed = tmp_path / "ros1_without_suffix"
    shutil.copy(TURTLEBOT, renamed)
    with pytest.raises(JouError, match=r"\*\.bag"):
        bags.list_topics(renamed)
    with pytest.raises(JouError, match="cannot read as a ROS bag"):
        bags.list_topics(tmp_path)  # a directory without metadata.yaml


def test_corrupt_chunk(tmp_path: Path) -> None:
    data = bytearray(TURTLEBOT.read_bytes())
    data[100_000:101_000] = bytes(1000)  # zeros inside the first bz2 chunk (bytes 4165…189574)
    path = tmp_path / "corrupt.bag"
    path.write_bytes(bytes(data))
    with pytest.raises(JouError, match="corrupt.bag"):
        bags.read_topics(path, ["/odom", "/imu", "/cmd_vel"])


def test_absent_topic_lists_present_ones() -> None:
    with pytest.raises(JouError) as info:
        bags.read_topics(HUSKY, ["/imu/data", "/odometry/filtered"])
    err = info.value
    assert err.where == f"{HUSKY.name}: /odometry/filtered"
    for topic in ("/fix", "/husky_velocity_controller/odom", "/imu/data"):
        assert topic in err.what


def test_unsupported_type() -> None:
    with pytest.raises(JouError) as info:
        bags.read_topic(TURTLEBOT, "/scan")
    err = info.value
    assert err.where == f"{TURTLEBOT.name}: /scan"
    assert "sensor_msgs/msg/LaserScan" in err.what
    for msgtype in bags.SUPPORTED_MSGTYPES:
        assert msgtype in err.what
