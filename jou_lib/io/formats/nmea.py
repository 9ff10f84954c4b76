"""NMEA 0183 GGA sentences (as ``nmea_navsat_driver`` records them in ``nmea_msgs/Sentence``) →
positions, filtered by fix quality, with counts of what was dropped and why.

A GGA sentence is ``$--GGA,hhmmss.ss,ddmm.mmmm,N,dddmm.mmmm,E,q,sats,hdop,alt,M,sep,M,age,station*hh``:
the UTC time of day, latitude and longitude in degrees and decimal minutes with their hemispheres,
the fix quality ``q`` (:data:`QUALITY`), the satellites used, the horizontal dilution of precision,
the altitude above mean sea level and the geoid separation (their sum is the ellipsoidal height,
what NavSatFix's ``altitude`` holds), and ``hh``, the XOR of the characters between ``$`` and ``*``
in hexadecimal.

A message may hold part of a sentence (the rest in the next message) or several sentences (two
``$``): :func:`sentences` reassembles them. :func:`gga_positions` parses a table of such messages
(the reader's ``nmea_msgs/msg/Sentence`` table: ``stamp_ns``, ``time_ns``, ``sentence``).
"""

from __future__ import annotations

import re
from collections import Counter
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["QUALITY", "Gga", "GnssPositions", "gga_positions", "nmea_checksum_ok", "parse_gga", "sentences"]

#: GGA fix quality → its name (NMEA 0183 4.x).
QUALITY = {0: "no fix", 1: "GPS", 2: "DGPS", 3: "PPS", 4: "RTK fixed", 5: "RTK float", 6: "dead reckoning",
           7: "manual", 8: "simulation"}  # fmt: skip

_NS = 1_000_000_000
_DAY_NS = 86_400 * _NS
_CHECKSUM = re.compile(r"\*([0-9A-Fa-f]{2})$")


def nmea_checksum_ok(sentence: str) -> bool:
    """Whether ``$body*hh`` carries the checksum of its body (XOR of the body's bytes)."""
    m = _CHECKSUM.search(sentence)
    if not sentence.startswith("$") or m is None:
        return False
    x = 0
    for b in sentence[1 : m.start()].encode("ascii", "replace"):
        x ^= b
    return x == int(m.group(1), 16)


class _Piece(NamedTuple):
    text: str
    stamp_ns: int  # of the message where the sentence began
    time_ns: int


def sentences(
    texts: list[str], stamps_ns: list[int], times_ns: list[int]
) -> tuple[list[_Piece], Counter[str]]:
    """Whole sentences from messages that may hold part of one or several (two ``$``).

    A sentence is complete when it ends with ``*hh``; text that does not begin with ``$``
    continues the sentence of the previous message. A sentence keeps the stamps of the message
    where it began. Returns the sentences and the counts of what could not be completed
    (``'incomplete'``: cut off by a new ``$`` or the end; ``'fragment'``: text with no sentence
    to continue).
    """
    out: list[_Piece] = []
    dropped: Counter[str] = Counter()
    pending: _Piece | None = None
    for text, st, t in zip(texts, stamps_ns, times_ns, strict=True):
        head, *rest = str(text).split("$")
        head = head.strip()
        if head:
            if pending is None:
                dropped["fragment"] += 1
            else:
                pending = pending._replace(text=pending.text + head)
                if _CHECKSUM.search(pending.text):
                    out.append(pending)
                    pending = None
        for piece in rest:
            if pending is not None:
                dropped["incomplete"] += 1
            pending = _Piece("$" + piece.strip(), int(st), int(t))
            if _CHECKSUM.search(pending.text):
                out.append(pending)
                pending = None
        if pending is not None and _CHECKSUM.search(pending.text):
            out.append(pending)
            pending = None
    if pending is not None:
        dropped["incomplete"] += 1
    return out, dropped


class Gga(NamedTuple):
    """One parsed GGA sentence (NaN where the sentence leaves a field empty)."""

    utc_s: float  # time of day, s since 00:00 UTC
    lat_deg: float
    lon_deg: float
    quality: int
    satellites: int
    hdop: float
    altitude_m: float  # ellipsoidal: altitude above mean sea level + geoid separation


def _float(s: str) -> float:
    return float(s) if s else float("nan")


def _angle(value: str, hemisphere: str, degree_digits: int, limit: float) -> float:
    """``ddmm.mmmm`` (``dddmm.mmmm``) with its hemisphere → signed degrees; ValueError if bad."""
    if not value:
        return float("nan")
    if hemisphere not in ("NS" if degree_digits == 2 else "EW") or len(value.split(".")[0]) != degree_digits + 2:
        raise ValueError(value)
    deg, minutes = int(value[:degree_digits]), float(value[degree_digits:])
    angle = deg + minutes / 60.0
    if minutes >= 60.0 or angle > limit:
        raise ValueError(value)
    return -angle if hemisphere in "SW" else angle


def parse_gga(sentence: str) -> Gga | None:
    """A GGA sentence's fields (None: not a GGA sentence). Raises ValueError when malformed
    (fields missing or not numbers, minutes ≥ 60, a latitude beyond 90 deg or a longitude beyond
    180 deg, a hemisphere other than N/S, E/W). The checksum is not checked here."""
    body = sentence[1:].split("*")[0]
    f = body.split(",")
    if len(f[0]) != 5 or not f[0].endswith("GGA"):
        return None
    if len(f) < 15:
        raise ValueError("fields missing")
    hhmmss = f[1]
    if len(hhmmss.split(".")[0]) != 6:
        raise ValueError(hhmmss)
    h, m, s = int(hhmmss[:2]), int(hhmmss[2:4]), float(hhmmss[4:])
    if h > 23 or m > 59 or s >= 61:
        raise ValueError(hhmmss)
    lat = _angle(f[2], f[3], 2, 90.0)
    lon = _angle(f[4], f[5], 3, 180.0)
    quality = int(f[6]) if f[6] else 0
    sats = int(f[7]) if f[7] else 0
    altitude = _float(f[9]) + (_float(f[11]) if f[11] else 0.0)
    return Gga(3600.0 * h + 60.0 * m + s, lat, lon, quality, sats, _float(f[8]), altitude)


