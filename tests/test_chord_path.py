"""The path over chords (:func:`jou_lib.pipeline.track._chord_path`) against the sample-by-sample scan
it replaces (numpy scalars, one sample at a time): the same numbers to the bit, on random paths with
standstills, noise, both directions, every chord length."""

import numpy as np
import pytest

from jou_lib.pipeline.track import _chord_path


def _scan(xy, step, heading=None, noise=0.0):
    """The oracle: the running anchor, one sample at a time."""
    n = len(xy)
    out = np.zeros(n)
    signed = np.zeros(n) if heading is not None else None
    anchor, a_k, total, total_s = xy[0], 0, 0.0, 0.0
    for k in range(1, n):
        dv = xy[k] - anchor
        d = float(np.hypot(dv[0], dv[1]))
        sgn = 1.0
        if heading is not None:
            u = np.cos(heading[a_k]) + np.cos(heading[k]), np.sin(heading[a_k]) + np.sin(heading[k])
            sgn = -1.0 if dv[0] * u[0] + dv[1] * u[1] < 0 else 1.0
        if d >= step:
            if noise > 0:
                d -= noise * noise / d
            total += d
            total_s += sgn * d
            anchor, a_k = xy[k], k
            out[k] = total
            if signed is not None:
                signed[k] = total_s
        else:
            out[k] = total + d
            if signed is not None:
                signed[k] = total_s + sgn * d
    return np.maximum.accumulate(out), signed


@pytest.mark.parametrize("seed", range(40))
def test_the_chord_path_equals_the_scan_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 1500))
    speed = float(rng.choice([0.0, 0.02, 0.3, 1.0])) * float(rng.choice([-1, 1]))
    heading = np.cumsum(rng.normal(0, 0.03, n))
    xy = np.cumsum(np.column_stack([np.cos(heading), np.sin(heading)]) * speed * 0.01, axis=0)
    xy += rng.normal(0, float(rng.choice([0.0, 1e-4, 1e-3])), (n, 2))
    if seed % 5 == 0 and n > 3:
        xy[n // 3: 2 * n // 3] = xy[n // 3]  # a standstill
    step = float(rng.choice([0.001, 0.004, 0.04, 0.5]))
    noise = float(rng.choice([0.0, 3e-4]))
    for h in (None, heading):
        got, got_s = _chord_path(xy, step, h, noise)
        want, want_s = _scan(xy, step, h, noise)
        assert np.array_equal(got, want)
        if h is not None:
            assert np.array_equal(got_s, want_s)


def test_a_sample_exactly_one_step_away_ends_a_chord():
    xy = np.array([[0.0, 0.0], [0.3, 0.4], [0.6, 0.8], [0.61, 0.8]])
    got, _ = _chord_path(xy, 0.5)
    want, _ = _scan(xy, 0.5)
    assert np.array_equal(got, want) and got[1] == 0.5
