"""Wheel-encoder ticks of any differential-drive robot (a CSV of time, left, right) → wheel odometry.

The log is a CSV file with a header line naming at least three columns (by default ``time``,
``left``, ``right``; others are ignored), one row per encoder reading::

    time,left,right
    0.00,65530,12
    0.02,65534,20
    …

The robot is described by :class:`WheelEncoders`: ticks per wheel revolution, the wheel radii (one,
or left and right), the track width (the distance between the wheels' contact points), the
counter's modulus (the value at which it wraps: 65536 for a 16-bit counter, 2**32, or ``None`` for
a counter that never wraps) and each wheel's tick direction (+1 when the count grows as the wheel
drives the robot forward, −1 for an encoder mounted mirrored). The time column is read by
:mod:`._time` (a clock in s, ms, µs or ns, or a counter of cycles of a stated period).

The odometry is integrated exactly over each step (:func:`jou_lib.importers.arcs.integrate_arcs`):
between two readings the wheels turn at constant rates, so the base drives an arc. Without a
modulus a jump of half a 16- or 32-bit counter's range between two readings is refused as a wrap
the options did not mention.

Pure functions (:func:`wheel_increments`, :func:`ticks_odometry`) are separate from the reader
(:func:`read_ticks_csv`) and the importer (:func:`import_ticks`), which writes a bag with the
odometry (``/odom``, nav_msgs/Odometry) and optionally a motion-capture or TUM reference.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import JouError
from ..io.common import read_text
from ._csvtable import find_header
from ._time import TimeBasis, column_stamps, parse_decimal
from .arcs import odometry_table
from .kobuki import unwrap_ticks
from .reference import ImportResult, ReferenceSource, write_import

__all__ = [
    "ODOM_TOPIC",
    "WheelEncoders",
    "parse_wrap",
    "TickLog",
    "read_ticks_csv",
    "wheel_increments",
    "ticks_odometry",
    "import_ticks",
]

#: The topic of the wheel odometry in the bags of :func:`import_ticks` (the odometry under test).
ODOM_TOPIC = "/odom"


@dataclass(frozen=True)
class WheelEncoders:
    """A differential drive's encoders and geometry.

    Attributes
    ----------
    ticks_per_rev : float
        Encoder ticks per wheel revolution (after any gearing: per turn of the wheel).
    radius_left_m, radius_right_m : float
        Wheel radii (m).
    track_m : float
        Distance between the two wheels' contact points (m).
    wrap : int or None
        The counter's modulus (it counts ``0 … wrap − 1`` and then starts again, or
        ``−wrap/2 … wrap/2 − 1`` if signed); None: it never wraps.
    sign_left, sign_right : {+1, −1}
        The tick direction: +1 when the count grows as the wheel drives forward.
    """

    ticks_per_rev: float
    radius_left_m: float
    radius_right_m: float
    track_m: float
    wrap: int | None = None
    sign_left: int = 1
    sign_right: int = 1

    def __post_init__(self) -> None:
        for name in ("ticks_per_rev", "radius_left_m", "radius_right_m", "track_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise JouError(_OPTION[name], f"must be a finite number > 0, got {v!r}")
        if self.wrap is not None and (isinstance(self.wrap, bool) or not isinstance(self.wrap, int) or self.wrap < 2):
            raise JouError("--wrap", f"must be an integer >= 2 (the counter's modulus, e.g. 65536) or none, got {self.wrap!r}")
        for name in ("sign_left", "sign_right"):
            if getattr(self, name) not in (1, -1):
                raise JouError("--signs", f"each sign must be +1 or -1, got {getattr(self, name)!r}")

    @property
    def m_per_tick(self) -> tuple[float, float]:
        """Wheel travel per tick (m), left and right, with the tick direction's sign."""
        k = 2.0 * math.pi / self.ticks_per_rev
        return self.sign_left * k * self.radius_left_m, self.sign_right * k * self.radius_right_m


