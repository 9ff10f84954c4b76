"""A car's speed and steering readings (a CSV of time, speed, steering, or a bag's
ackermann_msgs/AckermannDriveStamped topic) → odometry through the bicycle model of the setup's
``kinematics`` (``jou import steering``).

The log is a CSV file with a header line naming at least three columns (by default ``time``,
``speed``, ``steering``; others are ignored), one row per reading::

    time,speed,steering
    1700000000.00,8.12,0.512
    1700000000.02,8.13,0.515
    …

``speed`` is the car's speed reading (m/s, signed: negative reversing), ``steering`` its steering
reading (rad, or degrees with ``steering_unit='deg'``): a steering-wheel angle when the setup's
``kinematics.steering_factor`` is given, else the road-wheel angle. The time column is read by
:mod:`._time` (a clock in s, ms, µs or ns, or a counter of cycles of a stated period).

The odometry integrates (B1) of :mod:`jou_lib.models.bicycle` with the setup's wheelbase, steering
factor, steering offset and speed scale: each interval's mean speed and road-wheel angle (the
trapezoid of its two readings) give its travel and turn, integrated exactly as an arc
(:func:`jou_lib.importers.arcs.odometry_table`). So an import with the corrected ``kinematics`` that
``jou calibrate`` writes (``car_calibration.yaml``) gives the corrected odometry — the one
``jou calibrate`` re-integrated. It is written to the setup's odometry topic (``topics.odom_raw``
when it has one, else ``topics.odom_filtered``), with a reference on request (:func:`write_import`).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import JouError
from ..io.common import read_text
from ._csvtable import find_header
from ._time import TimeBasis, column_stamps, parse_decimal
from .arcs import odometry_table
from .reference import ImportResult, ReferenceSource, write_import

__all__ = ["STEERING_UNITS", "ACKERMANN", "read_steering_csv", "read_ackermann", "setup_car_kinematics", "steering_odometry", "import_steering"]

#: The units a steering column may be in.
STEERING_UNITS = ("rad", "deg")


def setup_car_kinematics(setup) -> dict:
    """The setup's car-like kinematics (its ``kinematics`` key), or a :class:`JouError` naming it."""
    kin = getattr(setup, "kinematics", None)
    if not kin or kin.get("type") != "car-like":
        what = f"type {kin['type']}" if kin else "none"
        raise JouError(setup.where("kinematics"), f"jou import steering integrates a car's bicycle model: the setup needs "
                                                  f"kinematics: {{type: car-like, wheelbase: M, ...}} (it states {what})")  # fmt: skip
    return dict(kin)


def read_steering_csv(path: str | os.PathLike, columns: Sequence[str] = ("time", "speed", "steering"),
                      basis: TimeBasis = TimeBasis()):  # fmt: skip
    """Read a speed and steering CSV: the stamps (ns), speed, steering (as written), and notes.

    Raises
    ------
    JouError
        ``FILE``: missing or empty, fewer than 2 rows, a time unit that cannot be told; ``FILE:LINE``:
        the header lacks a column, a row with the wrong number of fields, a value that is not a
        number, a time not after the previous row's.
    """
    where = os.fspath(path)
    reader = csv.reader(read_text(Path(path)).splitlines())
    header, header_line = find_header(reader, where, "a CSV with a header line (e.g. time,speed,steering)")
    missing = [c for c in columns if c not in header]
    if missing:
        raise JouError(f"{where}:{header_line}", f"header lacks column(s) {', '.join(missing)} (it has {', '.join(header)}); "
                                                 "name them with --columns TIME SPEED STEERING")  # fmt: skip
    idx = [header.index(c) for c in columns]
    times, values, rows = [], [], []
    for lineno, row in enumerate(reader, start=header_line + 1):
        if not row or not any(c.strip() for c in row):
            continue
        w = f"{where}:{lineno}"
        if len(row) != len(header):
            raise JouError(w, f"{len(row)} fields, the header has {len(header)}")
        cells = []
        for j, name in zip(idx, columns):
            try:
                cells.append(parse_decimal(row[j]))
            except ValueError:
                raise JouError(w, f"{name} is not a number ({row[j]!r})") from None
        times.append(cells[0])
        values.append([float(c) for c in cells[1:]])
        rows.append(w)
    if len(times) < 2:
        raise JouError(where, f"{len(times)} data row(s); at least 2 are needed")
    stamps, note = column_stamps(times, rows, columns[0], where, basis)
    v = np.asarray(values, float)
    return stamps, v[:, 0], v[:, 1], [f"{Path(where).name}: time: {note}", f"{Path(where).name}: {len(times)} readings"]


