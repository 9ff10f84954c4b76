"""The fast ROS1 reader of jou_lib.io.bags against rosbags' per-message deserialisation.

Every comparison is exact and field by field: the same columns, dtypes, values (NaN = NaN),
row order and ``df.attrs``. ``_fast`` runs the fast reader in strict mode, so a test fails if it
silently handed a topic to rosbags; ``_slow`` is the rosbags path (``AnyReader`` +
``deserialize_ros1`` per message) that ``read_topics`` falls back to.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from jou_lib.io import bags
from jou_lib.io.bags import _decode, _index, fast, reader, records, writer
from jou_lib.errors import JouError

REAL = Path(__file__).resolve().parents[1] / "data" / "real"
REAL_BAGS = sorted(REAL.glob("*.bag"))
TURTLEBOT = REAL / "turtlebot3_gazebo_fuse.bag"
HUSKY = REAL / "husky_robot_localization_test1.bag"

T0 = 1_600_000_000 * 10**9 + 123_456_789
TS = get_typestore(Stores.ROS1_NOETIC)


def _fast(path: Path, topics: list[str] | None = None) -> dict[str, pd.DataFrame]:
    """The fast reader alone (strict: raises instead of falling back to rosbags)."""
    index = fast._read_ros1_index(Path(path))
    present = fast._index_topics(index)
    wanted = [t for t, mt in present.items() if mt in bags.SUPPORTED_MSGTYPES] if topics is None else topics
    tables, slow = fast._read_fast(path, index, reader._check_topics(path, present, wanted), False, strict=True)
    assert slow == []
    return tables


def _slow(path: Path, topics: list[str]) -> dict[str, pd.DataFrame]:
    return reader._read_rosbags(path, topics, False)


def _assert_same(got: dict[str, pd.DataFrame], want: dict[str, pd.DataFrame]) -> None:
    assert list(got) == list(want)
    for topic, df in want.items():
        pd.testing.assert_frame_equal(got[topic], df, check_exact=True)
        assert got[topic].attrs == df.attrs, topic
        assert got[topic]["stamp_ns"].dtype == np.int64 and got[topic]["time_ns"].dtype == np.int64


def _compare(path: Path, topics: list[str] | None = None) -> dict[str, pd.DataFrame]:
    fast = _fast(path, topics)
    _assert_same(fast, _slow(path, list(fast)))
    _assert_same(bags.read_topics(path, list(fast)), fast)  # the public function takes the fast path
    return fast


# ---------------------------------------------------------------------------------------------
# Bags written by write_bag
# ---------------------------------------------------------------------------------------------


def _table(msgtype: str, n: int, seed: int, period_ns: int, **attrs: str) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    time_ns = T0 + np.arange(n, dtype=np.int64) * period_ns + rng.integers(0, 999, n)
    data: dict[str, object] = {"stamp_ns": time_ns - rng.integers(1, 50_000_000, n), "time_ns": time_ns}
    for c in bags.columns(msgtype, n_poses=3)[2:]:
        data[c] = rng.normal(size=n) * 10
    if msgtype == "sensor_msgs/msg/NavSatFix":
        data["status"] = rng.integers(-1, 3, n).astype(np.int8)
        data["service"] = rng.integers(0, 16, n).astype(np.uint16)
        data["covariance_type"] = rng.integers(0, 4, n).astype(np.uint8)
        data["altitude"][::7] = np.nan  # type: ignore[index]
    if msgtype == "geometry_msgs/msg/Twist":
        data["stamp_ns"] = time_ns  # unstamped: the stamp is the record time
    df = pd.DataFrame(data)
    df.attrs.update(attrs)
    return df


def _all_types(n: int = 60) -> dict[str, tuple[str, pd.DataFrame]]:
    poses = _table("geometry_msgs/msg/PoseArray", n // 4, 6, 90_000_000, frame_id="leica")
    poses.loc[1, ["x3", "y3", "z3"]] = np.nan  # 2 poses
    poses.loc[4, [f"{c}{i}" for i in (1, 2, 3) for c in "xyz"]] = np.nan  # none
    return {
        "/jackal_velocity_controller/odom": ("nav_msgs/msg/Odometry", _table(
            "nav_msgs/msg/Odometry", n, 1, 20_000_000, frame_id="odom", child_frame_id="base_link")),
        "/odometry/filtered": ("nav_msgs/msg/Odometry", _table(
            "nav_msgs/msg/Odometry", n, 11, 20_000_000, frame_id="", child_frame_id="")),
        "/imu/data": ("sensor_msgs/msg/Imu", _table("sensor_msgs/msg/Imu", n, 2, 13_000_000, frame_id="imu_link")),
        "/cmd_vel": ("geometry_msgs/msg/Twist", _table("geometry_msgs/msg/Twist", n // 2, 3, 50_000_000)),
        "/cmd_vel_stamped": ("geometry_msgs/msg/TwistStamped",
                             _table("geometry_msgs/msg/TwistStamped", n // 3, 4, 60_000_000, frame_id="base_link")),
        "/vive/pose": ("geometry_msgs/msg/PoseStamped",
                       _table("geometry_msgs/msg/PoseStamped", n, 5, 20_000_000, frame_id="vive")),
        "/leica/reflectors": ("geometry_msgs/msg/PoseArray", poses),
        "/fix": ("sensor_msgs/msg/NavSatFix",
                 _table("sensor_msgs/msg/NavSatFix", n // 5, 7, 400_000_000, frame_id="gps")),
        "/set_pose": ("geometry_msgs/msg/PoseStamped", _table("geometry_msgs/msg/PoseStamped", 0, 8, 1)),  # empty
    }  # fmt: skip


@pytest.mark.parametrize("compression", [None, "lz4", "bz2"])
@pytest.mark.parametrize("chunks", ["one chunk", "small chunks", "small groups", "read, not mapped", "map fails"])
def test_every_type_equals_rosbags(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, compression: str | None, chunks: str
) -> None:
    if chunks != "one chunk":
        monkeypatch.setattr(writer, "CHUNK_THRESHOLD", 2048)  # 2 kB chunks instead of 1 MiB: many in a small bag
    if chunks == "small groups":  # a few chunks per group, many groups in flight
        monkeypatch.setattr(fast, "FAST_GROUP_BYTES", 5000)
    if chunks == "read, not mapped":  # uncompressed chunks read into a buffer, not mapped
        monkeypatch.setattr(fast, "FAST_MMAP", False)
    if chunks == "map fails":  # mapping fails: read into the places they would have had

        def no_mmap(*args: object, **kwargs: object) -> None:
            raise OSError(19, "No such device")

        monkeypatch.setattr(fast.mmap, "mmap", no_mmap)
    tables = _all_types()
    path = tmp_path / "all.bag"
    bags.write_bag(path, tables, compression=compression)
    with Ros1Reader(path) as reader:
        assert (len(reader.chunk_infos) > 10) == (chunks != "one chunk")
    got = _compare(path)
    assert list(got) == sorted(tables)
    for topic, (_, want) in tables.items():
        df = got[topic]
        np.testing.assert_array_equal(df["stamp_ns"].to_numpy(), want["stamp_ns"].to_numpy())
        np.testing.assert_array_equal(df.iloc[:, 2:].to_numpy(), want[list(df.columns[2:])].to_numpy())
    assert got["/set_pose"].empty and got["/set_pose"].attrs["frame_id"] == ""
    assert got["/leica/reflectors"].attrs["n_poses"] == 3
    assert got["/fix"]["status"].dtype == np.int8


def test_only_an_empty_topic(tmp_path: Path) -> None:
    empty = _table("sensor_msgs/msg/Imu", 0, 1, 1)
    bags.write_bag(tmp_path / "e.bag", {"/imu": ("sensor_msgs/msg/Imu", empty)})
    got = _compare(tmp_path / "e.bag")
    assert list(got) == ["/imu"] and got["/imu"].empty


# ---------------------------------------------------------------------------------------------
# Hand-made bags: layouts that change, several connections, record times out of order
# ---------------------------------------------------------------------------------------------


def _odometry(frame_id: str, child: str, i: int) -> object:
    T = TS.types
    vec = T["geometry_msgs/msg/Vector3"]
    header = T["std_msgs/msg/Header"](i, T["builtin_interfaces/msg/Time"](1_600_000_000 + i, 1000 * i), frame_id)
    pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](i, -i, 0.5 * i),
                                       T["geometry_msgs/msg/Quaternion"](0.0, 0.0, np.sin(i), np.cos(i)))  # fmt: skip
    twist = T["geometry_msgs/msg/Twist"](vec(0.1 * i, 0.0, np.nan if i % 5 == 0 else 0.0), vec(0.0, 0.0, -0.01 * i))
    return T["nav_msgs/msg/Odometry"](header, child,
                                      T["geometry_msgs/msg/PoseWithCovariance"](pose, np.full(36, float(i))),
                                      T["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36)))  # fmt: skip


def _pose(frame_id: str, i: int) -> object:
    T = TS.types
    header = T["std_msgs/msg/Header"](i, T["builtin_interfaces/msg/Time"](1_600_000_000 + i, i), frame_id)
    pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](i, 2.0 * i, 0.0),
                                       T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0))  # fmt: skip
    return T["geometry_msgs/msg/PoseStamped"](header, pose)


def _write(path: Path, messages: list[tuple[str, str, int, object]], chunk_threshold: int = 3000,
           compression: str | None = None, **conn_kw: dict) -> None:  # fmt: skip
    """Write ``(topic, msgtype, time, message or raw bytes)`` in the given order, one connection
    per topic (``conn_kw[topic]``: add_connection keywords; a list of them: several connections,
    used in turn)."""
    writer = Ros1Writer(path)
    writer.chunk_threshold = chunk_threshold
    if compression:
        writer.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
    with writer:
        conns: dict[str, list] = {}
        for topic, msgtype, _, _ in messages:
            if topic not in conns:
                kws = conn_kw.get(topic.strip("/").replace("/", "_"), [{}])
                conns[topic] = [writer.add_connection(topic, msgtype, **{"typestore": TS, **kw}) for kw in kws]
        for i, (topic, msgtype, t, msg) in enumerate(messages):
            data = msg if isinstance(msg, bytes) else TS.serialize_ros1(msg, msgtype)
            writer.write(conns[topic][i % len(conns[topic])], t, data)


ODOM, POSE = "nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped"


@pytest.mark.parametrize("compression", [None, "bz2"])
def test_frame_ids_that_change_within_a_topic(tmp_path: Path, compression: str | None) -> None:
    """Frame ids of different lengths (and non-ASCII UTF-8) within a topic, in one chunk and across."""
    frames = ["odom", "o", "", "odometry_frame_with_a_long_name", "odöm"]
    children = ["base_link", "", "b"]
    messages = [("/odom", ODOM, T0 + 10_000_000 * i, _odometry(frames[i % 5 if i > 9 else 0], children[i // 7 % 3], i))
                for i in range(120)]  # fmt: skip
    messages += [("/pose", POSE, T0 + 10_000_000 * i + 1, _pose("vive" if i < 60 else "vive_2", i)) for i in range(120)]
    messages.sort(key=lambda m: m[2])
    path = tmp_path / "frames.bag"
    _write(path, messages, compression=compression)
    got = _compare(path)
    odom = got["/odom"]
    assert odom.attrs["frame_id"] == "odom" and odom.attrs["child_frame_id"] == "base_link"
    np.testing.assert_array_equal(odom["x"].to_numpy(), np.arange(120.0))
    assert odom["vz"].isna().sum() == 24


@pytest.mark.parametrize("rows", [1, 4, 25])
def test_layouts_that_change_between_the_decoders_calls(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        rows: int) -> None:  # fmt: skip
    """The decoder takes ``_ROWS`` messages at a time: a layout found in one call is tried first in
    the next ones, where it may match none, some or all of the messages; the values equal rosbags'."""
    monkeypatch.setattr(_decode, "_ROWS", rows)
    frames = ["odom", "o", "", "odometry_frame_with_a_long_name", "odöm"]
    messages = [("/odom", ODOM, T0 + 10_000_000 * i, _odometry(frames[i // 3 % 5 if i > 9 else 0], "base_link", i))
                for i in range(150)]  # fmt: skip
    messages += [("/pose", POSE, T0 + 10_000_000 * i + 1, _pose("vive" if (i + 1) % 40 < 30 else "v", i)) for i in range(150)]
    path = tmp_path / "frames.bag"
    _write(path, sorted(messages, key=lambda m: m[2]), chunk_threshold=1 << 20)
    got = _compare(path)
    np.testing.assert_array_equal(got["/odom"]["x"].to_numpy(), np.arange(150.0))
    assert got["/odom"].attrs["frame_id"] == "odom" and got["/pose"].attrs["frame_id"] == "vive"
    unique = [("/odom", ODOM, T0 + i, _odometry(f"frame_{i}", "base_link", i)) for i in range(60)]
    _write(tmp_path / "unique.bag", unique, chunk_threshold=1 << 20)
    with pytest.raises(records._Surprise):  # more than _MAX_LAYOUTS layouts in a group, however taken
        _fast(tmp_path / "unique.bag")


def test_frame_ids_that_never_repeat_go_to_rosbags(tmp_path: Path) -> None:
    """More layouts in a group than the fast reader tries: that topic is read by rosbags."""
    messages = [("/odom", ODOM, T0 + i, _odometry(f"frame_{i}", "base_link", i)) for i in range(60)]
    messages += [("/pose", POSE, T0 + i, _pose("vive", i)) for i in range(60)]
    path = tmp_path / "unique.bag"
    _write(path, sorted(messages, key=lambda m: m[2]), chunk_threshold=1 << 20)
    with pytest.raises(records._Surprise):
        _fast(path)
    index = fast._read_ros1_index(path)
    tables, slow = fast._read_fast(path, index, {"/odom": ODOM, "/pose": POSE}, False)
    assert slow == ["/odom"] and list(tables) == ["/pose"]
    _assert_same(bags.read_topics(path, ["/odom", "/pose"]), _slow(path, ["/odom", "/pose"]))


def test_several_connections_on_a_topic_and_times_out_of_order(tmp_path: Path) -> None:
    """rosbags' order: by record time; equal times by connection, then bag order."""
    ms = np.array([5, 3, 3, 9, 1, 3, 7, 7, 2, 8] * 6, dtype=np.int64)
    times = T0 + ms * 1_000_000 + np.repeat(np.arange(6), 10) * 10**9
    messages = [("/pose", POSE, int(t), _pose("vive" if i % 3 else "v", i)) for i, t in enumerate(times)]
    messages += [("/odom", ODOM, int(t) + 7, _odometry("odom", "base_link", i)) for i, t in enumerate(times[::-1])]
    path = tmp_path / "multi.bag"
    _write(path, messages, chunk_threshold=1500,
           pose=[{"callerid": "/a"}, {"callerid": "/b", "latching": 1}, {"callerid": "/c"}])  # fmt: skip
    with Ros1Reader(path) as reader:
        assert len([c for c in reader.connections if c.topic == "/pose"]) == 3
    got = _compare(path)
    assert np.all(np.diff(got["/pose"]["time_ns"].to_numpy()) >= 0)
    assert not np.all(np.diff(got["/pose"]["x"].to_numpy()) >= 0)  # reordered


def test_md5sum_not_the_standard_one_goes_to_rosbags(tmp_path: Path) -> None:
    """An Odometry of another definition (no child_frame_id): rosbags reads it from the bag's
    own message definition; the fast reader leaves it to rosbags."""
    custom = get_typestore(Stores.EMPTY)
    custom.register({k: v for k, v in TS.fielddefs.items() if k != "nav_msgs/msg/Odometry"})
    old = "Header header\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
    custom.register(get_types_from_msg(old, "nav_msgs/msg/Odometry"))
    ref = _odometry("odom", "base_link", 3)
    msg = custom.types["nav_msgs/msg/Odometry"](ref.header, ref.pose, ref.twist)  # type: ignore[attr-defined]
    path = tmp_path / "old.bag"
    with Ros1Writer(path) as writer:
        conn = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=custom)
        pose = writer.add_connection("/pose", POSE, typestore=TS)
        assert conn.digest != fast._standard_md5("nav_msgs/msg/Odometry")
        for i in range(5):
            writer.write(conn, T0 + i, custom.serialize_ros1(msg, "nav_msgs/msg/Odometry"))
            writer.write(pose, T0 + i, TS.serialize_ros1(_pose("vive", i), POSE))
    index = fast._read_ros1_index(path)
    tables, slow = fast._read_fast(path, index, {"/odom": ODOM, "/pose": POSE}, False)
    assert slow == ["/odom"]
    got = bags.read_topics(path, ["/odom", "/pose"])
    _assert_same(got, _slow(path, ["/odom", "/pose"]))
    _assert_same({"/pose": got["/pose"]}, tables)
    assert got["/odom"]["x"].tolist() == [3.0] * 5 and got["/odom"].attrs["child_frame_id"] == ""


def _raw_odometry(frame: bytes, i: int, extra: bytes = b"", flen: int | None = None) -> bytes:
    raw = bytes(TS.serialize_ros1(_odometry("f", "base_link", i), ODOM))
    head = struct.pack("<I", len(frame) if flen is None else flen) + frame
    return raw[:12] + head + raw[12 + 4 + 1 :] + extra


@pytest.mark.parametrize(
    "bad",
    [
        pytest.param(_raw_odometry(b"\xff\xfeodom", 7), id="invalid UTF-8 frame id"),
        pytest.param(_raw_odometry(b"odom", 7, flen=400), id="frame id length beyond the message"),
        pytest.param(_raw_odometry(b"odom", 7, flen=2), id="frame id length too short"),
        pytest.param(_raw_odometry(b"odom", 7, extra=b"\0"), id="a byte too many"),
        pytest.param(_raw_odometry(b"odom", 7)[:-1], id="a byte too few"),
    ],
)
def test_malformed_message_raises_as_with_rosbags(tmp_path: Path, bad: bytes) -> None:
    messages = [("/odom", ODOM, T0 + i, _raw_odometry(b"odom", i) if i != 7 else bad) for i in range(20)]
    messages += [("/pose", POSE, T0 + i, _pose("vive", i)) for i in range(20)]
    path = tmp_path / "bad.bag"
    _write(path, sorted(messages, key=lambda m: m[2]))
    with pytest.raises(JouError, match="bad.bag"):
        _slow(path, ["/odom"])
    with pytest.raises(records._Surprise):
        _fast(path, ["/odom"])
    with pytest.raises(JouError, match="bad.bag") as info:
        bags.read_topics(path, ["/pose", "/odom"])  # /pose read fast, /odom by rosbags, which fails
    assert info.value.__cause__ is not None
    _assert_same(_fast(path, ["/pose"]), _slow(path, ["/pose"]))


def test_good_hand_made_raw_messages(tmp_path: Path) -> None:
    """The raw writer above is right: the same bytes with a good length are read alike."""
    messages = [("/odom", ODOM, T0 + i, _raw_odometry(b"odom" * (i % 3), i)) for i in range(30)]
    path = tmp_path / "raw.bag"
    _write(path, messages)
    got = _compare(path)
    assert got["/odom"].attrs["frame_id"] == ""


# ---------------------------------------------------------------------------------------------
# Real bags (bz2, latched connections, empty frame ids, two IMUs)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", REAL_BAGS, ids=lambda p: p.stem)
def test_real_bag_equals_rosbags(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fast_topics = bags.list_topics(path)  # from the fast reader's index
    monkeypatch.setattr(reader, "FAST_READER", False)
    assert bags.list_topics(path) == fast_topics  # from AnyReader
    monkeypatch.setattr(reader, "FAST_READER", True)
    got = _compare(path)
    assert set(got) == {t for t, mt in fast_topics.items() if mt in bags.SUPPORTED_MSGTYPES}


def test_fast_reader_off(monkeypatch: pytest.MonkeyPatch) -> None:
    fast = bags.read_topics(TURTLEBOT, ["/odom", "/cmd_vel"])
    monkeypatch.setattr(reader, "FAST_READER", False)
    monkeypatch.setattr(reader, "_read_fast_columns", None)  # would fail if called
    _assert_same(bags.read_topics(TURTLEBOT, ["/odom", "/cmd_vel"]), fast)


@pytest.mark.parametrize("fast", [True, False])
def test_progress_bar(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, fast: bool) -> None:
    monkeypatch.setattr(reader, "FAST_READER", fast)
    bags.read_topics(HUSKY, ["/imu/data", "/fix"], progress=True)
    err = capsys.readouterr().err
    assert HUSKY.name in err and "12.9k/12.9k" in err  # 11865 + 989 messages


# ---------------------------------------------------------------------------------------------
# Damaged bags
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.999])
def test_truncated_bag(tmp_path: Path, keep: float) -> None:
    cut = tmp_path / "husky_cut.bag"
    data = HUSKY.read_bytes()
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(JouError, match="husky_cut.bag") as info:
        bags.read_topics(cut, ["/imu/data"])
    assert "\n" not in str(info.value) and info.value.__cause__ is not None


def test_corrupt_bz2_chunk_names_the_byte(tmp_path: Path) -> None:
    data = bytearray(TURTLEBOT.read_bytes())
    data[100_000:101_000] = bytes(1000)  # inside the first bz2 chunk (bytes 4165…189574)
    path = tmp_path / "corrupt.bag"
    path.write_bytes(bytes(data))
    with pytest.raises(JouError, match=r"corrupt.bag: .*chunk at byte 4117") as info:  # the chunk record
        bags.read_topics(path, ["/odom", "/imu", "/cmd_vel"])
    assert info.value.__cause__ is not None


def test_corrupt_uncompressed_records_fall_back(tmp_path: Path) -> None:
    """A record header that does not match its index entry: rosbags decides (here: it fails)."""
    tables = _all_types()
    path = tmp_path / "all.bag"
    bags.write_bag(path, tables)
    data = bytearray(path.read_bytes())
    with Ros1Reader(path) as reader:
        conn = next(c for c in reader.connections if c.topic == "/imu/data")
        entry = reader.indexes[conn.id][10]
        start = reader.chunks[entry.chunk_pos].datapos
    pos = start + entry.offset + 4 + data[start + entry.offset + 4 : start + entry.offset + 60].index(b"time=") + 5
    data[pos] ^= 0xFF  # the record's time no longer equals the index's (rosbags asserts it)
    path.write_bytes(bytes(data))
    with pytest.raises(records._Surprise):
        _fast(path, ["/imu/data"])
    with pytest.raises(JouError, match="all.bag"):
        bags.read_topics(path, ["/imu/data"])
    _assert_same(bags.read_topics(path, ["/vive/pose"]), _slow(path, ["/vive/pose"]))


@pytest.mark.parametrize("count", [0xFFFFFFF0, 3])
def test_damaged_chunk_info_count_goes_to_rosbags(tmp_path: Path, count: int) -> None:
    """The chunk infos' counts (which size the tables) disagree with the index data records."""
    path = tmp_path / "all.bag"
    tables = {t: v for t, v in _all_types().items() if t in ("/imu/data", "/vive/pose")}
    bags.write_bag(path, tables)
    data = bytearray(path.read_bytes())
    with Ros1Reader(path) as reader:
        assert len(reader.chunk_infos) == 1 and list(reader.chunk_infos[0].connection_counts.values()) == [60, 60]
    data[-4:] = struct.pack("<I", count)  # the chunk info's last (conn, count) pair: /vive/pose
    path.write_bytes(bytes(data))
    with pytest.raises(records._Surprise):
        _fast(path)
    got = bags.read_topics(path, ["/imu/data", "/vive/pose"])
    _assert_same(got, _slow(path, ["/imu/data", "/vive/pose"]))
    assert len(got["/vive/pose"]) == 60


def _header_record(fields: list[tuple[str, bytes]], data: bytes) -> bytes:
    header = b"".join(struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in fields)
    return struct.pack("<I", len(header)) + header + struct.pack("<I", len(data)) + data


@pytest.mark.parametrize("order", [[0, 1, 2, 3], [3, 2, 1, 0], [2, 0, 3, 1]])
def test_index_record_headers_in_any_field_order(order: list[int]) -> None:
    """The index's record headers are read by one struct when their fields are in rosbag's order,
    field by field otherwise: the same values either way (and the same checks)."""
    u32, u64 = (lambda v: struct.pack("<I", v)), (lambda v: struct.pack("<Q", v))
    entries = struct.pack("<IIIIII", 5, 6, 7, 8, 9, 10)  # two (time, offset) entries
    index_data = [("op", bytes([records._OP_INDEXDATA])), ("ver", u32(1)), ("conn", u32(3)), ("count", u32(2))]
    raw = b"junk" + _header_record([index_data[i] for i in order], entries) + b"more"
    assert _index._index_data(raw, 4) == (3, 2, len(raw) - 4 - 24, len(raw) - 4)
    info = [("op", bytes([records._OP_CHUNKINFO])), ("ver", u32(1)), ("chunk_pos", u64(123_456_789_012)),
            ("start_time", u64(1)), ("end_time", u64(2)), ("count", u32(2))]  # fmt: skip
    raw = _header_record([info[i] for i in order] + info[4:], struct.pack("<IIII", 0, 10, 1, 20))
    assert _index._chunk_info(raw, 0) == (123_456_789_012, 2, len(raw) - 16, len(raw))
    for compression in ("none", "lz4", "bz2"):
        chunk = [("op", bytes([records._OP_CHUNK])), ("compression", compression.encode()), ("size", u32(4096))]
        raw = _header_record([chunk[i] for i in order if i < 3], b"x" * 100)
        assert fast._chunk_header(raw) == (compression, len(raw) - 108, 4096, 100)  # header length
    bad = _header_record([index_data[i] for i in order[:2]] + [("ver", u32(2)), ("count", u32(2))], entries)
    with pytest.raises(records._Surprise):
        _index._index_data(bad, 0)  # no conn, a version 2


def test_unknown_chunk_compression_goes_to_rosbags(tmp_path: Path) -> None:
    path = tmp_path / "all.bag"
    bags.write_bag(path, _all_types())
    data = path.read_bytes()
    assert data.count(b"compression=none") == 1
    path.write_bytes(data.replace(b"compression=none", b"compression=zstd"))
    with pytest.raises(records._Surprise):
        _fast(path, ["/imu/data"])
    with pytest.raises(JouError, match="all.bag: .*zstd"):  # rosbags' own message
        bags.read_topics(path, ["/imu/data"])


def test_bag_without_messages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bags.write_bag(tmp_path / "none.bag", {})
    assert fast._read_ros1_index(tmp_path / "none.bag") == ([], [])
    assert bags.list_topics(tmp_path / "none.bag") == {} and bags.read_topics(tmp_path / "none.bag", []) == {}
    monkeypatch.setattr(reader, "FAST_READER", False)
    assert bags.list_topics(tmp_path / "none.bag") == {}


def test_unindexed_bag_goes_to_rosbags(tmp_path: Path) -> None:
    data = bytearray(TURTLEBOT.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)
    path = tmp_path / "unindexed.bag"
    path.write_bytes(bytes(data))
    with pytest.raises(records._Surprise):
        fast._read_ros1_index(path)
    with pytest.raises(JouError, match="reindex"):
        bags.read_topics(path, ["/odom"])


# ---------------------------------------------------------------------------------------------
# Export
# ---------------------------------------------------------------------------------------------


def test_export_parquet_round_trip(tmp_path: Path) -> None:
    files = bags.export_bag(HUSKY, tmp_path / "out")
    assert [f.name for f in files] == ["fix.parquet", "husky_velocity_controller_odom.parquet", "imu_data.parquet"]
    tables = bags.read_topics(HUSKY, ["/fix", "/husky_velocity_controller/odom", "/imu/data"])
    for f, (topic, want) in zip(files, tables.items(), strict=True):
        back = pq.read_table(f).to_pandas()
        pd.testing.assert_frame_equal(back, want, check_exact=True)
        assert back.attrs == want.attrs and back["stamp_ns"].dtype == np.int64
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(f.name for f in files)


def test_export_csv_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "all.bag"
    tables = _all_types()
    bags.write_bag(path, tables)
    files = bags.export_bag(path, tmp_path, topics=["/leica/reflectors", "/fix", "/cmd_vel"], fmt="csv")
    assert [f.name for f in files] == ["leica_reflectors.csv", "fix.csv", "cmd_vel.csv"]
    want = bags.read_topics(path, ["/leica/reflectors", "/fix", "/cmd_vel"])
    for f, df in zip(files, want.values(), strict=True):
        back = pd.read_csv(f, dtype={"status": np.int8, "service": np.uint16, "covariance_type": np.uint8})
        pd.testing.assert_frame_equal(back, df, check_exact=True, check_dtype=True)


def test_export_errors_leave_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    with pytest.raises(JouError, match="format"):
        bags.export_bag(HUSKY, out, fmt="xlsx")
    with pytest.raises(JouError, match="LaserScan"):
        bags.export_bag(TURTLEBOT, out, topics=["/odom", "/scan"])
    assert not out.exists()
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(JouError, match="it is a file, not a folder"):  # refused before any work
        bags.export_bag(HUSKY, blocker / "sub")
    out.mkdir()
    (out / "fix.parquet").write_bytes(b"old")
    written = []

    def write_table(table: object, where: str, **options: object) -> None:  # the second file fails (disk full)
        if written:
            raise OSError(28, "No space left on device")
        written.append(where)
        Path(where).write_bytes(b"new")

    monkeypatch.setattr(pq, "write_table", write_table)
    with pytest.raises(JouError, match="No space left") as info:
        bags.export_bag(HUSKY, out)
    assert info.value.where.endswith("husky_velocity_controller_odom.parquet")
    assert sorted(p.name for p in out.iterdir()) == ["fix.parquet"]  # no temporary left, the old file kept
    assert (out / "fix.parquet").read_bytes() == b"old"


def test_standard_md5sums() -> None:
    # nmea_msgs/Sentence (one string per message, of its own length) and ackermann_msgs/AckermannDriveStamped (in no
    # store of rosbags: read with the bag's own definition) are read by rosbags only
    rosbags_only = {"nmea_msgs/msg/Sentence", "ackermann_msgs/msg/AckermannDriveStamped"}
    assert set(fast._STANDARD_MD5) == set(bags.SUPPORTED_MSGTYPES) - rosbags_only == set(fast._FAST_CODECS)
    for msgtype, md5 in fast._STANDARD_MD5.items():
        assert TS.generate_msgdef(msgtype)[1] == md5, msgtype


def test_export_name() -> None:
    assert bags.export_name("/jackal_velocity_controller/odom") == "jackal_velocity_controller_odom"
    assert bags.export_name("odom") == "odom"


@given(st.text(st.sampled_from("/_aZ9.msg"), min_size=1, max_size=24))
@settings(max_examples=300, deadline=None)
def test_name_normalisation_is_rosbags(name: str) -> None:
    """The fast reader's copies of rosbags' topic and message-type normalisation (it does not
    import rosbags) give rosbags' answers."""
    from rosbags.rosbag1.reader import normalize
    from rosbags.typesys.msg import normalize_msgtype

    assert _index._normalize_topic(name) == normalize(name)
    assert _index._normalize_ros1_msgtype(name) == normalize_msgtype(name)


def test_export_writes_what_from_pandas_writes(tmp_path: Path) -> None:
    """The export's Arrow tables (built without pandas, the arrays not copied) are the tables
    ``pa.Table.from_pandas`` makes of the DataFrames: the same schema and metadata, and the same
    Parquet and CSV bytes."""
    import io
    import json

    import pyarrow as pa
    import pyarrow.csv as pa_csv

    from jou_lib.io.bags.export import arrow_table

    path = tmp_path / "all.bag"
    bags.write_bag(path, _all_types())
    for bag in (path, HUSKY):
        topics = [t for t, mt in bags.list_topics(bag).items() if mt in bags.SUPPORTED_MSGTYPES]
        frames, cols = bags.read_topics(bag, topics), reader.read_columns(bag, topics)
        assert list(cols) == topics
        for topic in topics:
            df = frames[topic]
            want = pa.Table.from_pandas(df, preserve_index=False)
            want = want.replace_schema_metadata({**want.schema.metadata, b"jou": json.dumps(df.attrs).encode()})
            got = arrow_table(cols[topic])
            assert got.schema.metadata == want.schema.metadata and got.equals(want, check_metadata=True), topic
            for name, values in cols[topic].data.items():  # the table's data are the reader's arrays
                assert got.column(name).chunks[0].buffers()[1].address == values.ctypes.data, (topic, name)
            for write in (lambda t, f: pq.write_table(t, f, use_dictionary=False), pa_csv.write_csv):
                a, b = io.BytesIO(), io.BytesIO()
                write(got, a)
                write(want, b)
                assert a.getvalue() == b.getvalue(), topic


def _export_both(bag: Path, topics: list[str], out: Path, fmt: str, monkeypatch: pytest.MonkeyPatch,
                 budget: int) -> tuple[list[Path], list[Path]]:  # fmt: skip
    """The export of ``bag`` in ranges of ``budget`` bytes of tables and in one piece."""
    from jou_lib.io.bags import export

    monkeypatch.setattr(export, "EXPORT_RANGE_BYTES", budget)
    ranged = bags.export_bag(bag, out / "ranged", topics=topics, fmt=fmt)
    monkeypatch.setattr(export, "EXPORT_RANGE_BYTES", 1 << 40)
    whole = bags.export_bag(bag, out / "whole", topics=topics, fmt=fmt)
    return ranged, whole


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_export_in_ranges_is_the_whole_export(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fmt: str) -> None:
    """A bag whose tables exceed EXPORT_RANGE_BYTES is read and written range by range: the same
    tables (Parquet: read back, attrs included, in several row groups; CSV: the same bytes)."""
    from jou_lib.io.bags import export

    topics = [t for t, mt in bags.list_topics(HUSKY).items() if mt in bags.SUPPORTED_MSGTYPES]
    assert export._ranges(HUSKY, topics) is None  # 1.5 MB of tables: one piece by default
    monkeypatch.setattr(export, "EXPORT_RANGE_BYTES", 64 * 1024)
    assert len(export._ranges(HUSKY, topics)[2]) >= 5
    ranged, whole = _export_both(HUSKY, topics, tmp_path, fmt, monkeypatch, 64 * 1024)
    want = bags.read_topics(HUSKY, topics)
    for a, b, (topic, df) in zip(ranged, whole, want.items(), strict=True):
        if fmt == "csv":
            assert a.read_bytes() == b.read_bytes(), topic
            continue
        assert pq.ParquetFile(a).metadata.num_row_groups >= 5 and pq.ParquetFile(b).metadata.num_row_groups == 1
        back = pq.read_table(a).to_pandas()
        pd.testing.assert_frame_equal(back, df, check_exact=True)
        assert back.attrs == df.attrs and pq.read_table(a).schema.metadata == pq.read_table(b).schema.metadata


def test_export_in_ranges_falls_back_when_times_go_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Times out of order across chunks (rosbags' order interleaves the ranges), a topic without
    messages, several connections on a topic, PoseArray: the files are those of the whole tables."""
    ms = np.array([5, 3, 3, 9, 1, 3, 7, 7, 2, 8] * 6, dtype=np.int64)
    times = T0 + ms * 1_000_000 + np.repeat(np.arange(6), 10) * 10**9
    messages = [("/pose", POSE, int(t), _pose("vive" if i % 3 else "v", i)) for i, t in enumerate(times)]
    messages += [("/odom", ODOM, int(t) + 7, _odometry("odom", "base_link", i)) for i, t in enumerate(times[::-1])]
    path = tmp_path / "multi.bag"
    _write(path, messages, chunk_threshold=1500, pose=[{"callerid": "/a"}, {"callerid": "/b"}])
    all_types = tmp_path / "all.bag"
    bags.write_bag(all_types, _all_types(600))  # two chunks
    calls = []
    monkeypatch.setattr(bags.export, "read_columns", lambda *a, **k: calls.append(a) or reader.read_columns(*a, **k))
    for bag, topics in ((path, ["/pose", "/odom"]), (all_types, ["/imu/data", "/set_pose", "/cmd_vel"]),
                        (all_types, ["/leica/reflectors", "/imu/data"])):  # fmt: skip
        ranged, whole = _export_both(bag, topics, tmp_path / bag.stem / str(len(calls)), "parquet", monkeypatch, 1024)
        for a, b, topic in zip(ranged, whole, topics, strict=True):
            back, want = pq.read_table(a).to_pandas(), bags.read_topic(bag, topic)
            pd.testing.assert_frame_equal(back, want, check_exact=True)
            assert back.attrs == want.attrs, topic
    assert len(calls) == 2 + 2 + 1  # the times going back and PoseArray: whole; the second: in ranges


def test_export_in_ranges_that_fails_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from jou_lib.io.bags import export

    out = tmp_path / "out"
    out.mkdir()
    (out / "fix.parquet").write_bytes(b"old")
    monkeypatch.setattr(export, "EXPORT_RANGE_BYTES", 64 * 1024)
    real = pq.ParquetWriter.write_table
    count = []

    def write_table(self: object, table: object, *a: object, **k: object) -> None:  # the disk fills up
        count.append(1)
        if len(count) == 7:
            raise OSError(28, "No space left on device")
        real(self, table, *a, **k)

    monkeypatch.setattr(pq.ParquetWriter, "write_table", write_table)
    with pytest.raises(JouError, match="No space left") as info:
        bags.export_bag(HUSKY, out)
    assert info.value.where.endswith(".parquet")
    assert sorted(p.name for p in out.iterdir()) == ["fix.parquet"] and (out / "fix.parquet").read_bytes() == b"old"
