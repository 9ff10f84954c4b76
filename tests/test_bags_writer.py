"""jou_lib.io.bags.write_bag writes the bytes rosbags' ROS1 ``Writer`` writes when fed message by
message (``serialize_ros1`` + ``Writer.write``, what write_bag did before it serialized with numpy):
every supported type, every compression, chunk boundaries, empty topics, ties across topics, PoseArray
padding. The reference below is that per-message writer, kept here as the oracle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer

from jou_lib.io import bags
from jou_lib.io.bags import writer as W
from jou_lib.io.bags.common import _NS

from test_bags_fast import _all_types, _table  # noqa: E402 - tests/ is on sys.path (rootdir conftest)


def _reference(path: Path, topics: dict[str, tuple[str, pd.DataFrame]], compression: str | None) -> None:
    """write_bag as it was: rosbags' Writer, one serialized message at a time."""
    ts = W._ros1_typestore()
    writer = Ros1Writer(path)
    if compression is not None:
        writer.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
    with writer:
        plans = []
        for topic, (mt, df) in topics.items():
            mt, codec, stamps, times, values = W._prepare(path.name, topic, mt, df)
            conn = writer.add_connection(topic, mt, typestore=ts)
            encode = codec.encode if codec.encode is not None else W._pose_array_encoder(ts)
            msg = W._template(ts, mt, str(df.attrs.get("frame_id") or ""), str(df.attrs.get("child_frame_id") or ""))
            plans.append((conn, mt, msg, encode, codec.stamped, stamps.tolist(), times, values))
        if not plans:
            return
        times = np.concatenate([p[6] for p in plans])
        which = np.concatenate([np.full(len(p[6]), k) for k, p in enumerate(plans)])
        row = np.concatenate([np.arange(len(p[6])) for p in plans])
        order = np.argsort(times, kind="stable")
        for k, i, t in zip(which[order].tolist(), row[order].tolist(), times[order].tolist(), strict=True):
            conn, mt, msg, encode, stamped, stamps, _, values = plans[k]
            if stamped:
                msg.header.seq = i
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamps[i], _NS)
            encode(msg, values[i].tolist())
            writer.write(conn, t, ts.serialize_ros1(msg, mt))


def _cases() -> dict[str, dict[str, tuple[str, pd.DataFrame]]]:
    pose = _table("geometry_msgs/msg/PoseStamped", 100, 1, 10**7)
    other = pose.copy()
    other.attrs = {"frame_id": "another frame, ünïcode"}
    many = _all_types(3000)  # several chunks; the Leica's PoseArray with 0, 2 and 3 poses
    many["/leica/reflectors"][1].loc[7:30, ["x3", "y3", "z3"]] = np.nan
    return {
        "all types": _all_types(60),
        "several chunks": many,
        "ties across topics": {"/p": ("geometry_msgs/msg/PoseStamped", pose), "/q": ("geometry_msgs/msg/PoseStamped", other),
                               "/c": ("geometry_msgs/Twist", _table("geometry_msgs/msg/Twist", 50, 2, 2 * 10**7))},  # fmt: skip
        "an empty topic": {"/a": ("nav_msgs/msg/Odometry", _table("nav_msgs/msg/Odometry", 0, 1, 10))},
        "no topic": {},
    }


@pytest.mark.parametrize("compression", [None, "lz4", "bz2"])
@pytest.mark.parametrize("case", list(_cases()))
def test_write_bag_writes_rosbags_bytes(tmp_path: Path, case: str, compression: str | None) -> None:
    tables = _cases()[case]
    want, got = tmp_path / "reference.bag", tmp_path / "jou.bag"
    _reference(want, tables, compression)
    bags.write_bag(got, tables, compression=compression)
    assert got.read_bytes() == want.read_bytes()
    if case == "several chunks":
        assert len(bags.fast._read_ros1_index(got).chunks) > 3


def test_chunks_close_where_rosbags_closes_them(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A record that takes the chunk past the threshold closes it, also when the first chunk's
    connection records alone exceed it, and when the last record closes the last chunk."""
    tables = _all_types(200)
    for threshold in (1, 2048, 5000, 6000, 60_000):
        monkeypatch.setattr(W, "CHUNK_THRESHOLD", threshold)
        got = tmp_path / f"jou{threshold}.bag"
        bags.write_bag(got, tables)
        want = tmp_path / f"reference{threshold}.bag"
        real = Ros1Writer.__init__

        def init(self, path, real=real, threshold=threshold):  # noqa: ANN001
            real(self, path)
            self.chunk_threshold = threshold

        monkeypatch.setattr(Ros1Writer, "__init__", init)
        _reference(want, tables, None)
        monkeypatch.setattr(Ros1Writer, "__init__", real)
        assert got.read_bytes() == want.read_bytes(), threshold
