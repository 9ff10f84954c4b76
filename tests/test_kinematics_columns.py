"""WheelLegs' cheaper Jacobian: only the free parameters' columns, the midpoint sums made once, a subset
indexed without a loop — the same numbers, to the bit, as before (the oracle: the full Jacobian, the
central differences of the re-integration, and legs built from scratch)."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.models.kinematics import WheelLegs
from test_kinematics import B, _robot


@pytest.fixture(scope="module")
def legs():
    T_odo, T_ref, _ = _robot(np.random.default_rng(11), n_bags=3, legs_per_bag=5, samples=40)
    return T_odo, T_ref, WheelLegs(T_odo, T_ref)


@pytest.mark.parametrize("columns", [(True, False, True), (True, True, False), (False, True, True), (True, True, True)])
def test_the_columns_asked_for_are_the_full_jacobians_and_the_others_zero(legs, columns):
    _, _, wl = legs
    theta = (1.02, -0.01, 0.97)
    e_full, J_full = WheelLegs.errors_jacobian(wl, theta, B)
    e, J = wl.errors_jacobian(theta, B, columns=columns)
    free = np.array(columns)
    assert np.array_equal(e, e_full)
    assert np.array_equal(J[:, :, free], J_full[:, :, free])
    assert not J[:, :, ~free].any()
    for k in np.flatnonzero(free):  # and each is the derivative (central differences)
        h = 1e-7 if k == 1 else 1e-6
        dp, dm = np.array(theta), np.array(theta)
        dp[k] += h
        dm[k] -= h
        assert np.allclose(J[:, :, k], (wl.errors(dp, B) - wl.errors(dm, B)) / (2 * h), rtol=1e-6, atol=1e-8)


def test_a_second_jacobian_reuses_the_midpoint_sums_and_is_the_same(legs):
    T_odo, T_ref, _ = legs
    wl = WheelLegs(T_odo, T_ref)
    theta = (0.99, 0.02, 1.03)
    first = wl.errors_jacobian(theta, B)
    sums = wl._mid_sums
    again = wl.errors_jacobian(theta, B)
    assert wl._mid_sums is sums
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert np.array_equal(first[1], WheelLegs(T_odo, T_ref).errors_jacobian(theta, B)[1])  # a fresh set of legs


@pytest.mark.parametrize("pick", [[0], [3, 1, 14], list(range(15))[::-1], [2, 2, 7]])
def test_a_subset_is_the_legs_built_from_scratch(legs, pick):
    T_odo, T_ref, wl = legs
    sub = wl.subset(pick)
    assert len(sub) == len(pick)
    own = WheelLegs([T_odo[i] for i in pick], [T_ref[i] for i in pick])
    for name in ("n", "starts", "ds", "dth", "T_ref_inv", "distance", "turn"):
        assert np.array_equal(getattr(sub, name), getattr(own, name)), name
    theta = (1.01, 0.005, 0.98)
    assert np.array_equal(sub.errors_jacobian(theta, B)[1], own.errors_jacobian(theta, B)[1])


def test_a_memo_reuses_the_last_re_integration_and_gives_the_same_numbers(legs, monkeypatch):
    """A fit's memo: a call at the parameters of the one before takes its cosines from it (no new
    np.cos), the same bits as without a memo; other parameters, another track width or −0.0 for +0.0
    re-integrate; the errors handed out are copies (changing one leaves the memo's)."""
    _, _, wl = legs
    memo: dict = {}
    theta = (1.01, 0.0, 0.98)
    calls = []
    cos = np.cos
    monkeypatch.setattr(np, "cos", lambda x: calls.append(np.size(x) == len(wl.ds)) or cos(x))
    e1 = wl.errors(theta, B, memo)
    e2, J2 = wl.errors_jacobian(theta, B, columns=(True, False, True), memo=memo)
    assert sum(calls) == 1  # the samples' cosines once (se2 takes the legs' own)
    e2[:] = 0.0  # a copy: the memo keeps its own
    e3, J3 = wl.errors_jacobian(theta, B, memo=memo)
    assert sum(calls) == 1
    monkeypatch.setattr(np, "cos", cos)
    e0, J0 = wl.errors_jacobian(theta, B)  # without a memo
    assert np.array_equal(e1, e0) and np.array_equal(e3, e0) and np.array_equal(J3, J0)
    assert np.array_equal(J2[:, :, [0, 2]], J0[:, :, [0, 2]])
    for other, width in (((1.01, 1e-3, 0.98), B), (theta, B * 1.1), ((1.01, -0.0, 0.98), B)):
        assert np.array_equal(wl.errors(other, width, memo), wl.errors(other, width))
        assert memo["key"] == np.array((*other, width**2 / 4)).tobytes()
