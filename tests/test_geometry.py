"""SE(2) identities, triplet poses, leg errors and point-set alignment against closed forms and scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jou_lib.core import geometry as g
from jou_lib.io.setup import SIDES, default_setup, triplet_indices

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml
REFLECTORS_R = np.vstack([JACKAL.reference.triplet(s) for s in SIDES])  # reflectors 1-6
T_R_TRACKER = JACKAL.tracker_in_base

rng = np.random.default_rng(20261213)


def random_poses(n):
    return rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-np.pi, np.pi, n)


def test_p_inverts_se2_and_wraps():
    x, y, th = random_poses(100)
    np.testing.assert_allclose(g.p(g.se2(x, y, th)), np.c_[x, y, th], atol=1e-12)
    assert g.p(g.se2(0, 0, 3 * np.pi / 2))[2] == pytest.approx(-np.pi / 2)


def test_se2_composition_closed_form():
    xa, ya, ta = random_poses(50)
    xb, yb, tb = random_poses(50)
    got = g.p(g.se2(xa, ya, ta) @ g.se2(xb, yb, tb))
    want = np.c_[xa + np.cos(ta) * xb - np.sin(ta) * yb, ya + np.sin(ta) * xb + np.cos(ta) * yb, g.wrap_angle(ta + tb)]
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_se2_inv_matches_numpy():
    T = g.se2(*random_poses(20))
    np.testing.assert_allclose(g.se2_inv(T), np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(g.se2_inv(T) @ T, np.broadcast_to(np.eye(3), T.shape), atol=1e-12)


def test_pose_from_triplet_recovers_robot_frame_offset_by_reflector_3():
    # a robot at a known pose in L: the triplet frame is at reflector 3, heading along the robot's x
    for side in ("LEFT", "RIGHT"):
        idx = list(triplet_indices(side))
        x, y, th = 1.3, -0.4, 0.7
        T_L_R = g.se2(x, y, th)
        r_L = g.transform_points(T_L_R, REFLECTORS_R[idx][:, :2])
        r_L = np.c_[r_L, REFLECTORS_R[idx][:, 2]]
        T = g.pose_from_triplet(r_L)
        want = T_L_R @ g.se2(REFLECTORS_R[idx[2], 0], REFLECTORS_R[idx[2], 1], 0.0)
        np.testing.assert_allclose(T, want, atol=1e-12)


def test_relative_error_recovers_a_known_error():
    T_L_O = g.se2(*random_poses(30))
    T_L_F = g.se2(*random_poses(30))
    e = np.c_[rng.normal(0, 0.05, 30), rng.normal(0, 0.05, 30), rng.normal(0, 0.02, 30)]
    T_L = g.se2_inv(T_L_O) @ T_L_F
    T_O = T_L @ g.se2(e[:, 0], e[:, 1], e[:, 2])
    np.testing.assert_allclose(g.relative_error(T_L_O, T_L_F, T_O), e, atol=1e-12)
    # a perfect odometry has no error
    np.testing.assert_allclose(g.relative_error(T_L_O, T_L_F, T_L), 0, atol=1e-12)


@pytest.mark.parametrize("n", [3, 6, 40])
def test_align_points_matches_scipy_align_vectors(n):
    R_true = Rotation.random(random_state=n).as_matrix()
    t_true = rng.normal(0, 2, 3)
    A = rng.normal(0, 1, (n, 3))
    B = A @ R_true.T + t_true + rng.normal(0, 1e-3, (n, 3))
    R, t = g.align_points(A, B)
    # oracle: scipy solves the same Wahba problem on the centred points
    rot, _ = Rotation.align_vectors(B - B.mean(0), A - A.mean(0))
    np.testing.assert_allclose(R, rot.as_matrix(), atol=1e-9)
    np.testing.assert_allclose(t, B.mean(0) - rot.as_matrix() @ A.mean(0), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_align_points_recovers_exact_transform_and_never_reflects():
    R_true = Rotation.from_euler("zyx", [0.4, -0.2, 0.1]).as_matrix()
    t_true = np.array([1.0, -2.0, 0.5])
    A = REFLECTORS_R[:3]  # three points: a plane, where a naive SVD may return a reflection
    R, t = g.align_points(A, A @ R_true.T + t_true)
    np.testing.assert_allclose(R, R_true, atol=1e-12)
    np.testing.assert_allclose(t, t_true, atol=1e-12)
    # mirrored data: the best proper rotation, det = +1
    R_m, _ = g.align_points(A, A * [1, 1, -1])
    assert np.linalg.det(R_m) == pytest.approx(1.0)


def test_guidance_calibration_recovers_T_L_V_and_estimates_reflectors():
    T_L_V = g.se3(Rotation.from_euler("z", 1.1).as_matrix(), [4.0, 1.0, -0.3])
    T_V_T0 = g.se3(Rotation.from_euler("zyx", [0.3, 0.05, -0.02]).as_matrix(), [0.5, 2.0, 0.45])
    r_T = g.transform_points(g.se3_inv(T_R_TRACKER), REFLECTORS_R)  # reflectors in the tracker frame
    r_L = g.transform_points(T_L_V @ T_V_T0, r_T[:3])
    est = g.guidance_calibration(r_T[:3], r_L, T_V_T0)  # (4.42)
    np.testing.assert_allclose(est, T_L_V, atol=1e-12)
    T_V_T1 = g.se3(np.eye(3), [1.0, 0.0, 0.45])
    np.testing.assert_allclose(
        g.estimate_reflectors(est, T_V_T1, r_T), g.transform_points(T_L_V @ T_V_T1, r_T), atol=1e-12
    )


def test_yaw_quaternion_against_scipy():
    q = Rotation.random(50, random_state=1).as_quat()  # x, y, z, w
    want = Rotation.from_quat(q).as_euler("ZYX")[:, 0]
    np.testing.assert_allclose(g.yaw_from_quaternion(*q.T), want, atol=1e-12)
    yaw = rng.uniform(-np.pi, np.pi, 20)
    np.testing.assert_allclose(g.yaw_from_quaternion(*g.quaternion_from_yaw(yaw).T), yaw, atol=1e-12)
