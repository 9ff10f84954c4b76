"""``sensor_msgs/NavSatFix`` tables (the bag reader's) → positions, filtered by status and
covariance, with counts of what was dropped and why (the same :class:`~.nmea.GnssPositions` as
NMEA GGA sentences give).

NavSatFix has no RTK fixed / float distinction of its own (``status`` is -1 no fix, 0 fix,
1 SBAS, 2 GBAS; drivers report RTK as 1 or 2): the covariance tells, when the driver fills it
(``covariance_type`` > 0; 0 means unknown and the covariance is ignored).
"""

from __future__ import annotations

from collections import Counter
from typing import TYPE_CHECKING

import numpy as np

from .nmea import GnssPositions, flag_jumps

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["navsat_positions"]


def navsat_positions(
    fix_table: pd.DataFrame, max_sigma_m: float | None = None, where: str = "fix", jump_factor: float = 10.0
) -> GnssPositions:
    """The fixes of a NavSatFix table, filtered.

    Dropped and counted: ``status`` < 0 (no fix); a latitude, longitude or altitude not finite;
    a covariance stated (``covariance_type`` > 0) but NaN or negative on its diagonal; with
    ``max_sigma_m``, a horizontal standard deviation (√max(cov_ee, cov_nn)) above it. Kept
    fixes that jump are flagged in ``jump`` (:func:`jou_lib.core.geodesy.step_outliers`).
    ``table``: ``stamp_ns``, ``time_ns``, ``latitude``, ``longitude``, ``altitude``, ``status``,
    ``sigma_h_m`` (NaN: unknown), ``jump``.

    Raises
    ------
    JouError
        (at ``where``) a latitude or longitude out of range, or a fix farther than 100 km from
        the first (:func:`jou_lib.core.geodesy.geodetic_to_enu`).
    """
    import pandas as pd

    from ...core.geodesy import check_latlon

    df = fix_table
    lat, lon, h = (df[c].to_numpy(float) for c in ("latitude", "longitude", "altitude"))
    check_latlon(lat, lon, where)
    dropped: Counter[str] = Counter()
    keep = np.ones(len(df), bool)

    def drop(mask: np.ndarray, reason: str) -> None:
        mask = mask & keep
        dropped[reason] += int(mask.sum())
        keep[mask] = False

    drop(df["status"].to_numpy() < 0, "status -1 (no fix)")
    drop(~(np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)), "position not finite")
    stated = df["covariance_type"].to_numpy() > 0 if "covariance_type" in df else np.zeros(len(df), bool)
    diag = np.stack([df[c].to_numpy(float) for c in ("cov_ee", "cov_nn", "cov_uu")], axis=1) if "cov_ee" in df \
        else np.full((len(df), 3), np.nan)  # fmt: skip
    drop(stated & ~np.all(np.isfinite(diag) & (diag >= 0), axis=1), "covariance NaN or negative")
    sigma = np.where(stated, np.sqrt(np.maximum(diag[:, 0], diag[:, 1])), np.nan)
    if max_sigma_m is not None:
        drop(stated & (sigma > max_sigma_m), f"sigma above {max_sigma_m:g} m")
    table = pd.DataFrame({"stamp_ns": df["stamp_ns"].to_numpy(np.int64)[keep], "time_ns": df["time_ns"].to_numpy(np.int64)[keep],
                          "latitude": lat[keep], "longitude": lon[keep], "altitude": h[keep],
                          "status": df["status"].to_numpy()[keep], "sigma_h_m": sigma[keep]})  # fmt: skip
    return GnssPositions(flag_jumps(table, df, where, jump_factor), {k: v for k, v in dropped.items() if v})
