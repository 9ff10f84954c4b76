"""Statistics of leg errors per group (eqs. 4.55–4.56) and the ``STATS.csv`` file (SPEC §4).

A *group* is one (trajectory, vx, vθ, IMU state): the legs driven with the same commanded
velocities and the same IMU initialisation. Its statistics are the mean error vector µe and
the centred covariance Σe of the leg errors ``e = [e_x, e_y, e_θ]``.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._io import atomic_write, parse_bool, read_csv_rows
from .errors import JouError

__all__ = [
    "STATS_COLUMNS",
    "COV_KEYS",
    "GroupStats",
    "mean_and_covariance",
    "cov_to_vec",
    "vec_to_cov",
    "read_stats",
    "write_stats",
]

#: Column order of ``STATS.csv`` (SPEC §4).
STATS_COLUMNS = (
    "trajectory", "vx", "vtheta", "imu_ok", "n", "n_outliers", "d0",
    "e_x", "e_y", "e_theta",
    "c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta",
    "source",
)  # fmt: skip

#: The six distinct entries of Σ in the order m1 … m6 of eq. (4.59).
COV_KEYS = ("c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta")
_FLOATS = ("vx", "vtheta", "d0", "e_x", "e_y", "e_theta") + COV_KEYS


@dataclass(frozen=True)
class GroupStats:
    """One row of ``STATS.csv``: the statistics of one group of legs. SI units throughout."""

    trajectory: str
    vx: float  # m/s, commanded
    vtheta: float  # rad/s, commanded
    imu_ok: bool
    n: int  # legs used
    n_outliers: int  # legs removed as outliers
    d0: float  # m, leg length
    e_x: float  # m
    e_y: float  # m
    e_theta: float  # rad
    c_xx: float  # m²
    c_xy: float  # m²
    c_xtheta: float  # m·rad
    c_yy: float  # m²
    c_ytheta: float  # m·rad
    c_thetatheta: float  # rad²
    source: str = ""

    @property
    def mean(self) -> NDArray[np.float64]:
        """µe = [e_x, e_y, e_θ]."""
        return np.array([self.e_x, self.e_y, self.e_theta])

    @property
    def cov(self) -> NDArray[np.float64]:
        """Σe as a symmetric 3 × 3 matrix, eq. (4.59)."""
        return vec_to_cov([getattr(self, k) for k in COV_KEYS])

    @property
    def b_row(self) -> NDArray[np.float64]:
        """The row ``r_B(µe, Σe) = [e_x e_y e_θ m1 … m6]`` of eq. (4.61)."""
        return np.concatenate([self.mean, [getattr(self, k) for k in COV_KEYS]])


def mean_and_covariance(errors: ArrayLike, ddof: int = 1) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean error vector and centred covariance of a group of legs, eqs. (4.55)–(4.56).

    (4.56) is printed as the uncentred product ``(1/n) Σ eᵀe``; the thesis's published values
    (Σ ≈ 1e-5 with means ≈ 5e-2) can only be centred covariances, so the centred one is
    computed: ``Σe = 1/(n − ddof) Σ (e − µe)(e − µe)ᵀ``. The default ``ddof=1`` is the unbiased
    sample covariance (as ``numpy.cov``); ``ddof=0`` gives the 1/n normalisation of (4.56).

    Parameters
    ----------
    errors : array, shape (n, 3)
        Leg errors ``[e_x, e_y, e_θ]`` (m, m, rad).

    Returns
    -------
    mu : ndarray, shape (3,)
    sigma : ndarray, shape (3, 3)
    """
    e = np.asarray(errors, dtype=float)
    if e.ndim != 2 or e.shape[1] != 3:
        raise ValueError(f"errors must have shape (n, 3), got {e.shape}")
    n = e.shape[0]
    if n - ddof < 1:
        raise ValueError(f"{n} legs are too few for a covariance (need at least {ddof + 1})")
    mu = e.mean(axis=0)  # (4.55)
    d = e - mu
    return mu, d.T @ d / (n - ddof)  # (4.56), centred


def cov_to_vec(sigma: ArrayLike) -> NDArray[np.float64]:
    """Upper triangle ``[m1 … m6]`` of a symmetric 3 × 3 matrix, eq. (4.59); works on stacks."""
    S = np.asarray(sigma, dtype=float)
    i, j = np.triu_indices(3)
    return S[..., i, j]


def vec_to_cov(m: ArrayLike) -> NDArray[np.float64]:
    """Symmetric 3 × 3 matrix from ``[m1 … m6]``, eq. (4.59); works on stacks (..., 6)."""
    m = np.asarray(m, dtype=float)
    S = np.empty(m.shape[:-1] + (3, 3))
    i, j = np.triu_indices(3)
    S[..., i, j] = m
    S[..., j, i] = m
    return S


def read_stats(path: str | os.PathLike) -> list[GroupStats]:
    """Read a ``STATS.csv`` (SPEC §4). Errors name the file and the row.

    Lines starting with ``#`` are comments. The header must hold every column of
    :data:`STATS_COLUMNS` (extra columns are ignored); values must be finite numbers.
    """
    path = Path(path)
    reader = read_csv_rows(path, STATS_COLUMNS, "STATS.csv")
    rows = []
    for k, rec in enumerate(reader, start=1):
        where = f"{path}: row {k}"
        if None in rec or any(v is None for v in rec.values()):
            raise JouError(where, f"expected {len(reader.fieldnames)} fields")
        try:
            kw = {c: float(rec[c]) for c in _FLOATS}
            bad = [c for c, v in kw.items() if not math.isfinite(v)]
            if bad:
                raise ValueError(f"{bad[0]} is not finite ({rec[bad[0]]})")
            kw["n"] = int(rec["n"])
            kw["n_outliers"] = int(rec["n_outliers"])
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
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(STATS_COLUMNS)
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
            w.writerow(vals)
