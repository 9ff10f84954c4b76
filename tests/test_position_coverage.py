"""Stated precisions that hold for a position reference (issue 27, point 5, for ``kind: position``): on
simulated RTK runs with a known truth (benchmarks/coverage_positions.py: 1–2 cm of noise at 10 Hz, a
read latency of 30–120 ms, an antenna 0.2–0.4 m ahead of the axle and up to 0.1 m beside it, an odometry
with a distance and turning error; per seed a bag whose clock ticks with the robot's and one whose clock
runs up to ±1000 ppm off), the stated 95 % intervals of the clock offset (a given rate, and with
``clock_rate: auto``), the rate, the point in base_link and the legs' e_θ hold the truth in at least
90 % of the bags (legs), and the z-scores' rms is about 1.

Few seeds (about half a minute on one core), so the allowances are binomial and χ²: with n draws at a
true coverage of 90 %, a count below the lower 1 % point of Binomial(n, 0.9) fails; the rms of n z-scores
must lie in 0.8–1.25, or where n is too small to resolve that, in the central 99 % of what n draws of
honest precisions (rms 1) give. The benchmark prints the table over more seeds and sessions.

Before the stated precisions carried the clock's error into the point's and e_θ's and the rate's came
from the parts' scatter, these seeds gave: point x rms z 3.2 (47 % covered), e_θ 1.8 (79 %), the rate
1.5–1.9 (72–82 %)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom, chi2

from _bench import load_benchmark

SEEDS = range(24)
Z95 = 1.959964
QUANTITIES = ("clock offset", "clock offset (rate auto)", "rate", "point x", "point y", "e_theta")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    bench = load_benchmark("coverage_positions")
    setups = {"fixed": bench.setup(1.0), "auto": bench.setup("auto")}
    return bench, [bench.run_seed(seed, tmp_path_factory.mktemp(f"p{seed}"), setups) for seed in SEEDS]


def _fewest(n: int, p: float = 0.9, alpha: float = 0.01) -> int:
    """The fewest covering draws of n that a true coverage p explains at level alpha (Binomial's lower 1 % point)."""
    return int(binom.ppf(alpha, n, p))


def _rms_band(n: int) -> tuple[float, float]:
    """0.8–1.25, widened to the central 99 % of the rms of n standard normal draws where that is wider."""
    return min(0.8, math.sqrt(chi2.ppf(0.005, n) / n)), max(1.25, math.sqrt(chi2.ppf(0.995, n) / n))


def test_the_runs_are_aligned(results):
    bench, res = results
    counts = {q: len(bench.z_scores(res, q)) for q in QUANTITIES}
    # every steady bag aligns with the rate given; with the rate free a 2.5-minute run may pin its clock
    # too loosely for the legs (refused, said), but most do not
    assert counts["clock offset"] == counts["point x"] == len(SEEDS), counts
    assert counts["rate"] >= len(SEEDS), counts
    assert counts["e_theta"] >= 8 * len(SEEDS), counts


@pytest.mark.parametrize("quantity", QUANTITIES)
def test_the_stated_intervals_cover_the_truth(results, quantity):
    bench, res = results
    z = bench.z_scores(res, quantity)
    covered = int(np.sum(np.abs(z) <= Z95))
    assert covered >= _fewest(len(z)), f"{quantity}: {covered} of {len(z)} intervals hold the truth; z = {np.round(z, 2)}"


@pytest.mark.parametrize("quantity", QUANTITIES)
def test_the_z_scores_rms_is_about_one(results, quantity):
    bench, res = results
    z = bench.z_scores(res, quantity)
    lo, hi = _rms_band(len(z))
    rms = math.sqrt(float(np.mean(z**2)))
    assert lo <= rms <= hi, f"{quantity}: rms z {rms:.2f} over {len(z)}, outside {lo:.2f}–{hi:.2f}"