_OPTION = {"ticks_per_rev": "--ticks-per-rev", "radius_left_m": "--radius/--radii", "radius_right_m": "--radius/--radii", "track_m": "--track"}


def parse_wrap(text: str) -> int | None:
    """``'65536'``, ``'2^16'``, ``'2**32'`` → the modulus; ``'none'`` → None."""
    t = text.strip().lower()
    if t == "none":
        return None
    try:
        if "^" in t or "**" in t:
            base, _, exp = t.replace("**", "^").partition("^")
            v = int(base) ** int(exp)
        else:
            v = int(t)
    except ValueError:
        raise JouError("--wrap", f"expected the counter's modulus (e.g. 65536, 2^16, 2^32) or none, got {text!r}") from None
    if v < 2:
        raise JouError("--wrap", f"the modulus must be >= 2, got {v}")
    return v


@dataclass(frozen=True)
class TickLog:
    """The rows of a ticks CSV.

    Attributes
    ----------
    path : str
    stamp_ns : int64 array (n,)
    left, right : int64 arrays (n,), the raw counter readings
    lines : int64 array (n,), each row's line in the file
    notes : list of str, what was assumed or dropped
    """

    path: str
    stamp_ns: NDArray[np.int64]
    left: NDArray[np.int64]
    right: NDArray[np.int64]
    lines: NDArray[np.int64]
    notes: list[str] = field(default_factory=list)


def _int_cell(cell: str, where: str, column: str) -> int:
    t = cell.strip()
    try:
        d = parse_decimal(t)
    except ValueError:
        raise JouError(where, f"{column} is not a number ({cell!r})") from None
    if d != d.to_integral_value():
        raise JouError(where, f"{column} is not a whole number of ticks ({cell!r})")
    if not abs(d) < MAX_TICKS:
        raise JouError(where, f"{column} {cell.strip()} is beyond any counter (|ticks| < 2^62: a 64-bit counter and its differences)")
    return int(d)


#: A tick reading at or beyond this is no counter's (a 64-bit counter and the differences of two readings fit int64).
MAX_TICKS = 2**62


#: Counter widths whose wrap is recognised when no modulus is given (bits).
_WIDTHS = (16, 32)


