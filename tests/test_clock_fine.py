"""The fine stage's spline evaluation (:meth:`jou_lib.pipeline.clock.correlation._Fine.values`) against
scipy's: the same values bit for bit, at offsets between knots, on a knot, near the spline's ends, with
comparison points that have gaps (a jackknife block left out, invalid samples)."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from jou_lib.pipeline.clock.correlation import _Fine


@pytest.fixture(scope="module")
def fine():
    rng = np.random.default_rng(3)
    h, n = 0.02, 3000
    t_ref = 0.7131 + np.arange(n) * h  # the reference's grid, on the odometry's axis with a phase
    t_odo = np.arange(n + 40) * h
    sel = (t_odo > t_ref[0] + 0.5) & (t_odo < t_ref[-1] - 0.5)
    sel[1200:1290] = False  # a gap
    y = np.cumsum(rng.normal(size=n))
    return _Fine(t_eval=t_odo[sel], a={"speed": rng.normal(size=sel.sum())}, splines={"speed": CubicSpline(t_ref, y)},
                 objective="compensated", h=h, phase=float(t_odo[0] - t_ref[0]) % h, grid_index=np.flatnonzero(sel))


def _taus(fine):
    rng = np.random.default_rng(4)
    on_knot = [fine.phase + k * fine.h for k in range(-5, 6)]
    return list(rng.uniform(-0.4, 0.4, 40)) + on_knot + [0.0, -0.499, 0.499]


def test_values_equal_scipy_bit_for_bit(fine):
    for tau in _taus(fine):
        want = fine.splines["speed"](fine.t_eval - tau)
        got = fine.values("speed", tau)
        assert np.array_equal(got, want), tau


def test_values_equal_scipy_on_a_subset_and_beyond_the_ends(fine):
    block = np.zeros(len(fine.t_eval), dtype=bool)
    block[:500] = True
    sub = fine.without(block)
    for tau in _taus(fine) + [0.6, -0.6]:  # ±0.6 s: some points beyond the spline's ends (extrapolated)
        assert np.array_equal(sub.values("speed", tau), sub.splines["speed"](sub.t_eval - tau)), tau


def test_the_objective_is_unchanged_by_the_fast_path(fine):
    slow = _Fine(fine.t_eval, fine.a, fine.splines, fine.objective, fine.h, fine.phase)  # no grid index: scipy throughout
    for tau in _taus(fine):
        assert fine.score("speed", tau) == slow.score("speed", tau)


def test_the_fast_path_is_taken_between_knots_and_on_them(fine):
    """Interior offsets, on a knot too (where rounding splits the points between two pieces), never fall
    back to scipy's evaluation: the speed the search relies on is there."""

    class Counting(CubicSpline):
        calls = 0

        def __call__(self, *args, **kwargs):
            Counting.calls += 1
            return super().__call__(*args, **kwargs)

    sp = fine.splines["speed"]
    counted = _Fine(fine.t_eval, fine.a, {"speed": Counting(sp.x, sp(sp.x))}, fine.objective, fine.h, fine.phase,
                    fine.grid_index)
    split = 0
    for tau in _taus(fine):
        tq = counted.t_eval - tau
        shift = int(np.searchsorted(sp.x, tq[0], side="right")) - 1 - int(counted.grid_index[0])
        x0 = sp.x[counted.grid_index + shift]
        split += bool(np.any(tq < x0) or np.any(tq >= sp.x[counted.grid_index + shift + 1]))
        counted.values("speed", tau)
    assert Counting.calls == 0
    assert split > 0  # some offsets did split the points between pieces


def test_a_block_of_a_block_and_its_scores_equal_a_comparison_made_afresh(fine):
    """A jackknife block takes the whole comparison's values (and knot variances' values) at its points: the
    same bits as scipy's at those points and the same objective as a comparison built from them alone."""
    n = len(fine.t_eval)
    first, second = np.zeros(n, dtype=bool), np.zeros(n - 300, dtype=bool)
    first[100:400] = True
    second[-700:-200] = True
    nested = fine.without(first).without(second)
    keep = np.flatnonzero(~first)[~second]
    afresh = _Fine(fine.t_eval[keep], {"speed": fine.a["speed"][keep]}, fine.splines, fine.objective, fine.h, fine.phase,
                   fine.grid_index[keep])  # fmt: skip
    assert np.array_equal(nested.t_eval, afresh.t_eval)
    for tau in _taus(fine):
        assert np.array_equal(nested.values("speed", tau), fine.splines["speed"](afresh.t_eval - tau)), tau
        assert nested.score("speed", tau) == afresh.score("speed", tau), tau


@pytest.mark.parametrize("n1, n2", [(7, 5), (40, 33), (300, 280), (4000, 3900), (30001, 29000)])
def test_shared_transforms_correlate_as_scipy_bit_for_bit(n1, n2):
    """The coarse stage's correlations, each input transformed once, against scipy.signal.correlate (its
    direct path for short inputs, its FFT path for long ones)."""
    from scipy import signal

    from jou_lib.pipeline.clock.correlation import _Correlations

    rng = np.random.default_rng(n1)
    xs = [rng.normal(size=n1), (rng.random(n1) > 0.1).astype(float)]
    ys = [rng.normal(size=n2).cumsum(), (rng.random(n2) > 0.2).astype(float)]
    c = _Correlations(xs[1], ys[1])
    assert c.fft == (n1 > 1000)  # both of scipy's paths are exercised
    firsts, seconds = [c.first(x) for x in xs], [c.second(y) for y in ys]
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            got = c.correlate(firsts[i], seconds[j])
            assert np.array_equal(got, signal.correlate(x, y, mode="full")), (i, j)
    fma, fmb, N = c.masks()
    assert c.masks()[2] is N and np.array_equal(N, np.rint(signal.correlate(xs[1], ys[1], mode="full")))
