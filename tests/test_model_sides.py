"""fit_model(sides=...): one side of the quadratic model fitted alone (a robot driven backward at one
vθ only), against numpy.polyfit; the side left out is None, and using it is an error."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.models.accumulator import UncertaintyAccumulator
from jou_lib.errors import JouError
from jou_lib.models.quadratic import coefficients_frame, contribution, design_matrix, fit_model
from jou_lib.core.statistics import GroupStats

rng = np.random.default_rng(7)
VT = np.array([-0.6, 0.0, 0.3, 0.7])


def _groups():
    X = rng.normal(size=(3, 9)) * np.r_[[1e-2] * 3, [1e-6] * 6]
    X[2, 3:] = [4e-5, 0, 0, 4e-5, 0, 1e-5]  # c: a PD covariance at vθ = 0 …
    X[:2, 3:] = 0.0  # … for every vθ
    out = [GroupStats("p", 0.25, float(v), True, 10, 0, 0.5, *(design_matrix([v])[0] @ X), source="t") for v in VT]
    out.append(GroupStats("p", -0.2, 0.0, True, 10, 0, 0.5, 0.001, 0.002, 0.0, 4e-5, 0, 0, 4e-5, 0, 1e-5, source="t"))
    return out, X


def test_forward_only_matches_polyfit_and_leaves_backward_out():
    groups, X = _groups()
    with pytest.raises(JouError, match=r"backward \(vx < 0\): 1 distinct vtheta"):
        fit_model(groups)
    m = fit_model(groups, sides=("forward",))
    assert m.backward is None and m.d0 == 0.5
    for k in range(9):
        np.testing.assert_allclose(m.forward.coefficients[:, k], np.polyfit(VT, design_matrix(VT) @ X[:, k], 2), atol=1e-12)
    with pytest.raises(JouError, match="backward"):
        m.side(-0.2)
    assert m.side(0.25) is m.forward
    np.testing.assert_allclose(contribution(m, 0.25, 0.3, 1.0), design_matrix([0.3])[0] @ X * 2.0)  # per metre = per d0 · 1/0.5
    with pytest.raises(JouError, match="backward"):
        contribution(m, [0.25, -0.2], 0.0, 1.0)
    assert set(coefficients_frame(m).index.get_level_values("side")) == {"forward"}


def test_one_sided_model_runs_in_the_accumulator():
    groups, _ = _groups()
    m = fit_model(groups, sides=("forward",))
    for scaling in ("linear", "compounded"):
        acc = UncertaintyAccumulator(m, scaling=scaling)
        for k in range(11):
            st = acc.step([0.05 * k, 0.0, 0.0], 0.25, 0.0)
        assert st.applied and np.linalg.eigvalsh(st.cov)[0] > 0
        # 0.5 m driven straight = d0: linear exactly Σ(d0); compounded in 10 steps of the continuous Σ(d0) (4.68)
        tol = {"linear": 1e-12, "compounded": 1e-6}[scaling]
        np.testing.assert_allclose(st.cov, m.forward.mean_cov(0.0)[1], atol=tol)


def test_sides_must_be_known():
    groups, _ = _groups()
    with pytest.raises(ValueError):
        fit_model(groups, sides=())
    with pytest.raises(ValueError):
        fit_model(groups, sides=("sideways",))
