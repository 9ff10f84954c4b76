"""jou_lib.studies.annotate_study: integrating a twist covariance along a path, robot_localization's reading of
a zero variance, and the NEES of each covariance source on simulated legs with a known physical truth
(seeded; oracles: closed forms and the χ² bounds of a consistent covariance)."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.studies.annotate_study import SOURCES, anees_pivot, annotation_consistency, integrate, rl_reading
from jou_lib.io.formats.rosparam_nodes import diff_drive_diagonals
from jou_lib.models.physical import PhysicalModel, PhysicsParams, arc
from jou_lib.models.ros_covariance import model_covariance
from jou_lib.studies.validation import simulate_tracks


def test_integrate_per_metre_noise_is_the_compounded_covariance():
    pm = PhysicalModel(PhysicsParams(scale=0.0, drift=0.0, turn_bias=0.0))
    k, n, d = 0.3, 600, 3.0
    s = np.linspace(0, d, n + 1)
    T = arc(k, s)
    dd = np.full(n, d / n)
    S = integrate(T, pm.params.Q[None] * dd[:, None, None])
    np.testing.assert_allclose(S[-1], model_covariance(pm, 0.5, 0.15, d, "compounded"), rtol=5e-3, atol=1e-9)
    assert np.array_equal(S[0], np.zeros((3, 3)))


def test_rl_reading():
    S = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    R = rl_reading(S)
    assert np.array_equal(R, np.diag([1e-6, 2.0, 1e-6])) and not S[0, 0]


@pytest.fixture(scope="module")
def study():
    truth = PhysicsParams()
    tracks = simulate_tracks(truth, loops=40, rng=np.random.default_rng(3), checkpoints=(1.0, 2.0), n_steps=150)
    model = PhysicalModel(truth)
    dd = diff_drive_diagonals(model, 0.5, 0.0, 0.15, 50.0)
    period = 3.0 / 150 / 0.5  # the simulated steps: 3 m in 150 steps at 0.5 m/s
    table = annotation_consistency(tracks, model, truth.lever, dd, period, scaling="compounded")
    return truth, tracks, table


def test_the_truth_is_consistent_about_its_mean(study):
    _, tracks, table = study
    assert set(zip(table["source"], table["field"])) == set(SOURCES)
    ok = table[(table.source == "annotated") & (table.field.isin(["pose", "twist"])) & (table.residual == "mean removed")]
    assert len(ok) == 6 and (ok["n"] == len(tracks)).all()
    assert ok["anees_ok"].all(), ok[["field", "checkpoint", "anees", "anees_lo", "anees_hi"]]
    # compounded pose and integrated twist are the same covariance (Q Δd along the path)
    a = ok[ok.field == "pose"]["anees"].to_numpy()
    b = ok[ok.field == "twist"]["anees"].to_numpy()
    np.testing.assert_allclose(a, b, rtol=0.05)


def test_as_annotated_the_systematic_error_dominates_unless_included(study):
    _, _, table = study
    raw = anees_pivot(table, "as annotated")
    assert (raw.loc[("annotated", "pose")] > 50).all()  # 1.5 % scale error ≫ the spread
    mean = table[(table.field == "pose + mean")]
    assert (mean["anees"] < mean["anees_hi"]).all() and (mean["coverage"] > 0.9).all()


def test_a_constant_pose_diagonal_cannot_follow_the_growth(study):
    _, _, table = study
    dd = table[(table.source == "diff_drive_controller") & (table.field == "pose") & (table.residual == "mean removed")]
    assert dd["anees"].is_monotonic_increasing and dd["anees"].iloc[-1] > 3 * dd["anees_hi"].iloc[-1]
