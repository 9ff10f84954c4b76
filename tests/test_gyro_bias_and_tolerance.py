"""The standard error of an autocorrelated mean (jou_lib.core.timeseries), the gyro bias's uncertainty
(jou_lib.core.ekf.gyro_bias_uncertainty) and the one tolerance rule of "keeps distance / heading".

Oracles: AR(1) processes, whose integrated autocorrelation time (1 + φ)/(1 − φ) is known in closed
form, and the spread of the mean over many seeded replicates."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from jou_lib.core import ekf
from jou_lib.core.geometry import quaternion_from_yaw
from jou_lib.core.timeseries import autocorrelation, contiguous_segments, integrated_autocorrelation_time, mean_standard_error

T0 = 1_600_000_000 * 10**9


def _ar1(rng, n, phi, size=None):
    shape = (n,) if size is None else (size, n)
    e = rng.standard_normal(shape)
    x = np.empty(shape)
    x[..., 0] = e[..., 0] / math.sqrt(1 - phi**2)  # stationary start
    for i in range(1, n):
        x[..., i] = phi * x[..., i - 1] + e[..., i]
    return x


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.8])
def test_tau_of_ar1(phi):
    x = _ar1(np.random.default_rng(int(phi * 10) + 1), 40000, phi)
    assert integrated_autocorrelation_time(x) == pytest.approx((1 + phi) / (1 - phi), rel=0.12)


def test_autocorrelation_of_ar1_and_lag_zero():
    rho = autocorrelation(_ar1(np.random.default_rng(2), 40000, 0.6), max_lag=3)
    assert rho[0] == 1.0 and rho == pytest.approx([1, 0.6, 0.36, 0.216], abs=0.02)
    with pytest.raises(ValueError):
        autocorrelation(np.ones(10))


def test_standard_error_covers_the_spread_of_the_mean():
    """Over 1500 series of 300 AR(0.7) samples: the SE matches the SD of their means; s/√n does not."""
    X = _ar1(np.random.default_rng(3), 300, 0.7, size=1500)
    r = [mean_standard_error(x) for x in X]
    sd_of_means = X.mean(axis=1).std(ddof=1)
    assert np.mean([q.se for q in r]) == pytest.approx(sd_of_means, rel=0.12)
    assert np.mean([q.se_white for q in r]) < 0.6 * sd_of_means  # independence understates it ≈ 2.4×
    z = (X.mean(axis=1)) / np.array([q.se for q in r])
    assert 0.90 < np.mean(np.abs(z) < 1.96) < 0.97  # ≈ 95 % coverage


def test_segments_pool_within_and_not_across():
    """ρ_k pooled over the pairs within each segment about the overall mean (a direct double sum),
    and τ of many short AR(1) segments is the process's."""
    rng = np.random.default_rng(4)
    x = rng.standard_normal(23)
    lab = np.repeat([0, 1, 2], [10, 5, 8])
    d = x - x.mean()
    starts, ends = [0, 10, 15], [10, 15, 23]
    direct = [sum(d[t] * d[t + k] for a, b in zip(starts, ends) for t in range(a, b - k)) for k in range(4)]
    assert autocorrelation(x, lab, max_lag=3) == pytest.approx(np.array(direct) / direct[0], rel=1e-12)
    assert len(autocorrelation(x, lab)) == 10  # lags up to the longest segment's
    segs = _ar1(rng, 60, 0.5, size=400)  # 400 independent standstills of 60 samples
    labels = np.repeat(np.arange(400), 60)
    assert integrated_autocorrelation_time(segs.ravel(), labels) == pytest.approx(3.0, rel=0.12)
    assert mean_standard_error(segs.ravel(), labels).segments == 400
    with pytest.raises(ValueError):
        mean_standard_error(x, lab[:-1])


def test_contiguous_segments():
    assert contiguous_segments([True, True, False, True, False, False, True, True]).tolist() == [0, 0, 1, 2, 2]
    assert contiguous_segments([False, False]).tolist() == []


