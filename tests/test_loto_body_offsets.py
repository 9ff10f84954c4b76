"""The body offset without the held-out trial: jou_lib.pipeline.body_offset.leave_one_out_body_in_base on
constraint rows made from known body poses (exact), pose_tracks.loto_body_offsets on bags (a trial whose
body sits elsewhere gets the others' offset, its own estimate recovers its own), and
pose_tracks.reframe_tracks against a re-extraction with the other body_in_base (exact for a yaw)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jou_lib.core.geometry import p, se2
from jou_lib.pipeline.body_offset import BodyMotion, leave_one_out_body_in_base, solve_body_in_base
from jou_lib.pipeline.pose_tracks import body_frame_change, body_offsets, leg_tracks, loto_body_offsets, reframe_tracks
from jou_lib.studies.odometry_checks import frame_yaw_error

from test_pose_tracks import _setup, _straight, _turning, _write


def _motion(body, n=600, seed=0, k=1.01):
    """Rows of a base driving at v and turning at ω (random), seen by a body at ``body`` = (x, y, φ):
    u = R(−φ)(v − ω y, ω x) solves R(φ)u − ω J b = (v, 0) exactly; the odometry's speed v/k."""
    rng = np.random.default_rng(seed)
    bx, by, phi = body
    v, w = rng.uniform(-0.1, 0.4, n), rng.uniform(-0.8, 0.8, n)
    a, b = v - w * by, w * bx
    ux, uy = math.cos(phi) * a + math.sin(phi) * b, -math.sin(phi) * a + math.cos(phi) * b
    return BodyMotion(ux, uy, w, v / k, "synthetic")


def test_leave_one_out_recovers_the_others_common_offset_exactly():
    common, odd = (0.05, -0.02, -1.8), (0.09, 0.01, -1.6)
    motions = {f"t{i}": _motion(common, seed=i) for i in range(3)} | {"odd": _motion(odd, seed=9)}
    loo = leave_one_out_body_in_base(motions)
    b = loo["odd"]  # from t0, t1, t2 alone: the common offset, without a trace of the odd one
    assert (b.x, b.y, b.yaw) == pytest.approx(common, abs=1e-9) and b.scale == pytest.approx(1.01, abs=1e-9)
    own = solve_body_in_base([motions["odd"]])  # its own estimate: its own offset
    assert (own.x, own.y, own.yaw) == pytest.approx(odd, abs=1e-9)
    t0 = loo["t0"]  # pooled with the odd trial: neither offset
    assert abs(t0.yaw - common[2]) > 1e-3 and abs(t0.yaw - odd[2]) > 1e-3
    with pytest.raises(ValueError, match="at least two"):
        leave_one_out_body_in_base({"a": motions["t0"]})


def test_loto_body_offsets_on_bags(tmp_path):
    common, odd = (0.06, -0.03, 0.5), (0.02, 0.04, 0.62)
    bags = [_write(tmp_path / f"trial_{i}.bag", 20.0, _turning, _turning, _turning, body=common, ref_lag_s=0.1 * i)
            for i in range(3)]  # fmt: skip
    bags.append(_write(tmp_path / "trial_odd.bag", 20.0, _turning, _turning, _turning, body=odd, ref_lag_s=0.05))
    setup = _setup(clock_offset="auto", body=(0.0, 0.0, 0.45))
    loto = loto_body_offsets(bags, setup).set_index("trajectory")
    assert list(loto.index) == ["trial_0", "trial_1", "trial_2", "trial_odd", "all"]
    r = loto.loc["trial_odd"]  # the others' offset
    assert (r.x, r.y, r.yaw) == pytest.approx(common, abs=2e-3)
    assert r.yaw_minus_setup == pytest.approx(common[2] - 0.45, abs=2e-3)
    own = body_offsets(bags, setup).set_index("trajectory").loc["trial_odd"]  # its own: its own offset
    assert (own.x, own.y, own.yaw) == pytest.approx(odd, abs=2e-3)
    for k in ("trial_0", "all"):  # pooled with the odd trial: between the two
        assert common[2] + 1e-3 < loto.loc[k, "yaw"] < odd[2] - 1e-3


def test_reframe_tracks_is_the_extraction_with_the_other_body_yaw(tmp_path):
    bag = _write(tmp_path / "b.bag", 9.0, _turning, _turning, _turning, body=(0.0, 0.0, 0.3))
    wrong, right = (0.0, 0.0, 0.25), (0.0, 0.0, 0.3)
    _, tr_wrong = leg_tracks(bag, _setup(clock_offset=0.0, body=wrong))
    _, tr_right = leg_tracks(bag, _setup(clock_offset=0.0, body=right))
    assert len(tr_wrong) == len(tr_right) >= 3
    D = body_frame_change(wrong, right)
    np.testing.assert_allclose(D, se2(0.0, 0.0, -0.05), atol=1e-15)
    for a, b in zip(reframe_tracks(tr_wrong, D), tr_right):
        np.testing.assert_allclose(a.errors, b.errors, atol=1e-12)
    # a mapping by trajectory: a trajectory not named is kept as it is
    assert reframe_tracks(tr_wrong, {"other": D})[0] is tr_wrong[0]
    # a perfect odometry seen through a turned frame: frame_yaw_error's closed form
    bag2 = _write(tmp_path / "s.bag", 5.0, _straight, _straight, _straight)
    _, tr = leg_tracks(bag2, _setup(clock_offset=0.0), length=1.0)
    turned = reframe_tracks(tr, body_frame_change((0.0, 0.0, 0.0), (0.0, 0.0, -0.02)))[0]
    want = frame_yaw_error(p(turned.T_ref[-1:]), 0.02)[0]  # the reference motion as measured in the turned frame
    np.testing.assert_allclose(turned.errors[-1], want, atol=1e-12)
    assert turned.errors[-1][1] == pytest.approx(0.02 * 1.0, rel=1e-3)  # e_y = δ·d
    with pytest.raises(ValueError):
        reframe_tracks(tr, np.eye(2))