#: The message type of a bag's speed and steering (its ``drive.speed`` and ``drive.steering_angle``).
ACKERMANN = "ackermann_msgs/msg/AckermannDriveStamped"


def read_ackermann(bag: str | os.PathLike, topic: str | None = None, fields: Sequence[str] | None = None):
    """A bag's speed and steering topic: ``topic`` (or the bag's only ackermann_msgs/AckermannDriveStamped
    one), its header stamps (ns), speed and steering — ``drive.speed`` and ``drive.steering_angle`` of an
    AckermannDriveStamped, or the two columns ``fields`` of any stamped type the bag reader knows (a
    two-number topic as CAN bridges publish: ``vx wz`` of a TwistStamped, ``x y`` of a PointStamped) —,
    the topic's name and notes.

    Raises
    ------
    JouError
        ``BAG: TOPIC`` missing, of a type without ``fields``, or without those columns; ``BAG`` with
        none or several AckermannDriveStamped topics and no ``--topic``.
    """
    from ..io.bags import SUPPORTED_MSGTYPES, columns, list_topics, read_topic

    name = Path(bag).name
    topics = list_topics(bag)
    if topic is None:
        found = sorted(t for t, mt in topics.items() if mt == ACKERMANN)
        if len(found) != 1:
            raise JouError(name, f"{'no' if not found else len(found)} {ACKERMANN} topic(s){': ' + ', '.join(found) if found else ''}; "
                                 "name the speed and steering topic with --topic")  # fmt: skip
        topic = found[0]
    msgtype = topics.get(topic)
    if msgtype is None:
        raise JouError(f"{name}: {topic}", f"no such topic in the bag (it has {', '.join(sorted(topics)) or 'none'})")
    if fields is None and msgtype != ACKERMANN:
        raise JouError(f"{name}: {topic}", f"a {msgtype} topic: name its speed and steering columns with --fields SPEED STEERING "
                                           f"(or give a {ACKERMANN} topic)")  # fmt: skip
    speed_col, steer_col = fields or ("speed", "steering_angle")
    have = columns(msgtype)[2:] if msgtype in SUPPORTED_MSGTYPES else []
    missing = [c for c in (speed_col, steer_col) if c not in have]
    if missing:
        raise JouError(f"{name}: {topic}", f"a {msgtype} has no column(s) {', '.join(missing)}"
                                           + (f" (it has {' '.join(have)})" if have else " (a type the bag reader does not read)"))  # fmt: skip
    df = read_topic(bag, topic)
    if len(df) < 2:
        raise JouError(f"{name}: {topic}", f"{len(df)} message(s); at least 2 are needed")
    t = df["stamp_ns"].to_numpy(np.int64)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        raise JouError(f"{name}: {topic}", f"message {int(bad[0]) + 2}'s header stamp is not after the previous one's")
    note = f"{name}: {topic}: {len(df)} messages (header stamps), speed {speed_col}, steering {steer_col}"
    return t, df[speed_col].to_numpy(float), df[steer_col].to_numpy(float), topic, [note]


def _bag_reference(bag: str | os.PathLike, setup) -> dict:
    """The setup's pose reference topic in the input bag, to be copied: topic → (msgtype, table); {} without one."""
    from ..io.bags import list_topics, read_topic
    from ..io.setup import POSE_MSGTYPES

    topic = getattr(setup.reference, "topic", None)
    msgtype = list_topics(bag).get(topic) if topic else None
    return {topic: (msgtype, read_topic(bag, topic))} if msgtype in POSE_MSGTYPES else {}


def steering_odometry(stamp_ns, speed, steering, kinematics: dict, topic: str = "/odom"):
    """The odometry table (nav_msgs/Odometry, odom → base_link, the rear axle) of speed and steering
    readings (m/s, rad) through the bicycle model of ``kinematics`` (module docstring)."""
    from ..models.bicycle import bicycle_increments, road_wheel_angle

    t = np.asarray(stamp_ns, np.int64)
    delta = road_wheel_angle(steering, kinematics.get("steering_factor"), kinematics.get("steering_offset", 0.0))
    ds, dth = bicycle_increments((t - t[0]) * 1e-9, speed, delta, kinematics["wheelbase"], kinematics.get("speed_scale", 1.0))
    df = odometry_table(t, ds, dth, frame_id="odom", child_frame_id="base_link")
    df.attrs["topic"] = topic
    return df, delta


