"""Geodetic positions (WGS 84 latitude, longitude, ellipsoidal height) to a local east-north-up
tangent plane and back, and a robust flag for fixes that jump.

Pure math on numpy arrays; the conversions are pymap3d's (``geodetic2enu``, ``enu2geodetic``:
exact, through geocentric coordinates, no map projection), imported when first used so that
importing this module costs nothing.

The tangent plane's origin is the setup's or the first valid fix; a fix farther from it than
:data:`MAX_ORIGIN_DISTANCE_M` is refused (a fix topic of another place or another run, or
latitude and longitude swapped), as are latitudes outside [-90, 90] deg and longitudes outside
[-180, 180] deg.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import JouError

__all__ = [
    "MAX_ORIGIN_DISTANCE_M",
    "Origin",
    "check_latlon",
    "enu_to_geodetic",
    "first_origin",
    "geodetic_to_enu",
    "step_outliers",
]

#: A fix farther than this from the tangent plane's origin (m) is refused: a robot's run stays
#: within a few km, and at 100 km the plane departs from the ellipsoid by ~800 m.
MAX_ORIGIN_DISTANCE_M = 100_000.0


class Origin(NamedTuple):
    """The origin of a local east-north-up tangent plane (WGS 84)."""

    lat_deg: float
    lon_deg: float
    h_m: float  # ellipsoidal height


def check_latlon(lat_deg: ArrayLike, lon_deg: ArrayLike, where: str) -> None:
    """Raise :class:`JouError` (at ``where``) naming the first latitude outside [-90, 90] deg or
    longitude outside [-180, 180] deg (NaN passes: it is a missing fix, filtered elsewhere)."""
    lat, lon = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
    for name, v, limit in (("latitude", lat, 90.0), ("longitude", lon, 180.0)):
        bad = np.flatnonzero(np.abs(v) > limit)
        if len(bad):
            i = int(bad[0])
            raise JouError(where, f"fix {i}: {name} {float(v.flat[i])!r} deg is outside [-{limit:g}, {limit:g}] "
                                  f"({len(bad)} of {v.size} fixes; latitude and longitude swapped?)")  # fmt: skip


def first_origin(lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike, where: str) -> Origin:
    """The first fix whose three coordinates are finite, as an :class:`Origin`."""
    lat, lon, h = (np.asarray(v, float) for v in (lat_deg, lon_deg, h_m))
    ok = np.flatnonzero(np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h))
    if not len(ok):
        raise JouError(where, "no fix with finite latitude, longitude and altitude")
    i = int(ok[0])
    return Origin(float(lat[i]), float(lon[i]), float(h[i]))


def geodetic_to_enu(
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    h_m: ArrayLike,
    origin: Origin | None = None,
    where: str = "positions",
    max_distance_m: float = MAX_ORIGIN_DISTANCE_M,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], Origin]:
    """WGS 84 geodetic coordinates → east, north, up (m) in the tangent plane at ``origin``.

    Parameters
    ----------
    lat_deg, lon_deg, h_m : array_like, shape (n,)
        Latitude and longitude (deg), ellipsoidal height (m). NaN rows give NaN.
    origin : Origin or None
        The plane's origin; None: the first finite fix (:func:`first_origin`).
    where : str
        The place named in errors (a bag and topic).
    max_distance_m : float
        Fixes farther than this from the origin (straight-line) are refused.

    Returns
    -------
    east_m, north_m, up_m : ndarray, shape (n,)
    origin : Origin
        The origin used.

    Raises
    ------
    JouError
        A latitude or longitude out of range, an origin out of range, or a fix farther than
        ``max_distance_m`` from the origin (one line: which fix, how far).
    """
    import pymap3d  # here: `jou` start-up does not pay for it

    lat, lon, h = (np.atleast_1d(np.asarray(v, float)) for v in (lat_deg, lon_deg, h_m))
    check_latlon(lat, lon, where)
    o = first_origin(lat, lon, h, where) if origin is None else Origin(*map(float, origin))
    check_latlon(o.lat_deg, o.lon_deg, f"{where}: origin")
    e, n, u = (np.asarray(v, float) for v in pymap3d.geodetic2enu(lat, lon, h, o.lat_deg, o.lon_deg, o.h_m))
    dist = np.sqrt(e**2 + n**2 + u**2)
    far = np.flatnonzero(dist > max_distance_m)
    if len(far):
        i = int(far[0])
        raise JouError(where, f"fix {i} ({lat[i]:.6f}, {lon[i]:.6f}) is {dist[i] / 1000:.0f} km from the origin "
                              f"({o.lat_deg:.6f}, {o.lon_deg:.6f}), farther than {max_distance_m / 1000:g} km "
                              f"({len(far)} of {len(dist)} fixes): a fix topic of another place or run?")  # fmt: skip
    return e, n, u, o


def enu_to_geodetic(
    east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike, origin: Origin
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """East, north, up (m) in the tangent plane at ``origin`` → latitude, longitude (deg) and
    ellipsoidal height (m): the inverse of :func:`geodetic_to_enu`."""
    import pymap3d

    e, n, u = (np.atleast_1d(np.asarray(v, float)) for v in (east_m, north_m, up_m))
    lat, lon, h = pymap3d.enu2geodetic(e, n, u, origin.lat_deg, origin.lon_deg, origin.h_m)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)


def step_outliers(
    east_m: ArrayLike, north_m: ArrayLike, factor: float = 10.0, floor_m: float = 0.05, t_ns: ArrayLike | None = None
) -> NDArray[np.bool_]:
    """Fixes that jump: a robust flag on the steps between consecutive fixes.

    A step is large when it exceeds ``factor`` × the median step (at least ``floor_m``, so a
    robot standing still, whose median step is the noise, does not flag every wobble); with the
    fixes' times ``t_ns``, × the median step per median interval times the step's own interval, so
    that the step across a stretch without fixes (the robot drove on) is not taken for a jump. A fix
    between two large steps is a spike (out and back); a large step alone is a shift, and the
    fix after it is flagged (what follows it may be right: the caller reports it, not this
    function).

    Parameters
    ----------
    east_m, north_m : array_like, shape (n,)
        Positions in order of time (finite).
    factor : float
    floor_m : float

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    e, n = np.asarray(east_m, float), np.asarray(north_m, float)
    flags = np.zeros(len(e), bool)
    if len(e) < 3:
        return flags
    step = np.hypot(np.diff(e), np.diff(n))
    if t_ns is None:
        big = step > factor * max(float(np.median(step)), floor_m)
    else:
        dt = np.diff(np.asarray(t_ns, np.int64)).astype(float)
        med_dt = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 1.0
        span = np.maximum(dt / med_dt, 1.0)  # intervals of the usual length the step spans
        big = step > factor * np.maximum(float(np.median(step)) * span, floor_m)
    spike = big[:-1] & big[1:]  # fix i + 1 between steps i and i + 1
    flags[1:-1] |= spike
    lone = big.copy()
    lone[:-1] &= ~spike
    lone[1:] &= ~spike
    flags[1:] |= lone
    return flags
