"""A known-answer test that can fail the inference of the wheel correction (issue 29, point 6): over many
seeds, six units of unequal size whose heading drift and body yaw vary from unit to unit
(benchmarks/coverage_calibrate.py, legs built in memory). The printed 95 % interval (CR2 with
Bell–McCaffrey degrees of freedom) must hold the population's (σ, κ̄, ψ) near its nominal rate; the
same legs taken as independent must not (so the simulation's between-unit variation is one the
inference has to carry). The full table (4–30 units, every kind of interval) is the benchmark's."""

from __future__ import annotations

import math

import numpy as np

from _bench import load_benchmark


def test_the_printed_intervals_cover_the_truth_across_seeds():
    seeds = 150
    rates = load_benchmark("coverage_calibrate").coverage(6, seeds)
    mc = math.sqrt(0.95 * 0.05 / seeds)  # 1.8 points
    np.testing.assert_array_equal(rates["printed"], rates["CR2, Bell-McCaffrey"])  # the row printed is the CR2 one
    # near nominal: within 4 Monte Carlo SEs below 95 % (CR2 is unbiased only under its working model of
    # independent legs; with random drifts it runs a few points low on κ: see benchmarks/README.md)
    assert np.all(rates["printed"] >= 0.95 - 4 * mc), rates
    assert np.all(rates["printed"] <= 1.0) and rates["printed"].mean() >= 0.9, rates
    assert rates["independent legs, normal"][1] < 0.6, rates  # ignoring the units fails κ badly
