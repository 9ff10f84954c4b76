"""jou_lib.models.ros_covariance: the ROS 6 × 6 layout, the frame rotation, the per-metre → per-second
conversion and the model's covariance at a velocity, against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.models.accumulator import UncertaintyAccumulator, per_metre_noise
from jou_lib.io.formats import read_stats
from jou_lib.models.quadratic import fit_model
from jou_lib.models.physical import PhysicalModel, PhysicsParams, adjoint, se2_inv
from jou_lib.core.geometry import se2
from jou_lib.studies.published import PUBLISHED_STATISTICS
from jou_lib.models.ros_covariance import (
    PLANAR_INDEX, UNUSED_VARIANCE, fitted_range, model_covariance, planar_to_ros, robot_to_parent, ros_to_planar,
    twist_covariance,
)  # fmt: skip
from jou_lib.core.statistics import vec_to_cov


@pytest.fixture(scope="module")
def refit():
    return fit_model(read_stats(PUBLISHED_STATISTICS))


def _spd(rng, n=3):
    A = rng.normal(size=(n, n))
    return A @ A.T + 0.1 * np.eye(n)


def test_planar_to_ros_layout_and_round_trip():
    rng = np.random.default_rng(0)
    S = _spd(rng)
    C = planar_to_ros(S)
    assert C.shape == (6, 6) and np.array_equal(C, C.T)
    # rows/columns 0, 1, 5 are (x, y, yaw); z, roll, pitch the small variance, uncorrelated
    assert np.array_equal(C[np.ix_([0, 1, 5], [0, 1, 5])], S)
    assert np.array_equal(np.diag(C)[[2, 3, 4]], [UNUSED_VARIANCE] * 3)
    off = C.copy()
    off[np.ix_([0, 1, 5], [0, 1, 5])] = 0
    off[[2, 3, 4], [2, 3, 4]] = 0
    assert not off.any()
    assert np.linalg.eigvalsh(C).min() > 0
    assert np.array_equal(ros_to_planar(C.reshape(36)), S) and PLANAR_INDEX == (0, 1, 5)
    # the row-major flattening puts (x, yaw) at 5 and (yaw, x) at 30
    flat = C.reshape(36)
    assert flat[5] == S[0, 2] and flat[30] == S[2, 0] and flat[35] == S[2, 2]


def test_robot_to_parent_is_the_rotation_of_the_error():
    rng = np.random.default_rng(1)
    S = _spd(rng)
    yaw = 0.7
    # oracle: samples of a robot-frame error, rotated into the parent frame, have J S Jᵀ
    E = rng.multivariate_normal(np.zeros(3), S, size=200_000)
    c, s = np.cos(yaw), np.sin(yaw)
    W = np.column_stack([c * E[:, 0] - s * E[:, 1], s * E[:, 0] + c * E[:, 1], E[:, 2]])
    np.testing.assert_allclose(robot_to_parent(S, yaw), np.cov(W.T), rtol=0.02, atol=0.01 * np.abs(S).max())
    # invariants: the yaw variance and the trace of the position block
    P = robot_to_parent(S, yaw)
    assert P[2, 2] == pytest.approx(S[2, 2]) and np.trace(P[:2, :2]) == pytest.approx(np.trace(S[:2, :2]))
    np.testing.assert_allclose(robot_to_parent(S, 0.0), S)


def test_twist_covariance_reproduces_the_per_metre_growth(refit):
    """A filter fusing each message's twist as independent and integrating it over the period
    (Σ ← Ad Σ Adᵀ + Δt² Σ_twist along the path) reaches the model's Σ(d0) after d0: the conversion's claim."""
    vx, vt, rate = 0.5, 0.1, 50.0
    dt = 1.0 / rate
    Q = per_metre_noise(refit, vx, vt)
    T = twist_covariance(Q, vx, dt)
    np.testing.assert_allclose(T, Q * vx / dt)
    n = int(round(refit.d0 / (vx * dt)))
    phi = vt * dt  # heading change per message on the arc; chord 2 sin(φ/2)/κ = L sinc
    chord = vx * dt * np.sinc(phi / (2 * np.pi))
    step = se2(chord * np.cos(phi / 2), chord * np.sin(phi / 2), phi)
    J = adjoint(se2_inv(step))
    S = np.zeros((3, 3))
    for _ in range(n):
        S = J @ S @ J.T + dt**2 * T
    target = vec_to_cov(refit.forward.evaluate(vt)[3:])
    np.testing.assert_allclose(S, target, rtol=0.02, atol=1e-3 * np.abs(target).max())
    with pytest.raises(ValueError):
        twist_covariance(Q, vx, 0.0)


def test_model_covariance_linear_is_4_68(refit):
    y = refit.forward.evaluate(0.1)
    np.testing.assert_allclose(model_covariance(refit, 0.5, 0.1, 0.15, "linear"), vec_to_cov(y[3:]) * 0.15 / refit.d0, rtol=1e-12)
    assert np.array_equal(model_covariance(refit, 0.5, 0.1, 0.0, "compounded"), np.zeros((3, 3)))


def test_model_covariance_compounded_closed_form_and_accumulator():
    pm = PhysicalModel(PhysicsParams(scale=0.0, drift=0.0, turn_bias=0.0))
    q = pm.params
    d = 2.0
    # straight: x ~ q_long d, y ~ q_lat d + q_θ d³/3, θ ~ q_θ d, y-θ: q_θ d²/2 (Chong & Kleeman)
    S = model_covariance(pm, 0.5, 0.0, d, "compounded")
    expect = np.array([[q.q_long * d, 0, 0], [0, q.q_lat * d + q.q_theta * d**3 / 3, q.q_theta * d**2 / 2],
                       [0, q.q_theta * d**2 / 2, q.q_theta * d]])  # fmt: skip
    np.testing.assert_allclose(S, expect, rtol=1e-9, atol=1e-18)
    # the accumulator driving the arc reaches the same
    for model, vt in ((pm, 0.15), (fit_model(read_stats(PUBLISHED_STATISTICS)), 0.1)):
        acc = UncertaintyAccumulator(model, scaling="compounded")
        ds = 0.005
        pose = np.zeros(3)
        acc.step(pose, 0.5, vt)
        for _ in range(int(round(d / ds))):
            k = vt / 0.5
            pose = pose + [ds * np.cos(pose[2] + k * ds / 2), ds * np.sin(pose[2] + k * ds / 2), k * ds]
            st = acc.step(pose, 0.5, vt)
        target = model_covariance(model, 0.5, vt, d, "compounded")
        np.testing.assert_allclose(st.cov, target, rtol=5e-3, atol=5e-3 * np.abs(target).max())  # O(ds/d) Riemann sum


def test_fitted_range(refit):
    assert fitted_range(refit, 0.5) == (min(refit.forward.vtheta), max(refit.forward.vtheta))
    assert fitted_range(PhysicalModel(PhysicsParams()), 0.5) is None
