"""The array reader of jou_lib.io.bags (:func:`read_columns`) and the DataFrame reader on top of it
(:func:`read_topics`).

Oracles: the tables a bag was written from (``write_bag``: the values, stamps and frame ids are
known), the schema of ``docs/CONTRACTS.md`` (column names of :func:`bags.columns`, int64 times,
float64 values, int8 ``status``), and, for the array path, the DataFrames themselves: every column
of ``read_columns`` equals the DataFrame's column of that name (same order, dtype, values with NaN,
``attrs``) and is the very memory the DataFrame holds. What a fresh process imports is read from its
``sys.modules`` after it has read a bag.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jou_lib.errors import JouError
from jou_lib.io import bags
from jou_lib.io.bags import reader, writer

REAL = Path(__file__).resolve().parents[1] / "data" / "real"
REAL_BAGS = sorted(REAL.glob("*.bag"))

T0 = 1_600_000_000 * 10**9 + 987_654_321  # beyond 2**53 ns: a float64 could not hold it

DTYPES = {"stamp_ns": np.int64, "time_ns": np.int64, "status": np.int8, "service": np.uint16, "covariance_type": np.uint8}  # of the schema; every other column float64


def _table(msgtype: str, n: int, seed: int, period_ns: int, **attrs: str) -> pd.DataFrame:
    """Random values (NaN in every seventh row of the first value column) at known times."""
    rng = np.random.default_rng(seed)
    time_ns = T0 + np.arange(n, dtype=np.int64) * period_ns + rng.integers(0, 999, n)
    data: dict[str, np.ndarray] = {"stamp_ns": time_ns - rng.integers(1, 40_000_000, n), "time_ns": time_ns}
    for c in bags.columns(msgtype, n_poses=2)[2:]:
        data[c] = rng.normal(size=n) * 5
    first = bags.columns(msgtype, n_poses=2)[2]
    data[first][::7] = np.nan
    if msgtype == "sensor_msgs/msg/NavSatFix":
        data["status"] = rng.integers(-1, 3, n).astype(np.int8)
        data["service"] = rng.integers(0, 16, n).astype(np.uint16)
        data["covariance_type"] = rng.integers(0, 4, n).astype(np.uint8)
    if msgtype == "geometry_msgs/msg/Twist":
        data["stamp_ns"] = time_ns  # unstamped: the stamp is the record time
    df = pd.DataFrame(data)
    df.attrs.update(attrs)
    return df


def _written() -> dict[str, tuple[str, pd.DataFrame]]:
    """One topic of every supported type, and one without messages."""
    poses = _table("geometry_msgs/msg/PoseArray", 9, 8, 70_000_000, frame_id="leica")
    poses.loc[3, ["x2", "y2", "z2"]] = np.nan  # one pose in that message
    return {
        "/odom": ("nav_msgs/msg/Odometry", _table("nav_msgs/msg/Odometry", 50, 1, 20_000_000,
                                                  frame_id="odom", child_frame_id="base_link")),
        "/imu": ("sensor_msgs/msg/Imu", _table("sensor_msgs/msg/Imu", 70, 2, 13_000_000, frame_id="imu_link")),
        "/cmd_vel": ("geometry_msgs/msg/Twist", _table("geometry_msgs/msg/Twist", 20, 3, 50_000_000)),
        "/cmd_vel_stamped": ("geometry_msgs/msg/TwistStamped",
                             _table("geometry_msgs/msg/TwistStamped", 15, 4, 60_000_000, frame_id="base")),
        "/vive/pose": ("geometry_msgs/msg/PoseStamped",
                       _table("geometry_msgs/msg/PoseStamped", 40, 5, 25_000_000, frame_id="vive")),
        "/tf_pose": ("geometry_msgs/msg/TransformStamped",
                     _table("geometry_msgs/msg/TransformStamped", 12, 6, 80_000_000, frame_id="map",
                            child_frame_id="vive")),
        "/leica": ("geometry_msgs/msg/PoseArray", poses),
        "/fix": ("sensor_msgs/msg/NavSatFix", _table("sensor_msgs/msg/NavSatFix", 10, 7, 100_000_000, frame_id="gps")),
        "/empty": ("sensor_msgs/msg/Imu", _table("sensor_msgs/msg/Imu", 0, 9, 1)),
    }  # fmt: skip


@pytest.fixture(scope="module", params=[None, "lz4", "bz2"])
def written(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A bag of :func:`_written` in many small chunks (several groups for the fast reader)."""
    tables = _written()
    path = tmp_path_factory.mktemp(f"arrays_{request.param}") / "all.bag"
    mp = pytest.MonkeyPatch()
    mp.setattr(writer, "CHUNK_THRESHOLD", 2048)
    try:
        bags.write_bag(path, tables, compression=request.param)
    finally:
        mp.undo()
    return path, tables


