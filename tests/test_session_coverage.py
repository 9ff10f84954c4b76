"""Stated precisions that hold (issue 27, point 5): on simulated sessions with a known truth
(benchmarks/coverage_sessions.py: per session a marker body and a clock rate, per bag a clock offset
and a jitter; calibration runs, steady circles both ways, straight runs), the stated 95 % intervals of
the body pose, the clock offset and the rate hold the truth in at least 90 % of the draws — per bag
aligned alone and per session aligned together.

Few seeds (a minute on one core), so the allowance is binomial: with n draws at a true coverage of
90 %, a count below the lower 1 % point of Binomial(n, 0.9) fails. The benchmark prints the full table."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom

SEEDS = range(6)
Z95 = 1.959964


def _bench():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "coverage_sessions.py"
    spec = importlib.util.spec_from_file_location("coverage_sessions", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    bench = _bench()
    setup = bench.setup()
    return [bench.run_session(seed, tmp_path_factory.mktemp(f"s{seed}"), setup) for seed in SEEDS]


def _z(results, how: str, quantity: str) -> np.ndarray:
    if how == "alone":
        rows = [row for r in results for rows in r["alone"].values() for row in rows]
    else:
        rows = [row for r in results for row in r["session"]]
    return np.array([d / s for name, d, s in rows if name == quantity])


def _allowed(n: int, p: float = 0.9, alpha: float = 0.01) -> int:
    """The fewest covering draws of n that a true coverage p explains at level alpha (lower 1 % point)."""
    return int(binom.ppf(alpha, n, p))


@pytest.mark.parametrize("how", ["alone", "session"])
@pytest.mark.parametrize("quantity", ["body x", "body y", "body yaw", "clock offset", "rate"])
def test_the_stated_intervals_cover_the_truth(results, how, quantity):
    assert all(r["session_refused"] is None for r in results), [r["session_refused"] for r in results]
    z = _z(results, how, quantity)
    assert len(z) >= len(SEEDS), (how, quantity, len(z))  # every session (or bag) states it
    covered = int(np.sum(np.abs(z) <= Z95))
    assert covered >= _allowed(len(z)), f"{quantity} ({how}): {covered} of {len(z)} intervals hold the truth; z = {np.round(z, 2)}"


def test_the_steady_circles_alone_are_refused_and_borrow_in_the_session(results):
    # the drive of a steady circle cannot fix the body's yaw: two bags per session are refused alone,
    # and their clock offsets are still stated (and checked above) in the session
    assert all(r["refused"] == 2 for r in results), [r["refused"] for r in results]
    assert len(_z(results, "session", "clock offset")) == 4 * len(SEEDS)


def test_the_allowance_is_the_binomial_one():
    # the lower 1 % point of Binomial(n, 0.9), by its definition: P(X < k) <= 1 % < P(X <= k)
    for n in (6, 12, 24):
        k = _allowed(n)
        assert binom.cdf(k - 1, n, 0.9) <= 0.01 < binom.cdf(k, n, 0.9)
    assert math.isclose(Z95, 1.959964, rel_tol=1e-6)
