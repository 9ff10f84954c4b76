"""Stated precisions that hold (issue 27, point 5): on simulated sessions with a known truth
(benchmarks/coverage_sessions.py: per session a marker body and a clock rate, per bag a clock offset
and a jitter of 0.3–1 mm and 1–3 mrad; two calibration runs, a steady circle each way, a straight
run), the stated 95 % intervals of the body pose, the clock offset and the rate hold the truth in at
least 90 % of the draws — per bag aligned alone and per session aligned together — and the bags'
own estimates scatter about their session's mean as their stated precisions say.

Few seeds (about half a minute on one core), so the allowance is binomial: with n draws at a true
coverage of 90 %, a count below the lower 1 % point of Binomial(n, 0.9) fails. The benchmark prints
the full table over more seeds (benchmarks/README.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binom, chi2

from _bench import load_benchmark

SEEDS = range(12)
Z95 = 1.959964


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    bench = load_benchmark("coverage_sessions")
    setup = bench.setup()
    return bench, [bench.run_session(seed, tmp_path_factory.mktemp(f"s{seed}"), setup) for seed in SEEDS]


def _z(results, how: str, quantity: str) -> np.ndarray:
    if how == "alone":
        rows = [row for r in results for rows in r["alone"].values() for row in rows]
    else:
        rows = [row for r in results for row in r["session"]]
    return np.array([d / s for name, d, s in rows if name == quantity])


def _fewest(n: int, p: float = 0.9, alpha: float = 0.01) -> int:
    """The fewest covering draws of n that a true coverage p explains at level alpha: the lower 1 %
    point k of Binomial(n, p), P(X < k) ≤ alpha."""
    return int(binom.ppf(alpha, n, p))


def test_sessions_are_aligned_and_the_steady_circles_alone_refused(results):
    _, res = results
    refused = [r["session_refused"] for r in res if r["session_refused"] is not None]
    assert len(refused) <= len(res) // 4, refused
    # a steady circle has no motion to fix the body's yaw (one curvature: yaw and x trade off)
    assert all(r["refused"] == 2 for r in res), [r["refused"] for r in res]


@pytest.mark.parametrize("how", ["alone", "session"])
@pytest.mark.parametrize("quantity", ["body x", "body y", "body yaw", "clock offset", "rate"])
def test_the_stated_intervals_cover_the_truth(results, how, quantity):
    _, res = results
    z = _z(res, how, quantity)
    aligned = sum(r["session_refused"] is None for r in res)
    assert len(z) >= aligned, (how, quantity, len(z))  # every aligned session (bag) states it
    covered = int(np.sum(np.abs(z) <= Z95))
    assert covered >= _fewest(len(z)), f"{quantity} ({how}): {covered} of {len(z)} intervals hold the truth; z = {np.round(z, 2)}"


@pytest.mark.parametrize("quantity", ["body x", "body y", "body yaw", "clock offset", "rate"])
def test_the_bags_scatter_as_their_precisions_say(results, quantity):
    # the Birge ratio over the sessions: sqrt(chi2 / dof) of the bags' own estimates about their
    # session's weighted mean; too large (beyond the upper 1 % point of chi2(dof) / dof) fails —
    # the stated precisions would be too small for the scatter a user sees between the bags
    bench, res = results
    ratio = bench._birge(res, quantity)
    dof = sum(max(0, sum(any(n == quantity for n, *_ in rows) for rows in r["alone"].values()) - 1) for r in res)
    assert dof >= len(res) // 2, dof
    assert ratio**2 <= chi2.ppf(0.99, dof) / dof, f"{quantity}: Birge ratio {ratio:.2f} over {dof} dof"