def utc_ns(stamp_ns: int, utc_s: float) -> int:
    """The absolute UTC time (ns) of a sentence's time of day, its day taken from the header
    stamp: the day of ``stamp_ns``, or the one before or after when that puts the time more
    than 12 h from the stamp (a sentence of 23:59:59 stamped 00:00:01 belongs to the day before)."""
    t = stamp_ns - stamp_ns % _DAY_NS + round(utc_s * _NS)
    if t - stamp_ns > _DAY_NS // 2:
        t -= _DAY_NS
    elif stamp_ns - t > _DAY_NS // 2:
        t += _DAY_NS
    return int(t)


class GnssPositions(NamedTuple):
    """Positions from a GNSS topic and what was dropped.

    ``table``: ``stamp_ns``, ``time_ns``, ``utc_ns`` (the sentence's UTC time), ``latitude``,
    ``longitude`` (deg), ``altitude`` (ellipsoidal, m), ``quality``, ``satellites``, ``hdop``,
    ``jump`` (bool: :func:`jou_lib.core.geodesy.step_outliers`; kept, for the caller to report
    or drop). ``dropped``: reason → count.
    """

    table: pd.DataFrame
    dropped: dict[str, int]

    def summary(self) -> str:
        """One line: the fixes kept, dropped (by reason) and flagged."""
        kept = len(self.table)
        parts = ", ".join(f"{k} {reason}" for reason, k in self.dropped.items() if k)
        jumps = int(self.table["jump"].sum()) if kept else 0
        return (f"{kept} fixes kept" + (f"; dropped: {parts}" if parts else "")
                + (f"; {jumps} flagged as jumps (steps far beyond the median step)" if jumps else ""))  # fmt: skip


def gga_positions(
    sentences_table: pd.DataFrame, accept_float: bool = False, where: str = "nmea", jump_factor: float = 10.0
) -> GnssPositions:
    """The RTK positions of a table of NMEA sentences (``stamp_ns``, ``time_ns``, ``sentence``).

    Sentences are reassembled (:func:`sentences`); those with a bad checksum, other sentence
    types (RMC, GSA, …), malformed GGA and fixes of a quality not accepted are dropped and
    counted. Accepted: quality 4 (RTK fixed), and 5 (RTK float) with ``accept_float``. Fixes
    that jump (more than ``jump_factor`` × the median step) are kept and flagged in ``jump``.

    Raises
    ------
    JouError
        (at ``where``) a fix farther than 100 km from the first
        (:func:`jou_lib.core.geodesy.geodetic_to_enu`).
    """
    import pandas as pd

    df = sentences_table
    pieces, dropped = sentences(df["sentence"].tolist(), df["stamp_ns"].tolist(), df["time_ns"].tolist())
    accepted = {4, 5} if accept_float else {4}
    rows = []
    for p in pieces:
        if not nmea_checksum_ok(p.text):
            dropped["bad checksum"] += 1
            continue
        try:
            gga = parse_gga(p.text)
        except ValueError:
            dropped["malformed GGA"] += 1
            continue
        if gga is None:
            dropped["not GGA"] += 1
        elif gga.quality not in accepted:
            dropped[f"quality {gga.quality} ({QUALITY.get(gga.quality, 'unknown')})"] += 1
        elif not (np.isfinite(gga.lat_deg) and np.isfinite(gga.lon_deg) and np.isfinite(gga.altitude_m)):
            dropped["malformed GGA"] += 1
        else:
            rows.append((p.stamp_ns, p.time_ns, utc_ns(p.stamp_ns, gga.utc_s), gga.lat_deg, gga.lon_deg,
                         gga.altitude_m, gga.quality, gga.satellites, gga.hdop))  # fmt: skip
    names = ["stamp_ns", "time_ns", "utc_ns", "latitude", "longitude", "altitude", "quality", "satellites", "hdop"]
    table = pd.DataFrame(rows, columns=names).astype(
        {"stamp_ns": np.int64, "time_ns": np.int64, "utc_ns": np.int64, "latitude": float, "longitude": float,
         "altitude": float, "quality": np.int8, "satellites": np.int16, "hdop": float})  # fmt: skip
    return GnssPositions(flag_jumps(table, df, where, jump_factor), dict(dropped))


def flag_jumps(table: pd.DataFrame, source: pd.DataFrame, where: str, jump_factor: float) -> pd.DataFrame:
    """``table`` (positions kept: latitude, longitude, altitude) with a ``jump`` column — a fix a step far
    beyond the track's own (:func:`jou_lib.core.geodesy.step_outliers`), flagged, not dropped — and the
    source table's bag, topic and frame in its attrs."""
    from ...core.geodesy import geodetic_to_enu, step_outliers

    jump = np.zeros(len(table), bool)
    if len(table):
        e, n, _, _ = geodetic_to_enu(table["latitude"], table["longitude"], table["altitude"], where=where)
        jump = step_outliers(e, n, factor=jump_factor, t_ns=table["stamp_ns"].to_numpy(np.int64))
    table["jump"] = jump
    table.attrs.update({k: v for k, v in source.attrs.items() if k in ("bag", "topic", "frame_id")})
    return table
