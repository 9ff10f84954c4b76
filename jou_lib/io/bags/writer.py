"""Writing ROS1 bags from stamped tables (:func:`write_bag`), atomically."""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag1 import WriterError as Ros1WriterError
from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:
    import pandas as pd

from ...errors import JouError
from ..common import check_output, os_reason, raise_swallowed_interrupt, temporary_folder, user_umask
from .codecs import _CODECS, _Q, _Codec, _normalize_msgtype, _supported_text, columns
from .common import _NS

_ROS1_TIME_MAX_NS = 2**32 * _NS  # ROS1 time is (uint32 sec, uint32 nsec)

# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


@cache
def _ros1_typestore() -> Any:
    return get_typestore(Stores.ROS1_NOETIC)


def _template(ts: Any, msgtype: str, frame_id: str, child_frame_id: str) -> Any:
    """A message of ``msgtype`` with zero values, zero covariances and identity orientations."""
    T = ts.types

    def vec() -> Any:
        return T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0)

    def pose() -> Any:
        return T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
        )

    def twist() -> Any:
        return T["geometry_msgs/msg/Twist"](vec(), vec())

    header = T["std_msgs/msg/Header"](0, T["builtin_interfaces/msg/Time"](0, 0), frame_id)
    if msgtype == "nav_msgs/msg/Odometry":
        return T[msgtype](
            header,
            child_frame_id,
            T["geometry_msgs/msg/PoseWithCovariance"](pose(), np.zeros(36)),
            T["geometry_msgs/msg/TwistWithCovariance"](twist(), np.zeros(36)),
        )
    if msgtype == "sensor_msgs/msg/Imu":
        q = T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
        return T[msgtype](header, q, np.zeros(9), vec(), np.zeros(9), vec(), np.zeros(9))
    if msgtype == "geometry_msgs/msg/Twist":
        return twist()
    if msgtype == "geometry_msgs/msg/TwistStamped":
        return T[msgtype](header, twist())
    if msgtype == "geometry_msgs/msg/TransformStamped":
        tf = T["geometry_msgs/msg/Transform"](vec(), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0))
        return T[msgtype](header, child_frame_id, tf)
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return T[msgtype](header, pose())
    if msgtype == "geometry_msgs/msg/PoseArray":
        return T[msgtype](header, [])
    if msgtype == "sensor_msgs/msg/NavSatFix":
        status = T["sensor_msgs/msg/NavSatStatus"](0, 1)  # STATUS_FIX, SERVICE_GPS
        return T[msgtype](header, status, 0.0, 0.0, 0.0, np.zeros(9), 0)  # covariance unknown
    raise KeyError(msgtype)  # pragma: no cover - guarded by _CODECS


def _pose_array_encoder(ts: Any) -> Callable[[Any, list[float]], None]:
    Pose, Point, Quat = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))

    def encode(m: Any, r: list[float]) -> None:
        # Drop the trailing NaN padding (whole NaN triplets at the end); orientations identity.
        k = len(r) // 3
        while k and all(v != v for v in r[3 * k - 3 : 3 * k]):
            k -= 1
        m.poses = [Pose(Point(*r[3 * i : 3 * i + 3]), Quat(0.0, 0.0, 0.0, 1.0)) for i in range(k)]

    return encode


def _int_ns(df: pd.DataFrame, col: str, where: str) -> NDArray[np.int64]:
    a = df[col].to_numpy()
    if a.dtype.kind not in "iu":
        raise JouError(where, f"column {col} must hold integer nanoseconds, not {a.dtype}")
    a = a.astype(np.int64)
    if len(a) and (a.min() < 0 or a.max() >= _ROS1_TIME_MAX_NS):
        raise JouError(where, f"column {col} is outside the ROS1 time range [0, 2**32 s)")
    return a


class _Plan(NamedTuple):
    """One topic ready to be written."""

    connection: Any
    msgtype: str
    message: Any  # the template, mutated per row
    encode: Callable[[Any, list[float]], None]
    stamped: bool
    stamps: NDArray[np.int64]
    times: NDArray[np.int64]
    values: NDArray[np.float64]


