"""``LEGS.csv``: one row per leg (written by ``jou extract``, read by ``jou stats``)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..baglist import SIDES
from ...errors import JouError
from ..common import atomic_write, csv_line, parse_bool, parse_float, parse_int, read_csv_rows

__all__ = ["LEG_COLUMNS", "write_legs", "read_legs"]

#: Column order of ``LEGS.csv``. Units: m, rad, m/s, rad/s, int ns. ``vive_*`` are empty (NaN) without
#: a Vive, ``raw_*`` and ``raw_e_*`` without a raw odometry in the setup; ``side`` is empty without a
#: triplet reference (or when the triplets cannot tell the side), ``baglist`` for a bag given
#: directly; ``loop`` is 0 outside the thesis's loops (triplets and events). ``d0`` is the setup's leg
#: length, which the statistics refer to (``jou stats`` takes it from here). ``session`` names the
#: session of the leg's bag (:mod:`jou_lib.pipeline.inputs`: its folder, baglist, or the setup's rule).
LEG_COLUMNS = (
    "trajectory", "side", "baglist", "bag", "leg", "loop", "direction",
    "t_start_ns", "t_end_ns", "vx", "vtheta", "imu_ok", "distance", "d0",
    "filt_x", "filt_y", "filt_theta",
    "raw_x", "raw_y", "raw_theta",
    "vive_x", "vive_y", "vive_theta",
    "ref_x", "ref_y", "ref_theta",
    "e_x", "e_y", "e_theta",
    "raw_e_x", "raw_e_y", "raw_e_theta",
    "session",
)  # fmt: skip
_STR_COLUMNS = ("trajectory", "side", "baglist", "bag", "direction", "session")
_INT_COLUMNS = ("leg", "loop", "t_start_ns", "t_end_ns")
_NAN_OK = ("vive_x", "vive_y", "vive_theta", "raw_x", "raw_y", "raw_theta", "raw_e_x", "raw_e_y", "raw_e_theta",
           "e_theta")  # e_theta: empty where a position reference does not observe the heading
#: Columns a LEGS.csv of an older jou may lack (read as NaN: ``jou stats`` then needs ``--d0``; the
#: session as empty).
_OPTIONAL = ("d0", "session")
_FLOAT_COLUMNS = tuple(c for c in LEG_COLUMNS if c not in _STR_COLUMNS + _INT_COLUMNS + ("imu_ok",))


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return "" if math.isnan(v) else repr(float(v))
    return str(v)


def write_legs(df: pd.DataFrame, path: str | os.PathLike) -> None:
    """Write legs as ``LEGS.csv`` atomically: columns :data:`LEG_COLUMNS`, floats in full
    precision (round-trip exact), ``imu_ok`` true/false, NaN as an empty field."""
    missing = [c for c in LEG_COLUMNS if c not in df.columns]
    if missing:
        raise JouError(str(path), f"legs lack the column(s) {', '.join(missing)}")
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(csv_line(LEG_COLUMNS))
        for rec in df[list(LEG_COLUMNS)].itertuples(index=False):
            fh.write(csv_line(_fmt(v) for v in rec))


def read_legs(path: str | os.PathLike) -> pd.DataFrame:
    """Read a ``LEGS.csv`` written by :func:`write_legs`. Errors name the file and the row.

    Lines starting with ``#`` before the header are comments (a row may start with ``#``: a
    trajectory title); fields may be quoted (commas, quotes, newlines); the header must hold every
    column of :data:`LEG_COLUMNS` (extra columns are kept) but ``d0`` (NaN when absent) and ``session``
    (empty when absent). Numbers must
    be finite except ``vive_*``, ``raw_*`` and ``raw_e_*`` (empty or NaN without a Vive or a raw
    odometry) and ``e_theta`` (empty where a position reference does not observe the heading). ``df.attrs['source_files']`` holds the file name.
    """
    path = Path(path)
    reader = read_csv_rows(path, [c for c in LEG_COLUMNS if c not in _OPTIONAL], "LEGS.csv")
    names = list(reader.fieldnames or [])
    absent = [c for c in _OPTIONAL if c not in names]
    rows = []
    for k, rec in enumerate(reader, start=1):
        where = f"{path}: row {k}"
        if None in rec or any(v is None for v in rec.values()):
            raise JouError(where, f"expected {len(names)} fields")
        out = dict(rec)
        try:
            for c in _INT_COLUMNS:
                out[c] = parse_int(rec[c])
                if not -(2**63) <= out[c] < 2**63:
                    raise ValueError(f"{c} = {rec[c].strip()} does not fit a 64-bit integer (stamps are int64 ns)")
            for c in _FLOAT_COLUMNS:
                if c in absent:
                    out[c] = float("nan")
                    continue
                s = rec[c].strip()
                v = float("nan") if (s == "" and c in _NAN_OK) else parse_float(s)
                if not math.isfinite(v) and not (c in _NAN_OK and math.isnan(v)):
                    raise ValueError(f"{c} is not finite ({rec[c]!r})")
                out[c] = v
            out["imu_ok"] = parse_bool(rec["imu_ok"])
        except ValueError as err:
            raise JouError(where, str(err)) from None
        if out["side"] not in SIDES + ("",):
            raise JouError(where, f"side must be LEFT, RIGHT or empty, got {out['side']!r}")
        if not (math.isnan(out["d0"]) or out["d0"] > 0):
            raise JouError(where, f"d0 must be > 0, got {rec['d0']!r}")
        if out["direction"] not in ("forward", "backward"):
            raise JouError(where, f"direction must be forward or backward, got {out['direction']!r}")
        rows.append(out)
    if not rows:
        raise JouError(str(path), "no data rows")
    for c in absent:
        if c in _STR_COLUMNS:
            for r in rows:
                r[c] = ""
    df = pd.DataFrame(rows, columns=names + absent)
    df = df.astype({c: "int64" for c in _INT_COLUMNS} | {c: float for c in _FLOAT_COLUMNS} | {"imu_ok": bool})
    df.attrs["source_files"] = [path.name]
    return df