def _still_then_drive(bias, noise, phi, rng):
    """10 s standstill, 10 s driving, 5 s standstill: odometry at 50 Hz, a gyro at 76 Hz with AR(1) noise."""
    t_o = np.arange(0.0, 25.0, 0.02)
    moving = (t_o > 10) & (t_o < 20)
    x = np.cumsum(np.where(moving, 0.5 * 0.02, 0.0))
    q = quaternion_from_yaw(np.zeros(len(t_o)))
    z = np.zeros(len(t_o))
    odom = pd.DataFrame({"stamp_ns": T0 + np.round(t_o * 1e9).astype(np.int64), "x": x, "y": z, "z": z,
                         "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3], "vx": np.where(moving, 0.5, 0.0),
                         "vy": z, "vz": z, "wx": z, "wy": z, "wz": z})  # fmt: skip
    t_i = np.arange(0.0, 25.0, 1 / 76)
    e = _ar1(rng, len(t_i), phi) * noise * math.sqrt(1 - phi**2)
    n = len(t_i)
    imu = pd.DataFrame({"stamp_ns": T0 + np.round(t_i * 1e9).astype(np.int64), "qx": np.zeros(n), "qy": np.zeros(n),
                        "qz": np.zeros(n), "qw": np.ones(n), "wx": np.zeros(n), "wy": np.zeros(n), "wz": bias + e,
                        "ax": np.zeros(n), "ay": np.zeros(n), "az": np.full(n, 9.81)})  # fmt: skip
    return odom, imu


def test_gyro_bias_uncertainty_is_the_estimate_with_its_standard_error():
    rng = np.random.default_rng(5)
    odom, imu = _still_then_drive(2e-4, 2e-3, 0.6, rng)
    g = ekf.gyro_bias_uncertainty(imu, odom)
    b, still_s = ekf.estimate_gyro_bias(imu, odom)
    assert g.bias == b and g.still_s == pytest.approx(still_s)
    assert g.segments == 2 and 1100 < g.n < 1150  # ≈ 15 s of standstill at 76 Hz
    assert g.tau == pytest.approx(4.0, rel=0.35) and g.se == pytest.approx(g.se_white * math.sqrt(g.tau))
    assert g.rho1 == pytest.approx(0.6, abs=0.08)  # the AR(1) coefficient
    # over replicates the bias error is N(0, se²)
    z = []
    for _ in range(300):
        o, i = _still_then_drive(2e-4, 2e-3, 0.6, rng)
        r = ekf.gyro_bias_uncertainty(i, o)
        z.append((r.bias - 2e-4) / r.se)
    assert np.std(z) == pytest.approx(1.0, abs=0.15) and abs(np.mean(z)) < 0.2


def test_gyro_bias_uncertainty_needs_standstill():
    rng = np.random.default_rng(6)
    odom, imu = _still_then_drive(0.0, 1e-3, 0.0, rng)
    with pytest.raises(Exception, match="standstill"):
        ekf.gyro_bias_uncertainty(imu, odom.assign(vx=0.5, x=np.arange(len(odom)) * 0.01))


def test_one_tolerance_rule():
    assert ekf.KEEP_TOLERANCE == 0.05
    assert ekf.keeps_distance(1.034) and ekf.keeps_distance(0.951) and not ekf.keeps_distance(1.06)
    assert not ekf.keeps_distance(1.034, tol=0.02)
    e = pd.DataFrame({"length_ratio": [1.003, 2.1, 1.003], "max_heading_error": [0.45, 0.004, 0.049]},
                     index=["encoders", "imu", "ekf"])  # fmt: skip
    v = ekf.keeps_distance_and_heading(e)  # defaults: the one rule, 5 % and 0.05 rad
    assert v.keeps_distance.tolist() == [True, False, True] and v.keeps_heading.tolist() == [False, True, True]
    assert v.agrees_with_thesis.all()


def test_tolerance_range():
    ratios = {"encoders": 1.034, "ekf": 1.028, "imu": 15.06}
    lo, hi = ekf.tolerance_range({k: abs(r - 1) for k, r in ratios.items()})
    assert (lo, hi) == pytest.approx((0.034, 14.06))
    for tol in (lo, 0.05, 1.0, np.nextafter(hi, 0)):  # the same verdicts anywhere in [lo, hi)
        assert [ekf.keeps_distance(r, tol) for r in ratios.values()] == [True, True, False]
    assert not ekf.keeps_distance(1.034, np.nextafter(lo, 0))  # below lo a verdict flips
    assert ekf.keeps_distance(15.06, hi)
    assert ekf.tolerance_range([0.5, 0.7]) == (0.0, 0.5) and ekf.tolerance_range([0.01]) == (0.01, math.inf)
