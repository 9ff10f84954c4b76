"""A GNSS track as a coarse reference (real bags with sensor_msgs/NavSatFix): a local east-north-up
frame, chord windows and the comparison of each source with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ...errors import JouError
from .frames import _require, _sorted_by_stamp

__all__ = ["navsat_to_enu", "gnss_windows", "GnssComparison", "compare_with_gnss"]


# ---------------------------------------------------------------------------------------------
# a GNSS track as a coarse reference (real bags with sensor_msgs/NavSatFix)
# ---------------------------------------------------------------------------------------------


def navsat_to_enu(fix_df: pd.DataFrame, origin: tuple[float, float, float] | None = None) -> pd.DataFrame:
    """NavSatFix positions in a local east-north-up frame (m) about the first fix.

    WGS 84 geodetic (latitude, longitude in deg, ellipsoidal height in m) → geocentric → the
    topocentric frame at ``origin = (lat, lon, h)`` (default: the first valid fix), by pyproj
    (PROJ's ``cart`` and ``topocentric`` operations: exact, no map projection). Fixes with a
    negative ``status`` (no fix) or non-finite coordinates are dropped.

    Returns
    -------
    DataFrame ``stamp_ns, east, north, up`` sorted by stamp; ``attrs['origin']`` = (lat, lon, h).
    """
    from pyproj import Transformer

    _require(fix_df, ["stamp_ns", "latitude", "longitude", "altitude"], "NavSatFix table")
    df = _sorted_by_stamp(fix_df)
    lat, lon, h = (df[c].to_numpy(dtype=float) for c in ("latitude", "longitude", "altitude"))
    ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
    if "status" in df.columns:
        ok &= df["status"].to_numpy() >= 0
    if not ok.any():
        raise JouError(fix_df.attrs.get("topic") or "NavSatFix table", "no valid fix")
    lat, lon, h, stamp = lat[ok], lon[ok], h[ok], df["stamp_ns"].to_numpy(dtype=np.int64)[ok]
    lat0, lon0, h0 = (float(lat[0]), float(lon[0]), float(h[0])) if origin is None else tuple(map(float, origin))
    tr = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0={h0!r}"
    )
    e, n, u = tr.transform(lon, lat, h)
    out = pd.DataFrame({"stamp_ns": stamp, "east": np.asarray(e), "north": np.asarray(n), "up": np.asarray(u)})
    out.attrs["origin"] = (lat0, lon0, h0)
    return out


def gnss_windows(enu: pd.DataFrame, window_s: float = 20.0, min_chord_m: float = 5.0) -> pd.DataFrame:
    """Consecutive windows of a GNSS track and the chord of each: its length and direction.

    Window edges are the fixes nearest to ``t0 + k·window_s``; a window's chord is the straight
    line between its edge fixes. Windows whose chord is shorter than ``min_chord_m`` (the robot
    stood or turned on the spot: no direction) are dropped.

    Returns
    -------
    DataFrame ``start_ns, end_ns, chord`` (m) ``, course`` (rad, the chord's direction from east,
    counter-clockwise).
    """
    s = enu["stamp_ns"].to_numpy(dtype=np.int64)
    E, N = enu["east"].to_numpy(dtype=float), enu["north"].to_numpy(dtype=float)
    W = int(round(window_s * 1e9))
    edges = s[0] + W * np.arange(int((s[-1] - s[0]) // W) + 1)
    j = np.clip(np.searchsorted(s, edges), 1, len(s) - 1)
    j = np.where(np.abs(s[j - 1] - edges) <= np.abs(s[j] - edges), j - 1, j)
    j = np.unique(j)
    i0, i1 = j[:-1], j[1:]
    dE, dN = E[i1] - E[i0], N[i1] - N[i0]
    chord = np.hypot(dE, dN)
    keep = chord >= min_chord_m
    return pd.DataFrame(
        {"start_ns": s[i0][keep], "end_ns": s[i1][keep], "chord": chord[keep], "course": np.arctan2(dN, dE)[keep]}
    )


def _circmean(a: NDArray[np.float64]) -> float:
    return float(np.angle(np.mean(np.exp(1j * np.asarray(a, dtype=float)))))


@dataclass
class GnssComparison:
    """Result of :func:`compare_with_gnss`.

    Attributes
    ----------
    summary : DataFrame indexed by source: ``distance_ratio`` (Σ source chords / Σ GNSS chords),
        ``heading_offset`` (rad, the constant GNSS course − source heading), ``heading_rms`` and
        ``heading_max`` (rad, of the deviation from that offset), ``aligned_rms`` (m, position
        RMS after the least-squares rigid alignment of the source to the GNSS track), ``n_windows``.
    windows : the :func:`gnss_windows` table with, per source, ``course_<source>`` (rad, the
        direction of the source's chord over the window) and ``deviation_<source>`` (rad).
    aligned : per source, ``stamp_ns, t, east, north`` — the track rigidly aligned to the GNSS.
    """

    summary: pd.DataFrame
    windows: pd.DataFrame
    aligned: dict[str, pd.DataFrame]


def compare_with_gnss(
    tracks: dict[str, pd.DataFrame], enu: pd.DataFrame, window_s: float = 20.0, min_chord_m: float = 5.0
) -> GnssComparison:
    """Which source keeps distance and which keeps heading, against a GNSS track (coarse, ≈ 1 m).

    Each track's positions are taken at the edge stamps of the windows of :func:`gnss_windows`,
    so that its chords and the GNSS chords span the same stretches of driving (and cut the same
    corners). *Distance*: the sum of the source's chord lengths over the sum of the GNSS's — a
    chord's length does not depend on the heading. *Heading*: the direction of each of the
    source's chords against the GNSS chord's; a source that keeps heading differs from the GNSS
    by a constant (``heading_offset``: its unknown start heading in ENU), so the deviation from
    that constant measures its heading drift (plus the GNSS's own noise, the same for every
    source). *Shape*: the source's positions at the fix stamps aligned to the GNSS by the
    least-squares rigid transform of :func:`jou_lib.core.geometry.align_points` (eqs. 4.23–4.36), and
    the RMS distance left.
    """
    from ..geometry import align_points

    win = gnss_windows(enu, window_s, min_chord_m)
    fs = enu["stamp_ns"].to_numpy(dtype=np.int64)
    G = enu[["east", "north"]].to_numpy(dtype=float)
    course = win["course"].to_numpy()
    rows, aligned = {}, {}
    for name, tr in tracks.items():
        s = tr["stamp_ns"].to_numpy(dtype=np.int64)
        t = (s - s[0]) * 1e-9
        x, y = tr["x"].to_numpy(dtype=float), tr["y"].to_numpy(dtype=float)
        a = (win["start_ns"].to_numpy() - s[0]) * 1e-9
        b = (win["end_ns"].to_numpy() - s[0]) * 1e-9
        ok = (a >= t[0]) & (b <= t[-1])
        dx = np.interp(b, t, x) - np.interp(a, t, x)
        dy = np.interp(b, t, y) - np.interp(a, t, y)
        src = np.where(ok, np.arctan2(dy, dx), np.nan)
        raw = np.angle(np.exp(1j * (course[ok] - src[ok])))
        off = _circmean(raw) if ok.any() else float("nan")
        dev = np.full(len(win), np.nan)
        dev[ok] = np.angle(np.exp(1j * (raw - off)))
        win[f"course_{name}"] = src
        win[f"deviation_{name}"] = dev
        chord = np.hypot(dx, dy)
        ratio = float(chord[ok].sum() / win["chord"].to_numpy()[ok].sum()) if ok.any() else float("nan")
        tf = (fs - s[0]) * 1e-9
        fin = (tf >= t[0]) & (tf <= t[-1])
        P = np.stack([np.interp(tf[fin], t, x), np.interp(tf[fin], t, y)], axis=-1)
        R, tv = align_points(P, G[fin])
        rms = float(np.sqrt(np.mean(np.sum((P @ R.T + tv - G[fin]) ** 2, axis=1))))
        A = np.stack([x, y], axis=-1) @ R.T + tv
        aligned[name] = pd.DataFrame({"stamp_ns": s, "t": tr["t"].to_numpy(), "east": A[:, 0], "north": A[:, 1]})
        rows[name] = {
            "distance_ratio": ratio, "heading_offset": off,
            "heading_rms": float(np.sqrt(np.mean(dev[ok] ** 2))) if ok.any() else float("nan"),
            "heading_max": float(np.max(np.abs(dev[ok]))) if ok.any() else float("nan"),
            "aligned_rms": rms, "n_windows": int(ok.sum()),
        }  # fmt: skip
    summary = pd.DataFrame.from_dict(rows, orient="index")
    summary.index.name = "source"
    return GnssComparison(summary, win, aligned)
