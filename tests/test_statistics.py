"""Group statistics (4.55–4.56) against numpy, the STATS.csv schema, and the published table's data."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from jou_lib.errors import JouError
from jou_lib.studies.published import PUBLISHED_STATISTICS
from jou_lib.io.formats import STATS_COLUMNS, read_stats, write_stats
from jou_lib.core.statistics import COV_KEYS, GroupStats, cov_to_vec, mean_and_covariance, vec_to_cov

rng = np.random.default_rng(7)


def test_mean_and_centred_covariance_match_numpy():
    e = rng.normal([0.05, -0.01, 0.002], [0.003, 0.005, 0.004], size=(40, 3))
    mu, S = mean_and_covariance(e)
    np.testing.assert_allclose(mu, e.mean(0))
    np.testing.assert_allclose(S, np.cov(e.T, ddof=1))
    _, S0 = mean_and_covariance(e, ddof=0)
    np.testing.assert_allclose(S0, np.cov(e.T, bias=True))
    with pytest.raises(ValueError, match="too few"):
        mean_and_covariance(e[:1])


def test_cov_vector_order_is_m1_to_m6_of_eq_4_59():
    S = np.array([[1.0, 2, 3], [2, 4, 5], [3, 5, 6]])
    np.testing.assert_array_equal(cov_to_vec(S), [1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(vec_to_cov([1, 2, 3, 4, 5, 6]), S)
    assert COV_KEYS == ("c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta")


def _group(**kw):
    base = dict(trajectory="t", vx=0.5, vtheta=0.1, imu_ok=True, n=10, n_outliers=1, d0=3.0, e_x=0.01,
                e_y=-0.02, e_theta=0.003, c_xx=1e-5, c_xy=2e-6, c_xtheta=-1e-6, c_yy=3e-5, c_ytheta=4e-6,
                c_thetatheta=5e-6, source="test")  # fmt: skip
    base.update(kw)
    return GroupStats(**base)


def test_stats_csv_round_trip(tmp_path):
    rows = [_group(), _group(vx=-0.5, vtheta=-0.1, imu_ok=False, e_x=-1.234567891e-3)]
    path = tmp_path / "STATS.csv"
    write_stats(rows, path)
    assert path.read_text().splitlines()[0] == ",".join(STATS_COLUMNS)
    back = read_stats(path)
    for a, b in zip(rows, back, strict=True):
        for f in dataclasses.fields(GroupStats):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            assert va == pytest.approx(vb, rel=1e-9) if isinstance(va, float) else va == vb


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("c_yy,", ""), "header: missing column"),
        (lambda t: t.replace("0.0484", "0.04x84"), "row 1: could not convert"),
        (lambda t: t.replace("0.0484", "nan"), "row 1: e_x is not finite"),
        (lambda t: t.replace("straight,0.5,0.0,true", "straight,0.5,0.0,maybe", 1), "row 1: imu_ok must be true or false"),
        (lambda t: t.replace(",thesis eqs. (6.3)-(6.4)", ""), "row 1: expected 17 fields"),
    ],
)
def test_read_stats_errors_name_the_row(tmp_path, edit, message):
    path = tmp_path / "bad.csv"
    path.write_text(edit(PUBLISHED_STATISTICS.read_text()))
    with pytest.raises(JouError, match=message.replace("(", r"\(")) as err:
        read_stats(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_missing_stats_file():
    with pytest.raises(JouError, match="no such file"):
        read_stats("does/not/exist.csv")


# --- the published table, checked against the thesis's text (SPEC §1) -------------------------

LOOPS = {"straight": 53, "vtheta_+0.1": 57, "vtheta_-0.1": 73, "vtheta_+0.2": 46, "vtheta_-0.2": 33}


def test_published_statistics_are_complete_and_valid():
    groups = read_stats(PUBLISHED_STATISTICS)
    assert len(groups) == 14
    for traj, loops in LOOPS.items():
        for forward in (True, False):
            legs = sum(g.n + g.n_outliers for g in groups if g.trajectory == traj and (g.vx > 0) == forward)
            assert legs == loops, (traj, forward)
    # the backward leg retraces the arc: commanded vθ has the opposite sign
    for g in groups:
        assert g.vx in (0.5, -0.5) and g.d0 == 3.0
        assert np.sign(g.vtheta) == np.sign(g.vx) * np.sign(float(g.trajectory.split("_")[-1]) if "_" in g.trajectory else 0)
        assert np.all(np.linalg.eigvalsh(g.cov) > 0), g.source  # every covariance positive definite
    assert sum(g.n_outliers for g in groups) == 3  # one each for (6.11), (6.23) forward and (6.29) backward
    assert {g.trajectory for g in groups if not g.imu_ok} == {"straight", "vtheta_-0.1", "vtheta_-0.2"}
