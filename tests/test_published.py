"""The refit of the thesis's published statistics against its published coefficients (6.31–6.34).

Oracle: the thesis's own table. Where rounding explains a difference, `jou fit` reproduces the
thesis; where it does not, the diagnosis must explain it: correcting the identified misprint, or
substituting the implied input, makes the published and the refit agree within rounding.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from jou_lib.models.quadratic import COMPONENTS, fit_model, inputs_reproducing_fit
from jou_lib.io.formats import read_model
from jou_lib.studies.published import PUBLISHED_MODEL, PUBLISHED_STATISTICS, compare_fit, diagnose, half_unit
from jou_lib.studies.published import model_half_units, stats_half_units
from jou_lib.io.formats import read_stats


def test_half_unit():
    assert half_unit("0.0484") == pytest.approx(5e-5)
    assert half_unit("-0.13461") == pytest.approx(5e-6)
    assert half_unit("10.540e-6") == pytest.approx(5e-10)
    assert half_unit("3.0") == pytest.approx(0.05)


def test_half_units_are_read_from_the_files():
    h = stats_half_units()
    assert len(h) == 14 and all(v.shape == (9,) for v in h.values())
    hc, hr = model_half_units()["backward"]
    assert hc.shape == (3, 9) and hr[COMPONENTS.index("c_yy")] == pytest.approx(0.5e-15)


def test_most_published_numbers_are_reproduced_within_rounding():
    cmp = compare_fit()
    assert len(cmp) == 2 * 9 * 4
    # at least 14 of the 18 fitted components agree entirely with the thesis
    per_component = cmp.groupby(["side", "component"])["explained"].all()
    assert per_component.sum() >= 14


def test_every_unexplained_difference_has_a_diagnosis():
    cmp = compare_fit()
    off = {tuple(k) for k in cmp.loc[~cmp["explained"], ["side", "component"]].drop_duplicates().values}
    diag = diagnose()
    assert {(r.side, r.component) for r in diag.itertuples()} == off
    assert all(r.cause and r.evidence for r in diag.itertuples())


def test_correcting_the_diagnosed_causes_reconciles_thesis_and_refit(tmp_path):
    """Apply each diagnosis and check the published fit then follows from the inputs."""
    groups = read_stats(PUBLISHED_STATISTICS)
    pub = read_model(PUBLISHED_MODEL)
    cmp = compare_fit()
    h_in = stats_half_units()
    for r in diagnose().itertuples():
        i = COMPONENTS.index(r.component)
        P = getattr(pub, r.side)
        rows = cmp[(cmp["side"] == r.side) & (cmp["component"] == r.component)].set_index("term")
        if "misprint" in r.cause:
            # the inputs were the printed ones: the refit reproduces the other terms and the residual
            assert r.residual_agrees and rows["explained"].sum() == 3
            (t,) = r.terms_off.split(", ")
            bad = rows.loc[t]
            if "sign" in r.cause:  # the misprint is the sign alone
                assert abs(bad["refit"] + bad["published"]) <= bad["bound"]
            else:  # a gross misprint: far outside rounding, not a near miss
                assert abs(bad["difference"]) > 100 * bad["bound"]
        else:
            # substitute the implied inputs quoted in the evidence and refit: now it matches the thesis
            assert "the fit used" in r.evidence
            used = [g for g in groups if g.imu_ok and (g.vx >= 0) == (r.side == "forward")]
            cands = inputs_reproducing_fit([g.vtheta for g in used], P.coefficients[:, i], P.residuals[i])
            y = np.array([g.b_row[i] for g in used])
            implied = cands[np.argmin(np.abs(cands - y).sum(axis=1))]
            changed = [j for j in range(len(used)) if abs(implied[j] - y[j]) > 2 * h_in[
                (used[j].trajectory, used[j].vx, used[j].vtheta, used[j].imu_ok)][i]]
            assert 1 <= len(changed) <= 2
            fixed = [
                dataclasses.replace(g, **{r.component: float(implied[j])}) if j in changed else g
                for j, g in enumerate(used)
            ]
            F = getattr(fit_model(fixed + [g for g in groups if g not in used]), r.side)
            tol = rows.loc[["a", "b", "c"], "bound"].to_numpy()  # rounding of the remaining printed inputs
            assert np.all(np.abs(F.coefficients[:, i] - P.coefficients[:, i]) <= tol)
            assert F.residuals[i] == pytest.approx(P.residuals[i], rel=0.02)


def test_describe_diagnosis_names_each_cause_in_words():
    """The words follow the numbers: the printed/refit ratio of a misprinted coefficient is the published
    model's value over fit_model's (computed here independently), a sign misprint is a ratio of −1."""
    from jou_lib.studies.published import describe_diagnosis

    pub, refit = read_model(PUBLISHED_MODEL), fit_model(read_stats(PUBLISHED_STATISTICS))
    i = COMPONENTS.index("c_thetatheta")
    ratio = pub.forward.coefficients[0, i] / refit.forward.coefficients[0, i]
    j = COMPONENTS.index("e_y")
    assert pub.backward.coefficients[2, j] / refit.backward.coefficients[2, j] == pytest.approx(-1, abs=0.02)
    misprints, inputs = describe_diagnosis(diagnose(), compare_fit())
    assert misprints == [f"a_θθ forward printed {ratio:.1f}× its refit", "a lost sign in c_ey backward"]
    assert inputs == ["c_yθ forward", "e_θ backward"]
