"""jou_lib.core.geodesy: geodetic ↔ local ENU against pyproj (an independent implementation) and
the closed form of the ellipsoid's radii of curvature; refusals; the jump flag on synthetic tracks."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.core import geodesy
from jou_lib.errors import JouError

A_M, F = 6378137.0, 1 / 298.257223563  # WGS 84
E2 = F * (2 - F)
ORIGIN = geodesy.Origin(47.3769, 8.5417, 450.0)


def _random_fixes(rng: np.random.Generator, n: int, radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lat = ORIGIN.lat_deg + rng.uniform(-1, 1, n) * radius_m / 111_000
    lon = ORIGIN.lon_deg + rng.uniform(-1, 1, n) * radius_m / 75_000
    return lat, lon, ORIGIN.h_m + rng.uniform(-50, 50, n)


def test_round_trip_to_1e_9_deg() -> None:
    lat, lon, h = _random_fixes(np.random.default_rng(1), 500, 20_000)
    e, n, u, o = geodesy.geodetic_to_enu(lat, lon, h, ORIGIN)
    back = geodesy.enu_to_geodetic(e, n, u, o)
    assert np.max(np.abs(back[0] - lat)) < 1e-9 and np.max(np.abs(back[1] - lon)) < 1e-9
    assert np.max(np.abs(back[2] - h)) < 1e-6


def test_agrees_with_pyproj_topocentric() -> None:
    from pyproj import Transformer

    lat, lon, h = _random_fixes(np.random.default_rng(2), 200, 5_000)
    e, n, u, _ = geodesy.geodetic_to_enu(lat, lon, h, ORIGIN)
    tr = Transformer.from_pipeline("+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric "
                                   f"+ellps=WGS84 +lat_0={ORIGIN.lat_deg} +lon_0={ORIGIN.lon_deg} +h_0={ORIGIN.h_m}")
    pe, pn, pu = tr.transform(lon, lat, h)
    np.testing.assert_allclose(np.c_[e, n, u], np.c_[pe, pn, pu], rtol=0, atol=1e-6)


@pytest.mark.parametrize("d_m", [10.0, 300.0, 1000.0])
def test_small_offsets_against_the_radii_of_curvature(d_m: float) -> None:
    """A pure east (north) offset of d at the origin's height is (N + h) cos φ Δλ ((M + h) Δφ) to
    1e-6 relative at 1 km: N, M the prime-vertical and meridional radii of curvature."""
    phi = np.radians(ORIGIN.lat_deg)
    w = np.sqrt(1 - E2 * np.sin(phi) ** 2)
    N, M = A_M / w, A_M * (1 - E2) / w**3
    dlon = np.degrees(d_m / ((N + ORIGIN.h_m) * np.cos(phi)))
    dlat = np.degrees(d_m / (M + ORIGIN.h_m))
    e, n, _, _ = geodesy.geodetic_to_enu([ORIGIN.lat_deg, ORIGIN.lat_deg + dlat], [ORIGIN.lon_deg + dlon, ORIGIN.lon_deg],
                                         [ORIGIN.h_m] * 2, ORIGIN)  # fmt: skip
    assert abs(e[0] - d_m) < 1e-6 * d_m and abs(n[1] - d_m) < 1e-6 * d_m
    assert abs(n[0]) < 1e-4 * d_m and abs(e[1]) < 1e-9 * d_m  # the parallel curves north, the meridian does not


def test_origin_defaults_to_the_first_finite_fix() -> None:
    e, n, u, o = geodesy.geodetic_to_enu([np.nan, 47.0, 47.001], [8.0, 8.0, 8.0], [1.0, 2.0, 2.0])
    assert o == geodesy.Origin(47.0, 8.0, 2.0)
    assert np.isnan(e[0]) and e[1] == pytest.approx(0, abs=1e-9) and n[2] == pytest.approx(111.2, abs=0.5)


@pytest.mark.parametrize(("lat", "lon", "words"), [
    ([47.0, 91.0], [8.0, 8.0], "fix 1: latitude 91.0 deg is outside [-90, 90]"),
    ([47.0, 47.0], [8.0, -180.5], "fix 1: longitude -180.5 deg is outside [-180, 180]"),
    ([47.0, 8.0], [8.0, 47.0], "fix 1 (8.000000, 47.000000) is"),  # swapped mid-run: thousands of km away
])  # fmt: skip
def test_refuses_out_of_range_and_swapped(lat: list[float], lon: list[float], words: str) -> None:
    with pytest.raises(JouError) as err:
        geodesy.geodetic_to_enu(lat, lon, [0.0, 0.0], where="run.bag: /fix")
    assert err.value.where == "run.bag: /fix" and words in str(err.value) and "\n" not in str(err.value)


def test_refuses_an_origin_1000_km_away() -> None:
    with pytest.raises(JouError, match=r"fix 0 .* is 10\d\d km from the origin .* farther than 100 km"):
        geodesy.geodetic_to_enu([47.0], [8.0], [400.0], geodesy.Origin(56.0, 8.0, 0.0), where="run.bag: /fix")
    e, _, _, _ = geodesy.geodetic_to_enu([47.0], [8.0], [400.0], geodesy.Origin(47.5, 8.0, 0.0))  # 56 km: accepted
    assert np.isfinite(e).all()


def _track(rng: np.random.Generator, n: int = 300, speed_m_s: float = 1.0, noise_m: float = 0.015):
    t = np.arange(n) / 10.0  # 10 Hz
    return speed_m_s * t + rng.normal(0, noise_m, n), 0.2 * np.sin(t) + rng.normal(0, noise_m, n)


def test_jump_flags_a_50_m_spike_and_a_shift_only() -> None:
    rng = np.random.default_rng(3)
    e, n = _track(rng)
    assert not geodesy.step_outliers(e, n).any()
    e[120] += 50.0  # a spike: out and back
    n[200:] += 50.0  # a shift: the track continues 50 m off
    assert np.flatnonzero(geodesy.step_outliers(e, n)).tolist() == [120, 200]


def test_standing_still_flags_nothing() -> None:
    e, n = _track(np.random.default_rng(4), speed_m_s=0.0)
    assert not geodesy.step_outliers(e, n).any()


def test_a_stretch_without_fixes_is_no_jump_when_the_times_are_given() -> None:
    """A robot at 0.4 m/s, 10 Hz fixes, 4 s without any: the step across the stretch (1.6 m) is the
    driving, not a jump, once the fixes' times are given; a 50 m spike is flagged either way."""
    t = np.arange(200) * 100_000_000
    keep = (t < 8_000_000_000) | (t >= 12_000_000_000)
    t = t[keep]
    e = 0.04 * np.arange(200)[keep]
    n = np.zeros_like(e)
    n[150] += 50.0
    from jou_lib.core.geodesy import step_outliers

    without, with_times = step_outliers(e, n), step_outliers(e, n, t_ns=t)
    gap = int(np.flatnonzero(np.diff(t) > 100_000_000)[0]) + 1
    assert without[gap] and not with_times[gap]
    assert with_times[150] and without[150] and with_times.sum() == 1