@pytest.fixture(params=[True, False], ids=["fast", "rosbags"])
def fast_reader(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> bool:
    """Both of the reader's paths: the fast ROS1 reader, and rosbags' message by message."""
    monkeypatch.setattr(reader, "FAST_READER", request.param)
    return request.param


def _same(cols: bags.Columns, df: pd.DataFrame, where: str, taken: bool = False) -> None:
    """``cols`` is ``df`` column by column; ``taken``: ``df`` holds the very arrays of ``cols``."""
    assert isinstance(cols, bags.Columns) and list(cols.data) == list(df.columns), where
    assert cols.attrs == df.attrs, where
    assert isinstance(df.index, pd.RangeIndex) and df.index.start == 0, where
    for name, values in cols.data.items():
        column = df[name].to_numpy()
        assert isinstance(values, np.ndarray) and values.ndim == 1 and values.flags.c_contiguous, (where, name)
        assert values.dtype == df[name].dtype == column.dtype, (where, name)
        np.testing.assert_array_equal(values, column, err_msg=f"{where}: {name}")  # NaN equals NaN
        assert not taken or len(values) == 0 or np.shares_memory(values, column), (where, name)


# ---------------------------------------------------------------------------------------------
# The DataFrame path: the written tables, with the documented schema
# ---------------------------------------------------------------------------------------------


def test_the_frames_are_the_written_tables(written: tuple[Path, dict], fast_reader: bool) -> None:
    path, tables = written
    got = bags.read_topics(path, list(tables))
    assert list(got) == list(tables)
    for topic, (msgtype, want) in tables.items():
        df = got[topic]
        k = 2 if msgtype == "geometry_msgs/msg/PoseArray" else None
        assert list(df.columns) == bags.columns(msgtype, n_poses=2), topic
        assert {c: df[c].dtype for c in df} == {c: np.dtype(DTYPES.get(c, np.float64)) for c in df}, topic
        pd.testing.assert_frame_equal(df, want[list(df.columns)], check_exact=True, check_dtype=True)
        frame = want.attrs.get("frame_id", "") if len(want) else ""
        child = want.attrs.get("child_frame_id", "") if len(want) else ""
        expect = {"bag": path.name, "topic": topic, "msgtype": msgtype, "frame_id": frame, "child_frame_id": child}
        assert df.attrs == expect | ({"n_poses": 2} if k else {}), topic


# ---------------------------------------------------------------------------------------------
# The array path equals the DataFrame path, column by column
# ---------------------------------------------------------------------------------------------


def test_the_arrays_are_the_frames(written: tuple[Path, dict], fast_reader: bool) -> None:
    path, tables = written
    topics = list(tables)[::-1]  # the order asked for, not the bag's
    cols, frames = bags.read_columns(path, topics), bags.read_topics(path, topics)
    assert list(cols) == list(frames) == topics
    for topic in topics:
        _same(cols[topic], frames[topic], topic)  # two reads of the bag
        frame = cols[topic].frame()  # the DataFrame of these arrays, as read_topics makes it
        _same(cols[topic], frame, topic, taken=True)
        pd.testing.assert_frame_equal(frame, frames[topic], check_exact=True)
        assert frame.attrs == frames[topic].attrs
    one = bags.read_topic_columns(path, "/leica")
    assert one.attrs == frames["/leica"].attrs and one.data.keys() == cols["/leica"].data.keys()
    for name, values in one.data.items():
        np.testing.assert_array_equal(values, cols["/leica"].data[name])


@pytest.mark.parametrize("path", REAL_BAGS, ids=lambda p: p.stem)
def test_the_arrays_are_the_frames_of_real_bags(path: Path, fast_reader: bool) -> None:
    topics = [t for t, mt in bags.list_topics(path).items() if mt in bags.SUPPORTED_MSGTYPES]
    assert topics
    cols, frames = bags.read_columns(path, topics), bags.read_topics(path, topics)
    assert list(cols) == topics
    for topic in topics:
        assert len(frames[topic]) > 0, topic
        _same(cols[topic], frames[topic], f"{path.name}: {topic}")
        _same(cols[topic], cols[topic].frame(), f"{path.name}: {topic}", taken=True)


def test_the_arrays_are_the_frames_of_a_ros2_bag(written: tuple[Path, dict], tmp_path: Path) -> None:
    from rosbags.convert.converter import convert

    path, tables = written
    dst = tmp_path / "ros2"
    convert([path], dst, "mcap", 9, None, "", None, None, [], [], [], [])
    cols, frames = bags.read_columns(dst, list(tables)), bags.read_topics(dst, list(tables))
    for topic in tables:
        _same(cols[topic], frames[topic], topic)
        assert cols[topic].attrs["bag"] == "ros2"


def test_the_same_errors(written: tuple[Path, dict], tmp_path: Path, fast_reader: bool) -> None:
    path, _ = written
    bad = tmp_path / "not.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    for where, topics in ((path, ["/odom", "/nope"]), (bad, ["/odom"]), (tmp_path / "missing.bag", ["/odom"])):
        with pytest.raises(JouError) as by_frames:
            bags.read_topics(where, topics)
        with pytest.raises(JouError) as by_arrays:
            bags.read_columns(where, topics)
        assert str(by_arrays.value) == str(by_frames.value) and by_arrays.value.where == by_frames.value.where
    assert bags.read_columns(path, []) == {} == bags.read_topics(path, [])


def test_read_topics_makes_its_frames_of_read_columns(
    written: tuple[Path, dict], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The DataFrame reader is a wrapper: its tables hold the arrays that read_columns returned."""
    path, tables = written
    returned: dict[str, bags.Columns] = {}
    real = reader.read_columns

    def spy(*args: object, **kwargs: object) -> dict[str, bags.Columns]:
        returned.update(real(*args, **kwargs))
        return returned

    monkeypatch.setattr(reader, "read_columns", spy)
    frames = bags.read_topics(path, list(tables))
    assert list(returned) == list(frames) == list(tables)
    for topic, df in frames.items():
        _same(returned[topic], df, topic, taken=True)


# ---------------------------------------------------------------------------------------------
# What a fresh process imports
# ---------------------------------------------------------------------------------------------

#: Never imported by a process that reads a bag into arrays.
NOT_FOR_ARRAYS = ("pandas", "pyarrow", "scipy", "matplotlib", "tqdm")
#: Not imported either by the fast path (ROS1 bags), nor by importing the reader.
NOT_ON_THE_FAST_PATH = ("rosbags", "yaml", "sqlite3", "jou_lib.io.common")


def _loaded(code: str) -> set[str]:
    """The modules in a fresh interpreter's ``sys.modules`` after ``code``."""
    probe = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))\n"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return set(json.loads(res.stdout.splitlines()[-1]))


