"""The §7 accumulator (7.1–7.3) and the IMU-state rule against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.models.accumulator import UncertaintyAccumulator, imu_initialised
from jou_lib.models.quadratic import QuadraticModel, SideFit
from jou_lib.core.statistics import vec_to_cov


def constant_model(c9_forward, c9_backward=None):
    """A model whose components do not depend on vθ: only the c row is set."""
    def side(c9):
        X = np.zeros((3, 9))
        X[2] = c9
        return SideFit(X, np.zeros(9))
    return QuadraticModel(3.0, side(np.asarray(c9_forward, float)), side(np.asarray(c9_backward if c9_backward is not None else c9_forward, float)))


def test_imu_rule_both_ways():
    s = np.linspace(0, 1.0, 101)
    raw = np.c_[s, 0 * s]
    assert imu_initialised(raw, raw + 1e-12) is False  # equal to float noise: not initialised
    assert imu_initialised(raw, np.c_[s, 0.002 * s]) is True  # 2 mm lateral after 1 m
    assert imu_initialised(raw[:3], raw[:3] + [0, 1e-3]) is None  # 2 cm driven: undecided
    assert imu_initialised(raw + 7.0, raw + 7.0) is False  # only relative positions count


def test_straight_leg_accumulates_covariance_linearly_and_corrects_the_mean():
    cov = [4e-6, 1e-6, 0.0, 9e-6, 2e-6, 1e-6]
    model = constant_model([0.03, 0.0, 0.0, *cov])
    acc = UncertaintyAccumulator(model)
    xs = np.linspace(0, 3.0, 301)  # 1 cm steps over one d0
    for x in xs:
        r = acc.step([x, 0.0, 0.0], 0.5, 0.0)
    # (7.3) summed over d0: exactly the per-d0 covariance; (7.2): x is short by e_x per d0
    np.testing.assert_allclose(r.cov, vec_to_cov(cov), rtol=1e-12)
    np.testing.assert_allclose(r.pose, [3.0 - 0.03, 0, 0], atol=1e-12)
    assert r.applied and r.distance == pytest.approx(0.01)
    assert np.all(np.linalg.eigvalsh(r.cov) >= 0)


def test_reset_and_imu_gate():
    model = constant_model([0.03, 0.01, 0.001, 4e-6, 0, 0, 4e-6, 0, 1e-6])
    acc = UncertaintyAccumulator(model)
    for x in np.linspace(0, 1, 11):
        acc.step([x, 0, 0], 0.5, 0.0)
    assert acc.cov[0, 0] > 0
    acc.reset([5.0, 1.0, 0.3])  # a SLAM update: its pose, Σ = 0
    np.testing.assert_allclose(acc.pose, [5.0, 1.0, 0.3])
    np.testing.assert_array_equal(acc.cov, 0)
    # IMU not initialised: the EKF increments pass through, Σ does not grow
    first = acc.step([10.0, 0.0, 0.0], 0.5, 0.0, imu_ok=False)
    last = acc.step([11.0, 0.0, 0.0], 0.5, 0.0, imu_ok=False)
    assert not first.applied and not last.applied
    np.testing.assert_allclose(last.pose, [5.0 + np.cos(0.3), 1.0 + np.sin(0.3), 0.3], atol=1e-12)
    np.testing.assert_array_equal(last.cov, 0)


def test_backward_driving_uses_the_backward_fit():
    model = constant_model([0.0] * 3 + [1e-6, 0, 0, 1e-6, 0, 1e-6], [0.0] * 3 + [4e-6, 0, 0, 4e-6, 0, 4e-6])
    acc = UncertaintyAccumulator(model)
    for x in np.linspace(0, -3.0, 31):
        r = acc.step([x, 0.0, 0.0], -0.5, 0.0)
    np.testing.assert_allclose(np.diag(r.cov), [4e-6] * 3, rtol=1e-12)


@pytest.mark.parametrize("scaling", ["linear", "compounded"])
@pytest.mark.parametrize("physical", [False, True])
def test_advance_leaves_the_state_that_step_reports(scaling, physical):
    """advance() is step() without building its result: fed the same poses, the two accumulators hold
    the same pose and covariance, bit for bit, and report the same (applied, distance)."""
    from jou_lib.models.physical import PhysicalModel, PhysicsParams

    if physical:
        model = PhysicalModel(PhysicsParams(scale=0.01, drift=0.002, r_x=1e-6, r_y=2e-6, r_theta=3e-6), 3.0)
    else:
        model = constant_model([0.03, 0.01, -0.002, 4e-6, 1e-6, 0.0, 9e-6, 2e-6, 1e-6])
    a, b = UncertaintyAccumulator(model, scaling=scaling), UncertaintyAccumulator(model, scaling=scaling)
    s = np.linspace(0.0, 3.0, 121)
    poses = np.c_[2.0 * np.sin(s / 2.0), 2.0 * (1 - np.cos(s / 2.0)), s / 2.0]
    for k, pose in enumerate(poses):
        imu = k < 60 or k > 80
        r = a.step(pose, 0.5, 0.25, imu)
        assert b.advance(pose, 0.5, 0.25, imu) == (r.applied, r.distance)
        assert b.pose.tobytes() == r.pose.tobytes() and b.cov.tobytes() == r.cov.tobytes()
    assert np.any(b.cov != 0)