def import_steering(readings: str | os.PathLike, out_bag: str | os.PathLike, setup, *,
                    columns: Sequence[str] = ("time", "speed", "steering"), time_basis: TimeBasis = TimeBasis(),
                    steering_unit: str = "rad", reference: ReferenceSource | None = None, topic: str | None = None,
                    fields: Sequence[str] | None = None, compression: str | None = None) -> ImportResult:  # fmt: skip
    """Convert speed and steering readings (and optionally a reference) into a ROS1 bag (module docstring).

    Parameters
    ----------
    readings : path of a CSV, or of a bag with an ackermann_msgs/AckermannDriveStamped topic (``topic``;
        its ``drive.steering_angle`` is the steering reading, its ``drive.speed`` the speed) or another
        stamped topic whose two columns ``fields`` are the speed and the steering
        (:func:`read_ackermann`). From a bag, the setup's pose reference topic is copied into the
        output when the bag has it.
    out_bag : path (``*.bag``), written all-or-nothing
    setup : Setup (its ``kinematics`` car-like: the bicycle model's parameters; its odometry topic)
    columns : (time, speed, steering) column names of a CSV
    time_basis : what a CSV's time column means
    steering_unit : 'rad' or 'deg'
    reference : a motion-capture export or a TUM file for ``/reference/pose`` in the same bag
    """
    from ..pipeline.inputs import is_bag_path
    from ._outputs import check_import_outputs, check_tables, write_import_outputs

    if steering_unit not in STEERING_UNITS:
        raise JouError("--steering-unit", f"one of {', '.join(STEERING_UNITS)}, got {steering_unit!r}")
    kin = setup_car_kinematics(setup)
    check_import_outputs(out_bag, None, [readings] + ([reference.path] if reference is not None else []))
    from_bag = is_bag_path(Path(readings))
    if from_bag:
        stamps, speed, steering, what, notes = read_ackermann(readings, topic, fields)
        where = f"{Path(readings).name}: {what}"
    else:
        if topic is not None or fields is not None:
            raise JouError("--topic" if topic is not None else "--fields", "names a bag's topic or its columns; the readings are a CSV")
        stamps, speed, steering, notes = read_steering_csv(readings, columns, time_basis)
        where = os.fspath(readings)
    if steering_unit == "deg":
        steering = np.radians(steering)
    odom_topic = setup.topics.odom_raw or setup.topics.odom_filtered
    odom, delta = steering_odometry(stamps, speed, steering, kin, odom_topic)
    big = np.abs(delta) >= math.radians(60)
    if big.any():
        raise JouError(where, f"{int(big.sum())} reading(s) give a road-wheel angle of 60° or more (the first "
                              f"{math.degrees(float(delta[big][0])):+.1f}°): is the steering in {steering_unit}, "
                              "and is kinematics.steering_factor right?")  # fmt: skip
    f = kin.get("steering_factor")
    notes.append(f"{Path(readings).name}: odometry {odom_topic}: bicycle model, wheelbase {kin['wheelbase']:g} m, road-wheel angle = "
                 f"steering{f' / {f:g}' if f else ''} - {kin.get('steering_offset', 0.0):+g} rad, speed x {kin.get('speed_scale', 1.0):g}; "
                 f"{float(np.sum(np.abs(odom['vx'].to_numpy()[1:] * np.diff(stamps) * 1e-9))):.3f} m of path")  # fmt: skip
    copied = _bag_reference(readings, setup) if from_bag and reference is None else {}
    if not copied:
        return write_import(out_bag, odom, reference, compression=compression, notes=notes,
                            source=f"jou import steering from {Path(readings).name}", odom_input=readings)  # fmt: skip
    from ..io.bags import write_bag

    topics = {odom_topic: ("nav_msgs/msg/Odometry", odom), **copied}
    check_tables(topics, readings)
    notes += [f"{Path(readings).name}: {t}: {len(tab)} messages copied (the setup's reference)" for t, (_, tab) in copied.items()]
    write_import_outputs(out_bag, lambda p: write_bag(p, topics, compression=compression))
    return ImportResult(Path(out_bag), None, {t: mt for t, (mt, _) in topics.items()}, None, notes)