def _check_wrap(ticks: NDArray[np.int64], rows: Sequence[str], column: str, wrap: int | None) -> None:
    """A value outside the counter's range, or a jump that only a wrap explains, is an error."""
    if wrap is not None:
        lo, hi = -(wrap // 2), wrap - 1
        bad = np.flatnonzero((ticks < lo) | (ticks > hi))
        if len(bad):
            i = int(bad[0])
            raise JouError(rows[i], f"{column} = {ticks[i]} is outside a counter that wraps at {wrap} ([{lo}, {hi}]): is --wrap right?")
        return
    lo, hi = int(ticks.min()), int(ticks.max())
    for bits in _WIDTHS:
        m = 2**bits
        if (0 <= lo and hi < m) or (-(m // 2) <= lo and hi < m // 2):
            d = np.diff(ticks)
            jump = np.flatnonzero(np.abs(d) >= m // 2)
            if len(jump):
                i = int(jump[0]) + 1
                raise JouError(
                    rows[i],
                    f"{column} jumps from {ticks[i - 1]} to {ticks[i]} ({int(d[i - 1]):+d} ticks in one step): a {bits}-bit "
                    f"counter that wraps? give --wrap {m} (or the counter's modulus)",
                )
            return


def read_ticks_csv(
    path: str | os.PathLike,
    columns: Sequence[str] = ("time", "left", "right"),
    basis: TimeBasis = TimeBasis(),
    wrap: int | None = None,
) -> TickLog:
    """Read a ticks CSV: a header line, then one row per reading.

    Rows that repeat the previous row exactly (the same time and ticks: a logger that wrote a
    reading twice) are dropped and counted; blank lines and ``#`` lines before the header are
    skipped.

    Parameters
    ----------
    path : path
    columns : (time, left, right) column names
    basis : what the time column means (:class:`._time.TimeBasis`)
    wrap : the counter's modulus, or None (a jump that looks like a wrap is then an error)

    Raises
    ------
    JouError
        ``FILE``: missing or empty, too few rows, a time unit that cannot be told;
        ``FILE:LINE``: the header lacks a column, a row with the wrong number of fields, a value
        that is not a number (ticks: not a whole number), a time not after the previous row's, a
        tick value outside the counter or a jump only a wrap explains.
    """
    where = os.fspath(path)
    tcol, lcol, rcol = columns
    text = read_text(Path(path))
    reader = csv.reader(text.splitlines())
    header, header_line = find_header(reader, where, "a ticks CSV with a header line (e.g. time,left,right)")
    missing = [c for c in columns if c not in header]
    if missing:
        raise JouError(
            f"{where}:{header_line}",
            f"ticks CSV: header lacks column(s) {', '.join(missing)} (it has {', '.join(header)}); name them with --columns TIME LEFT RIGHT",
        )
    dup = sorted({c for c in columns if header.count(c) > 1})
    if dup:
        raise JouError(f"{where}:{header_line}", f"ticks CSV: column(s) given twice: {', '.join(dup)}")
    jt, jl, jr = (header.index(c) for c in columns)
    times, left, right, lines, rows = [], [], [], [], []
    repeated = 0
    for lineno, row in enumerate(reader, start=header_line + 1):
        if not row or not any(c.strip() for c in row):
            continue
        w = f"{where}:{lineno}"
        if len(row) != len(header):
            raise JouError(w, f"ticks CSV: {len(row)} fields, the header has {len(header)}")
        try:
            t = parse_decimal(row[jt])
        except ValueError:
            raise JouError(w, f"{tcol} is not a number ({row[jt]!r})") from None
        a, b = _int_cell(row[jl], w, lcol), _int_cell(row[jr], w, rcol)
        if times and t == times[-1] and a == left[-1] and b == right[-1]:
            repeated += 1
            continue
        times.append(t)
        left.append(a)
        right.append(b)
        lines.append(lineno)
        rows.append(w)
    if len(times) < 2:
        raise JouError(where, f"ticks CSV: {len(times)} data row(s); at least 2 are needed")
    stamps, note = column_stamps(times, rows, tcol, where, basis)
    L = np.asarray(left, dtype=np.int64)
    R = np.asarray(right, dtype=np.int64)
    _check_wrap(L, rows, lcol, wrap)
    _check_wrap(R, rows, rcol, wrap)
    name = Path(where).name
    notes = [f"{name}: time: {note}"]
    if repeated:
        notes.append(f"{name}: dropped {repeated} row(s) that repeat the previous row exactly")
    notes.append(f"{name}: {len(times)} readings, counter " + (f"wrapping at {wrap}" if wrap else "taken as never wrapping (--wrap none)"))
    return TickLog(where, stamps, L, R, np.asarray(lines, dtype=np.int64), notes)


def wheel_increments(left_ticks: ArrayLike, right_ticks: ArrayLike, enc: WheelEncoders) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Driven distance and heading change of the base per interval between readings.

    ``Δs = (Δs_r + Δs_l) / 2``, ``Δθ = (Δs_r − Δs_l) / track`` with ``Δs_* = sign_* · Δticks_* ·
    2π r_* / ticks_per_rev`` (x forward, y left, θ counter-clockwise); the counts unwrapped at
    ``enc.wrap`` (:func:`jou_lib.importers.kobuki.unwrap_ticks`).

    Returns
    -------
    ds : (n − 1,) m;  dtheta : (n − 1,) rad
    """
    L = np.asarray(left_ticks, dtype=np.int64)
    R = np.asarray(right_ticks, dtype=np.int64)
    if enc.wrap is not None:
        L, R = unwrap_ticks(L, enc.wrap), unwrap_ticks(R, enc.wrap)
    kl, kr = enc.m_per_tick
    dl = np.diff(L) * kl
    dr = np.diff(R) * kr
    return 0.5 * (dr + dl), (dr - dl) / enc.track_m


def ticks_odometry(stamp_ns: ArrayLike, left_ticks: ArrayLike, right_ticks: ArrayLike, enc: WheelEncoders):
    """The wheel odometry (``nav_msgs/Odometry`` table, odom → base_link) of a ticks log."""
    ds, dth = wheel_increments(left_ticks, right_ticks, enc)
    df = odometry_table(stamp_ns, ds, dth, frame_id="odom", child_frame_id="base_link")
    df.attrs["topic"] = ODOM_TOPIC
    return df


def import_ticks(
    ticks_csv: str | os.PathLike,
    out_bag: str | os.PathLike,
    encoders: WheelEncoders,
    *,
    columns: Sequence[str] = ("time", "left", "right"),
    time_basis: TimeBasis = TimeBasis(),
    reference: ReferenceSource | None = None,
    setup_out: str | os.PathLike | None = None,
    body_in_base: Sequence[float] | None = None,
    leg_length_m: float | None = None,
    compression: str | None = None,
) -> ImportResult:
    """Convert a ticks CSV (and optionally a reference) into a ROS1 bag, and a setup file.

    Parameters
    ----------
    ticks_csv : path
    out_bag : path (``*.bag``)
    encoders : WheelEncoders
    columns : (time, left, right) column names
    time_basis : what the time column means
    reference : ReferenceSource, optional
        A motion-capture export or a TUM file, written as ``/reference/pose``
        (geometry_msgs/PoseStamped) into the same bag.
    setup_out : path, optional
        A setup (SPEC §5) for the bag; needs a reference.
    body_in_base : [x, y, yaw], optional
        The tracked body's pose in base_link for the setup (default ``auto``).
    leg_length_m : float, optional
        ``legs.length`` of the setup (default :data:`jou_lib.importers.reference.LEG_LENGTH_M`).
    compression : None, 'bz2' or 'lz4'

    Returns
    -------
    ImportResult

    Both outputs are checked before any work and written all-or-nothing
    (:mod:`._outputs`): an existing bag or setup is replaced only when both are complete.
    """
    from ._outputs import check_import_outputs

    inputs = [ticks_csv] + ([reference.path] if reference is not None else [])
    check_import_outputs(out_bag, setup_out, inputs)
    if setup_out is not None and reference is None:
        raise JouError("--setup-out", "a setup needs a reference in the bag: give --reference KIND:FILE (motive, vicon or tum)")
    log = read_ticks_csv(ticks_csv, columns, time_basis, encoders.wrap)
    notes = list(log.notes)
    ds, _ = wheel_increments(log.left, log.right, encoders)
    odom = ticks_odometry(log.stamp_ns, log.left, log.right, encoders)
    kl, kr = encoders.m_per_tick
    notes.append(
        f"{Path(ticks_csv).name}: odometry {ODOM_TOPIC}: {encoders.ticks_per_rev:g} ticks/rev, wheel radii "
        f"{encoders.radius_left_m:g} / {encoders.radius_right_m:g} m, track {encoders.track_m:g} m, "
        f"{abs(kl) * 1e3:.4g} / {abs(kr) * 1e3:.4g} mm per tick, tick signs {encoders.sign_left:+d} / {encoders.sign_right:+d}; "
        f"{float(np.sum(np.abs(ds))):.3f} m of wheel path, net {float(np.sum(ds)):+.3f} m"
    )
    return write_import(
        out_bag, odom, reference, setup_out=setup_out, body_in_base=body_in_base, leg_length_m=leg_length_m,
        compression=compression, notes=notes, source=f"jou import ticks from {Path(ticks_csv).name}", odom_input=ticks_csv,
        wheels={"track": encoders.track_m, "radii": [encoders.radius_left_m, encoders.radius_right_m],
                "ticks_per_rev": encoders.ticks_per_rev, "imported_by": "jou import ticks"},
    )  # fmt: skip
