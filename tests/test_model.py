"""The quadratic fit (4.57–4.67) against numpy.polyfit and noise-free synthetic data; MODEL.yaml; (4.68)."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.errors import JouError
from jou_lib.models.quadratic import COMPONENTS, QuadraticModel, SideFit, coefficient_rounding_bound, contribution, design_matrix, fit_model, fit_quadratic, inputs_reproducing_fit
from jou_lib.io.formats import read_model, write_model
from jou_lib.core.statistics import GroupStats

rng = np.random.default_rng(42)
VT_F = np.array([0.0, 0.1, 0.2, -0.2])


def test_fit_matches_numpy_polyfit_per_column():
    B = rng.normal(size=(4, 9)) * np.r_[[0.05] * 3, [1e-5] * 6]
    X, res = fit_quadratic(VT_F, B)
    for k in range(9):
        coef, (r,), *_ = np.polyfit(VT_F, B[:, k], 2, full=True)
        np.testing.assert_allclose(X[:, k], coef, rtol=1e-9, atol=1e-15)
        assert res[k] == pytest.approx(r, rel=1e-8)


def test_noise_free_quadratics_are_recovered_exactly():
    X_true = rng.normal(size=(3, 9))
    X, res = fit_quadratic(VT_F, design_matrix(VT_F) @ X_true)
    np.testing.assert_allclose(X, X_true, atol=1e-10)
    np.testing.assert_allclose(res, 0, atol=1e-20)


def test_fit_needs_three_distinct_vtheta():
    with pytest.raises(ValueError, match="3 distinct"):
        fit_quadratic([0.1, 0.1, 0.2, 0.2], np.ones((4, 1)))


def _groups_from(X_f, X_b, garbage_not_ok=True):
    groups = []
    for vx, vts, X in ((0.5, VT_F, X_f), (-0.5, -VT_F, X_b)):
        for v in vts:
            y = design_matrix([v])[0] @ X
            groups.append(GroupStats("t", vx, float(v), True, 10, 0, 3.0, *y, source="synthetic"))
            if garbage_not_ok:  # IMU-not-initialised groups must not enter the fit
                groups.append(GroupStats("t", vx, float(v), False, 10, 0, 3.0, *(y * 0 + 9.0), source="junk"))
    return groups


def test_fit_model_uses_imu_ok_groups_per_sign():
    X_f, X_b = rng.normal(size=(3, 9)), rng.normal(size=(3, 9))
    model = fit_model(_groups_from(X_f, X_b))
    np.testing.assert_allclose(model.forward.coefficients, X_f, atol=1e-10)
    np.testing.assert_allclose(model.backward.coefficients, X_b, atol=1e-10)
    assert model.d0 == 3.0


def test_fit_model_errors():
    X = rng.normal(size=(3, 9))
    few = [g for g in _groups_from(X, X) if not (g.vx < 0 and g.vtheta in (-0.1, -0.2))]
    with pytest.raises(JouError, match=r"backward \(vx < 0\): 2 distinct vtheta"):
        fit_model(few, source="s.csv")
    with pytest.raises(JouError, match="no group with imu_ok"):
        fit_model([g for g in _groups_from(X, X) if not g.imu_ok])


def test_contribution_is_eq_4_68():
    X_f, X_b = rng.normal(size=(3, 9)), rng.normal(size=(3, 9))
    m = QuadraticModel(3.0, SideFit(X_f, np.zeros(9)), SideFit(X_b, np.zeros(9)))
    v = 0.13
    np.testing.assert_allclose(contribution(m, 0.5, v, 3.0), X_f.T @ [v * v, v, 1])
    np.testing.assert_allclose(contribution(m, -0.5, v, 0.15), X_b.T @ [v * v, v, 1] * 0.05)
    np.testing.assert_allclose(contribution(m, 0.0, v, 1.0), X_f.T @ [v * v, v, 1] / 3)  # vx = 0 is forward
    both = contribution(m, np.array([0.5, -0.5]), np.array([v, v]), np.array([1.0, 2.0]))
    assert both.shape == (2, 9)


def test_model_yaml_round_trip_is_exact(tmp_path):
    m = QuadraticModel(3.0, SideFit(rng.normal(size=(3, 9)), rng.random(9), (0.0, 0.1)), SideFit(rng.normal(size=(3, 9)), rng.random(9)))
    path = tmp_path / "MODEL.yaml"
    write_model(m, path, comment="test")
    back = read_model(path)
    assert back.d0 == 3.0
    np.testing.assert_array_equal(back.forward.coefficients, m.forward.coefficients)
    np.testing.assert_array_equal(back.backward.residuals, m.backward.residuals)
    assert back.forward.vtheta == (0.0, 0.1)
    text = path.read_text()
    assert text.startswith("# test") and all(f"    {k}: [" in text for k in COMPONENTS)


@pytest.mark.parametrize(
    "text, where",
    [
        ("d0: 3\nforward: {}\n", "forward"),
        ("forward: {}\n", "d0"),
        ("d0: -1\n", "d0"),
        ("d0: [\n", "cannot read YAML"),
        ("d0: 3\nforward:\n  coefficients:\n    e_x: [1, 2]\n", "forward.coefficients.e_x"),
    ],
)
def test_read_model_errors(tmp_path, text, where):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(JouError, match=where.replace(".", r"\.").replace("[", r"\[")):
        read_model(path)


def test_rounding_bound_is_attained_and_never_exceeded():
    h = rng.uniform(1e-5, 1e-4, (4, 9))
    bound = coefficient_rounding_bound(VT_F, h)
    P = np.linalg.pinv(design_matrix(VT_F))
    B = rng.normal(size=(4, 9))
    X0, _ = fit_quadratic(VT_F, B)
    for _ in range(200):  # random perturbations inside the box stay inside the bound
        X1, _ = fit_quadratic(VT_F, B + rng.uniform(-1, 1, B.shape) * h)
        assert np.all(np.abs(X1 - X0) <= bound * (1 + 1e-9))
    for k in range(3):  # the worst vertex reaches it
        X1, _ = fit_quadratic(VT_F, B + np.sign(P[k])[:, None] * h)
        np.testing.assert_allclose(np.abs(X1 - X0)[k], bound[k], rtol=1e-9)


def test_inputs_reproducing_fit_contains_the_true_inputs():
    y = rng.normal(size=4)
    X, res = fit_quadratic(VT_F, y)
    cands = inputs_reproducing_fit(VT_F, X[:, 0], res[0])
    assert min(np.abs(c - y).max() for c in cands) < 1e-12
    for c in cands:  # both candidates give the same fit
        Xc, rc = fit_quadratic(VT_F, c)
        np.testing.assert_allclose(Xc[:, 0], X[:, 0], atol=1e-12)
        assert rc[0] == pytest.approx(res[0])