def _prepare(
    bag_name: str, topic: str, msgtype: str, df: pd.DataFrame
) -> tuple[str, _Codec, NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Validate one table; return (normalized msgtype, codec, stamps, record times, values)."""
    where = f"{bag_name}: {topic}"
    mt = _normalize_msgtype(msgtype)
    if mt not in _CODECS:
        raise JouError(where, f"cannot write message type {msgtype}; {_supported_text()}")
    codec = _CODECS[mt]
    if "stamp_ns" not in df.columns and (codec.stamped or "time_ns" not in df.columns):
        raise JouError(where, "missing column stamp_ns")
    stamps = _int_ns(df, "stamp_ns" if "stamp_ns" in df.columns else "time_ns", where)
    times = _int_ns(df, "time_ns", where) if "time_ns" in df.columns else stamps
    if not codec.stamped:  # unstamped Twist: its stamp *is* the record time
        stamps = times
    if codec.encode is None:  # PoseArray: x1 y1 z1 … as long as they go
        k = 0
        while all(f"{c}{k + 1}" in df.columns for c in "xyz"):
            k += 1
        names = columns(mt, k)[2:]
    else:
        names = list(codec.columns)
    n = len(df)
    values = np.empty((n, len(names)))
    missing = []
    for j, name in enumerate(names):
        if name in df.columns:
            values[:, j] = df[name].to_numpy(dtype=np.float64)
        elif name in _Q:
            values[:, j] = 1.0 if name == "qw" else 0.0
        else:
            missing.append(name)
    if missing:
        raise JouError(where, f"missing column(s) {' '.join(missing)} for {mt}")
    if "status" in names:
        status = values[:, names.index("status")]
        if not np.all(np.isfinite(status) & (status == np.round(status)) & (np.abs(status) < 128)):
            raise JouError(where, "column status must hold int8 values (NavSatStatus)")
    return mt, codec, stamps, times, values


def write_bag(
    path: str | os.PathLike,
    topics: dict[str, tuple[str, pd.DataFrame]],
    compression: str | None = None,
) -> None:
    """Write tables back into a ROS1 bag, atomically.

    The tables have the schema that :func:`read_topics` returns. Missing quaternion columns
    default to the identity; ``time_ns`` (the record time) defaults to ``stamp_ns`` (written as
    the header stamp); for unstamped Twist the record time is ``time_ns`` if present, else
    ``stamp_ns``. Frame ids come from ``df.attrs['frame_id']`` / ``['child_frame_id']``
    (default ``''``); ``header.seq`` is the row number. Covariances are zero, PoseArray
    orientations identity (trailing all-NaN poses are padding and are not written), NavSatFix
    service GPS and covariance type unknown. Messages are interleaved in record-time order
    across topics (ties: topic order, then row order); one connection per topic is created
    up front, in the order of ``topics``.

    Parameters
    ----------
    path : str or path-like
        The bag to write; must end in ``.bag``. Written to a temporary name in the same folder
        and renamed into place, so a failure leaves no partial file; an existing file is
        replaced.
    topics : dict
        Topic → ``(msgtype, DataFrame)``; msgtype as in :data:`SUPPORTED_MSGTYPES` (the ROS1
        spelling ``'nav_msgs/Odometry'`` is accepted).
    compression : {None, 'bz2', 'lz4'}
        Chunk compression.

    Raises
    ------
    JouError
        On an unsupported type or compression, a missing column, non-integer or out-of-range
        times, or a failure of the writer.
    """
    given = os.fspath(path)
    path = Path(path)
    if path.suffix != ".bag":
        raise JouError(given, "a ROS1 bag must be named *.bag")
    if compression not in (None, "bz2", "lz4"):
        raise JouError(given, f"compression must be None, 'bz2' or 'lz4', not {compression!r}")
    ts = _ros1_typestore()
    prepared = [(topic, *_prepare(path.name, topic, mt, df), df.attrs) for topic, (mt, df) in topics.items()]

    check_output(given)
    with temporary_folder(path, given) as tmpdir:  # removed on any failure or interrupt
        tmp = tmpdir / path.name  # rosbags' Writer wants a path that does not exist yet
        try:
            writer = Ros1Writer(tmp)
            if compression is not None:
                writer.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
            with writer:
                plans: list[_Plan] = []
                for topic, mt, codec, stamps, times, values, attrs in prepared:
                    frame_id = str(attrs.get("frame_id") or "")
                    child = str(attrs.get("child_frame_id") or "")
                    conn = writer.add_connection(topic, mt, typestore=ts)
                    encode = codec.encode if codec.encode is not None else _pose_array_encoder(ts)
                    msg = _template(ts, mt, frame_id, child)
                    plans.append(_Plan(conn, mt, msg, encode, codec.stamped, stamps, times, values))
                _write_interleaved(writer, ts, plans)
            raise_swallowed_interrupt()
            os.chmod(tmp, 0o666 & ~user_umask())
            os.replace(tmp, path)
        except (Ros1WriterError, OSError) as err:
            cause = os_reason(err) if isinstance(err, OSError) else str(err)
            if isinstance(err.__cause__ or err.__context__, OSError) and not isinstance(err, OSError):
                cause = os_reason(err.__cause__ or err.__context__)
            raise JouError(given, f"cannot write the bag: {cause}") from err


def _write_interleaved(writer: Any, ts: Any, plans: list[_Plan]) -> None:
    """Write all rows of all topics in record-time order (stable: topic, then row order)."""
    if not plans:
        return
    times = np.concatenate([p.times for p in plans])
    which = np.concatenate([np.full(len(p.times), k, dtype=np.int64) for k, p in enumerate(plans)])
    row = np.concatenate([np.arange(len(p.times), dtype=np.int64) for p in plans])
    order = np.argsort(times, kind="stable")
    serialize = ts.serialize_ros1
    write = writer.write
    stamps = [p.stamps.tolist() for p in plans]
    for k, i, t in zip(which[order].tolist(), row[order].tolist(), times[order].tolist(), strict=True):
        plan = plans[k]
        msg = plan.message
        if plan.stamped:
            h = msg.header
            h.seq = i
            s = stamps[k][i]
            h.stamp.sec, h.stamp.nanosec = divmod(s, _NS)
        plan.encode(msg, plan.values[i].tolist())
        write(plan.connection, t, serialize(msg, plan.msgtype))


