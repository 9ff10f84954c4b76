"""The chord ends of the path over chords (:func:`jou_lib.pipeline.track._chord_ends`: every sample's
end found at once over a few samples ahead, the chain of anchors followed from them, a long
chord scanned on one sample at a time) against the running anchor scanned sample by sample with
numpy's ``hypot``: the same ends, on paths that mix fast driving, chords near the look-ahead, creeping
and exact standstills in every order, and on distances exactly at the chord length or one ulp off."""

import numpy as np
import pytest

from jou_lib.pipeline import track
from jou_lib.pipeline.track import _chord_ends


def _scan_ends(xy, step):
    """The oracle: the running anchor, one sample at a time, numpy's hypot deciding."""
    ends, anchor = [], 0
    for k in range(1, len(xy)):
        dv = xy[k] - xy[anchor]
        if float(np.hypot(dv[0], dv[1])) >= step:
            ends.append(k)
            anchor = k
    return np.array(ends, dtype=np.int64)


def _mixed_path(rng, step):
    """Stretches of driving whose chords span ~1, ~lookahead, ~10 × lookahead samples, or never end."""
    parts, heading = [], float(rng.uniform(-np.pi, np.pi))
    for _ in range(int(rng.integers(1, 30))):
        m = int(rng.integers(1, 120))
        samples_per_chord = float(rng.choice([0.5, 1.5, track._CHORD_LOOKAHEAD - 1, track._CHORD_LOOKAHEAD + 2, 80.0, np.inf]))
        speed = step / samples_per_chord * float(rng.choice([-1.0, 1.0]))
        heading += float(rng.normal(0, 0.5))
        th = heading + np.cumsum(rng.normal(0, 0.05, m))
        parts.append(np.column_stack([np.cos(th), np.sin(th)]) * speed)
    xy = np.cumsum(np.concatenate(parts), axis=0)
    if rng.random() < 0.5:
        xy += rng.normal(0, step * float(rng.choice([1e-3, 0.1])), xy.shape)
    return xy


@pytest.mark.parametrize("seed", range(60))
def test_the_chord_ends_equal_the_scan(seed):
    rng = np.random.default_rng(seed)
    step = float(rng.choice([0.001, 0.006, 0.04, 0.5]))
    xy = _mixed_path(rng, step)
    assert np.array_equal(_chord_ends(xy, step), _scan_ends(xy, step))


@pytest.mark.parametrize("seed", range(20))
def test_distances_at_the_chord_length_and_an_ulp_off(seed):
    """3-4-5 steps of exactly the chord length, some nudged by one ulp either way: numpy's hypot
    decides at the threshold itself."""
    rng = np.random.default_rng(seed)
    step = 0.5
    n = int(rng.integers(2, 400))
    moves = np.array([[0.3, 0.4], [0.4, -0.3], [-0.5, 0.0], [0.0, 0.25], [0.1, 0.1]])[rng.integers(0, 5, n)]
    xy = np.cumsum(moves, axis=0)
    nudge = rng.random(xy.shape) < 0.3
    xy[nudge] = np.nextafter(xy[nudge], np.where(rng.random(int(nudge.sum())) < 0.5, -np.inf, np.inf))
    assert np.array_equal(_chord_ends(xy, step), _scan_ends(xy, step))


def test_a_standstill_longer_than_any_chunk():
    """An exact standstill of 10 000 samples between two drives: its anchor scans past it."""
    drive = np.column_stack([np.linspace(0, 1, 200), np.zeros(200)])
    xy = np.concatenate([drive, np.repeat(drive[-1:], 10_000, axis=0), drive[1:] + [1.0, 0.0]])
    got = _chord_ends(xy, 0.05)
    assert np.array_equal(got, _scan_ends(xy, 0.05))
    assert 200 + 10_000 - 1 not in got and len(got) > 30


def test_where_the_squared_distance_and_hypot_disagree_hypot_decides():
    """Pairs of samples whose dx² + dy² is on the other side of step² than hypot(dx, dy) of step (the
    rounding of either): the ends are numpy's hypot's."""
    rng = np.random.default_rng(7)
    step = 0.006
    angle = rng.uniform(0, 2 * np.pi, 200_000)
    dx = np.cos(angle) * step
    dy = np.sin(angle) * step
    for _ in range(3):  # nudge by ulps around the circle
        dx = np.nextafter(dx, np.where(rng.random(len(dx)) < 0.5, -np.inf, np.inf))
    square, hypot = dx * dx + dy * dy >= step * step, np.hypot(dx, dy) >= step
    odd = square != hypot
    assert (square & ~hypot).sum() > 10 and (hypot & ~square).sum() > 10  # both ways
    pairs = np.column_stack([dx[odd], dy[odd]])
    xy = np.zeros((2 * len(pairs), 2))  # back and forth from the origin: each pair's differences exact
    xy[1::2] = pairs
    assert np.array_equal(_chord_ends(xy, step), _scan_ends(xy, step))
