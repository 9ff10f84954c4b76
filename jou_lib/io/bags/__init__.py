"""ROS bags in and out: stamped tables per topic, and ROS1 bags written from such tables.

This is the only package of jou_lib that imports :mod:`rosbags`; one module per concern:

* :mod:`.reader` — :func:`list_topics`, :func:`read_columns` and :func:`read_topic_columns` (numpy
  arrays), :func:`read_topics` and :func:`read_topic` (DataFrames of those arrays); rosbags'
  ``AnyReader`` path, and the dispatch to the fast reader;
* :mod:`.fast` — the fast ROS1 reader (numpy, whole connections of a group of chunks at once),
  with :mod:`._index` (the bag's index) and :mod:`._decode` (the messages' layouts and decoding);
* :mod:`.records` — ROS1 record parsing shared by the fast reader and the salvage;
* :mod:`.codecs` — the supported message types, their columns, decoders and encoders;
* :mod:`.writer` — :func:`write_bag` (ROS1);
* :mod:`.export` — :func:`export_bag` (Parquet / CSV per topic);
* :mod:`.salvage` — :func:`salvage_bag` (a bag cut short, read up to its last complete chunk).

Reading accepts ROS1 bags
(``*.bag``, chunks uncompressed, bz2 or lz4) and ROS2 bags (a directory with ``metadata.yaml``,
or a single ``*.db3`` / ``*.mcap`` file). ROS1 bags of the supported types are read by a fast
reader (:mod:`.fast`): it streams the chunks (decompressed by a pool of threads) and decodes
all messages of one connection in a group of chunks at once with numpy, reading every string
length prefix and checking every record. Anything it does not handle — ROS2 bags, unindexed
or damaged bags, a connection whose message definition is not the standard one, a record that
does not repeat the layout of its connection — is read by rosbags' ``AnyReader``, message by
message; the two give identical tables (``tests/test_bags_fast.py``). Writing produces ROS1
bags only; :func:`export_bag` writes the tables of a bag to Parquet or CSV files.

Every table is a :class:`pandas.DataFrame` with the schema of ``docs/CONTRACTS.md`` (:func:`read_topics`),
or the same columns as numpy arrays without pandas (:func:`read_columns`: a :class:`Columns` of name →
1-D array and the ``attrs``; ``cols.frame()`` is the DataFrame, the arrays not copied):

``stamp_ns``
    int64, the message's **header stamp** (``header.stamp``) in ns; for types without a
    header (``geometry_msgs/msg/Twist``) it equals the bag receive time.
``time_ns``
    int64, the bag receive (record) time in ns. Rows are in bag order, i.e. sorted by
    ``time_ns``; ``stamp_ns`` need not be monotonic (real bags have stamps that go back).
then per message type (see :func:`columns`):

=================================  ==============================================================
``nav_msgs/msg/Odometry``          ``x y z qx qy qz qw vx vy vz wx wy wz`` (twist in child frame)
``sensor_msgs/msg/Imu``            ``qx qy qz qw wx wy wz ax ay az``
``geometry_msgs/msg/Twist``        ``vx vy vz wx wy wz``
``geometry_msgs/msg/TwistStamped`` ``vx vy vz wx wy wz``
``geometry_msgs/msg/PoseStamped``  ``x y z qx qy qz qw``
``geometry_msgs/msg/TransformStamped`` ``x y z qx qy qz qw`` (translation, rotation)
``geometry_msgs/msg/PoseArray``    ``x1 y1 z1 … xk yk zk`` (NaN-padded when the count varies)
``sensor_msgs/msg/NavSatFix``      ``latitude longitude altitude cov_ee cov_en … cov_uu status service
                                   covariance_type`` (position_covariance row-major, ENU, m²;
                                   status int8, service uint16, covariance_type uint8, as in ROS)
``geometry_msgs/msg/PointStamped`` ``x y z``
``nmea_msgs/msg/Sentence``         ``sentence`` (the text: an object array of str)
``ackermann_msgs/msg/AckermannDriveStamped`` ``steering_angle steering_angle_velocity speed acceleration jerk``
                                   (read by rosbags with the bag's own definition)
=================================  ==============================================================

Values are float64 in the message's units (m, rad, m/s, rad/s, m/s², deg for latitude and
longitude). ``df.attrs`` holds ``bag`` (the file name only), ``topic``, ``msgtype``,
``frame_id`` and ``child_frame_id`` (those of the first message; ``''`` when the type has no
such field or the topic is empty), and for PoseArray ``n_poses`` (the largest pose count k).

On the rosbags path the decoding of each message type is one small function (``_decode_*`` in
:mod:`.codecs`) and its encoding one more (``_encode_*``); on the fast path each type is a
``_FastCodec``, its serialized layout (``_FAST_CODECS`` in :mod:`._decode`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .codecs import SUPPORTED_MSGTYPES, columns
    from .common import Columns
    from .export import EXPORT_FORMATS, export_bag, export_name
    from .reader import list_topics, read_columns, read_topic, read_topic_columns, read_topics
    from .salvage import SalvageReport, salvage_bag
    from .writer import write_bag

_EXPORTS = {
    "SUPPORTED_MSGTYPES": ".codecs",
    "columns": ".codecs",
    "Columns": ".common",
    "EXPORT_FORMATS": ".export",
    "export_bag": ".export",
    "export_name": ".export",
    "list_topics": ".reader",
    "read_topic": ".reader",
    "read_topics": ".reader",
    "read_columns": ".reader",
    "read_topic_columns": ".reader",
    "SalvageReport": ".salvage",
    "salvage_bag": ".salvage",
    "write_bag": ".writer",
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)


__all__ = [
    "SUPPORTED_MSGTYPES",
    "EXPORT_FORMATS",
    "SalvageReport",
    "Columns",
    "columns",
    "export_bag",
    "export_name",
    "list_topics",
    "read_topics",
    "read_topic",
    "read_columns",
    "read_topic_columns",
    "write_bag",
    "salvage_bag",
]