def _under(modules: set[str], prefixes: tuple[str, ...]) -> list[str]:
    return sorted(m for m in modules if any(m == p or m.startswith(p + ".") for p in prefixes))


READ = """\
from jou_lib.io.bags import read_columns{set_path}
tables = read_columns({bag!r}, {topics!r})
assert sum(len(c.data["time_ns"]) for c in tables.values()) == {n}
assert "jou_lib.io.bags.fast" in sys.modules
"""


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "rosbags"])
def test_reading_arrays_imports_no_pandas(written: tuple[Path, dict], fast: bool) -> None:
    path, tables = written
    set_path = "" if fast else "\nfrom jou_lib.io.bags import reader\nreader.FAST_READER = False"
    code = "import sys\n" + READ.format(set_path=set_path, bag=str(path), topics=list(tables),
                                        n=sum(len(df) for _, df in tables.values()))  # fmt: skip
    mods = _loaded(code)
    assert "numpy" in mods and ("rosbags.highlevel" in mods) != fast  # the probe read the bag by that path
    banned = NOT_FOR_ARRAYS + (NOT_ON_THE_FAST_PATH if fast else ())
    assert not _under(mods, banned), _under(mods, banned)


def test_importing_the_array_reader_imports_numpy_and_little_else() -> None:
    """``import numpy`` and the reader's own modules; threads, decompressors and the rosbags path's modules
    are imported when a bag needs them."""
    mods = _loaded("from jou_lib.io.bags import read_columns, list_topics, Columns")
    assert "jou_lib.io.bags.reader" in mods
    banned = NOT_FOR_ARRAYS + NOT_ON_THE_FAST_PATH + ("concurrent", "lz4", "bz2", "dataclasses")
    assert not _under(mods, banned), _under(mods, banned)
    beyond_numpy = mods - _loaded("import numpy")
    others = {m for m in beyond_numpy if not m.startswith(("jou_lib.", "numpy."))} - {"jou_lib"}
    assert others <= {"mmap"}, sorted(others)  # the standard library's mmap: the fast reader maps chunks


def test_the_probe_sees_pandas(written: tuple[Path, dict]) -> None:
    """The check can fail: the DataFrame reader, probed the same way, loads pandas."""
    path, tables = written
    mods = _loaded(f"from jou_lib.io.bags import read_topics\nread_topics({str(path)!r}, {list(tables)!r})")
    assert _under(mods, ("pandas",))

