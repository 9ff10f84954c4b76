"""``STATS.csv`` (SPEC §4): one row of group statistics per (trajectory, vx, vθ, IMU state)."""

from __future__ import annotations

import math
import os
from dataclasses import fields
from pathlib import Path

from ...errors import JouError
from ...core.statistics import COV_KEYS, GroupStats
from ..common import atomic_write, csv_line, parse_bool, parse_float, parse_int, read_csv_rows

__all__ = ["STATS_COLUMNS", "read_stats", "write_stats"]

#: Column order of ``STATS.csv`` (SPEC §4).
STATS_COLUMNS = (
    "trajectory", "vx", "vtheta", "imu_ok", "n", "n_outliers", "d0",
    "e_x", "e_y", "e_theta",
    "c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta",
    "source",
)  # fmt: skip
_FLOATS = ("vx", "vtheta", "d0", "e_x", "e_y", "e_theta") + COV_KEYS


def read_stats(path: str | os.PathLike) -> list[GroupStats]:
    """Read a ``STATS.csv`` (SPEC §4). Errors name the file and the row.

    Lines starting with ``#`` before the header are comments (a row may start with ``#``). The header must hold every column of
    :data:`STATS_COLUMNS` (extra columns are ignored); values must be finite numbers, but the heading's four (``e_theta``, ``c_xtheta``, ``c_ytheta``,
    ``c_thetatheta``) may all be empty or NaN together: a group whose legs did not observe the heading.
    """
    path = Path(path)
    reader = read_csv_rows(path, STATS_COLUMNS, "STATS.csv")
    rows = []
    for k, rec in enumerate(reader, start=1):
        where = f"{path}: row {k}"
        if None in rec or any(v is None for v in rec.values()):
            raise JouError(where, f"expected {len(reader.fieldnames)} fields")
        try:
            kw = {c: parse_float(rec[c]) for c in _FLOATS}
            heading = ("e_theta", "c_xtheta", "c_ytheta", "c_thetatheta")  # all empty: the heading not observed
            unobserved = all(math.isnan(kw[c]) for c in heading)
            bad = [c for c, v in kw.items() if not math.isfinite(v) and not (unobserved and c in heading)]
            if bad:
                raise ValueError(f"{bad[0]} is not finite ({rec[bad[0]]})")
            kw["n"] = parse_int(rec["n"])
            kw["n_outliers"] = parse_int(rec["n_outliers"])
            kw["imu_ok"] = parse_bool(rec["imu_ok"])
        except ValueError as err:
            raise JouError(where, str(err)) from None
        if kw["n"] < 0 or kw["n_outliers"] < 0 or kw["d0"] <= 0:
            raise JouError(where, "n and n_outliers must be ≥ 0 and d0 > 0")
        rows.append(GroupStats(trajectory=rec["trajectory"].strip(), source=rec["source"].strip(), **kw))
    if not rows:
        raise JouError(str(path), "no data rows")
    return rows


def write_stats(rows: list[GroupStats], path: str | os.PathLike) -> None:
    """Write groups as ``STATS.csv`` atomically (columns of :data:`STATS_COLUMNS`, ``%.9g`` floats)."""
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(csv_line(STATS_COLUMNS))
        for r in rows:
            vals = []
            for f in fields(GroupStats):
                v = getattr(r, f.name)
                if isinstance(v, bool):
                    vals.append("true" if v else "false")
                elif isinstance(v, float):
                    vals.append(f"{v:.9g}")
                else:
                    vals.append(str(v))
            fh.write(csv_line(vals))
