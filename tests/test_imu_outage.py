"""The simulator's IMU outage (an IMU that starts late or fails within a bag) and what the §7
IMU-state rule of the leg extraction makes of it, including the leg that straddles the change.

The oracles are the bags themselves: the filtered odometry's increments must equal the raw
odometry's while the IMU is out (the EKF passes the encoders through), there must be no IMU
message then, and the error of every leg recomputed from the bag's triplets and odometry with
jou_lib.core.geometry (eqs. 4.47–4.54) must be truth_legs.csv's.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.io import bags
from jou_lib.errors import JouError
from jou_lib.core.geometry import pose_from_triplet, relative_error, se2, se2_inv, yaw_from_quaternion
from jou_lib.pipeline.extract import extract_legs
from jou_lib.io.baglist import parse_baglist
from jou_lib.studies.rule_checks import imu_outage_study, outage_summary
from jou_lib.simulate import simulate_uncertainty
from jou_lib.simulate import uncertainty as U
from jou_lib.core.statistics import GroupStats
from jou_lib.io.formats import write_stats
from jou_lib.io.setup import default_setup
from jou_lib.simulate.rates import RATES_HZ

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml


LOOPS = 3
AT_LEG = 2.5  # the change half-way (by distance) through the third leg


def _truth(tmp_path_factory):
    c = (10e-6, -2e-6, -3e-6, 28e-6, 13e-6, 20e-6)
    groups = [
        GroupStats("straight", 0.5, 0.0, True, 20, 0, 3.0, 0.048, -0.009, -0.007, *c, source="test"),
        GroupStats("straight", -0.5, 0.0, True, 20, 0, 3.0, -0.049, 0.006, -0.006, *c, source="test"),
    ]
    path = tmp_path_factory.mktemp("truth") / "stats.csv"
    write_stats(groups, path)
    return path


@pytest.fixture(scope="module")
def truth(tmp_path_factory):
    return _truth(tmp_path_factory)


@pytest.fixture(scope="module", params=U.IMU_OUTAGE_KINDS)
def sim(request, tmp_path_factory, truth):
    out = tmp_path_factory.mktemp(request.param) / "out"
    return request.param, simulate_uncertainty(out, seed=5, truth=truth, loops=LOOPS, imu_outage=U.ImuOutage(request.param, AT_LEG))


def _poses_at(df: pd.DataFrame, stamps: np.ndarray) -> np.ndarray:
    i = np.searchsorted(df.stamp_ns.to_numpy(), stamps, side="right") - 1
    yaw = np.asarray(yaw_from_quaternion(df.qx, df.qy, df.qz, df.qw))
    return se2(df.x.to_numpy()[i], df.y.to_numpy()[i], yaw[i])


def test_truth_record(sim):
    kind, r = sim
    legs = pd.read_csv(r.truth_legs)
    assert tuple(legs.columns) == U.TRUTH_LEGS_COLUMNS + ("imu_fraction",)
    expected = [0.0, 0.0, 0.5, 1.0, 1.0, 1.0] if kind == "late_start" else [1.0, 1.0, 0.5, 0.0, 0.0, 0.0]
    assert legs.imu_fraction.tolist() == pytest.approx(expected)
    assert legs.imu_ok.tolist() == [f == 1.0 for f in expected]
    text = r.baglists[0].read_text()
    assert ("starts late" in text) == (kind == "late_start") and ("fails" in text) == (kind == "failure")


def test_filtered_passes_the_encoders_through_during_the_outage(sim):
    """While the IMU is out the filtered increments are the raw ones (reset at each sample)."""
    kind, r = sim
    t = bags.read_topics(r.bags[0], [JACKAL.topics.odom_filtered, JACKAL.topics.odom_raw, JACKAL.topics.imu, JACKAL.reference.topic])
    F, R, imu = t[JACKAL.topics.odom_filtered], t[JACKAL.topics.odom_raw], t[JACKAL.topics.imu]
    s = F.stamp_ns.to_numpy()
    PF, PR = _poses_at(F, s), _poses_at(R, s)
    dF, dR = se2_inv(PF[:-1]) @ PF[1:], se2_inv(PR[:-1]) @ PR[1:]
    same = np.abs(dF - dR).max(axis=(1, 2)) < 1e-12  # per odometry interval
    v = np.abs(R.vx.to_numpy())
    moving = (v[1:] > 1e-6) & (v[:-1] > 1e-6)
    # the IMU's messages: from the change on (late start) or until it (failure)
    t_imu = imu.stamp_ns.to_numpy()
    assert len(t_imu) and (t_imu[0] > s[0] + 10e9 if kind == "late_start" else t_imu[-1] < s[-1] - 10e9)
    period = int(1e9 / RATES_HZ["imu"]) + 1  # the change lies within one IMU period of it
    if kind == "late_start":
        out, fused = s[1:] < t_imu[0] - period, s[:-1] > t_imu[0]
    else:
        out, fused = s[:-1] > t_imu[-1] + period, s[1:] < t_imu[-1]
    assert out.sum() > 500 and (fused & moving).sum() > 500
    assert same[out].all()  # bit for bit while out …
    assert not same[fused & moving].any()  # … and fused (different) while driving with the IMU


def test_errors_recomputed_from_the_bag(sim):
    """e of every leg, the straddling one included, from the bag's triplets and odometry (4.47–4.54)."""
    _, r = sim
    legs = pd.read_csv(r.truth_legs)
    t = bags.read_topics(r.bags[0], [JACKAL.topics.odom_filtered, JACKAL.reference.topic])
    leica = t[JACKAL.reference.topic]
    tri = leica[[f"{a}{j}" for j in (1, 2, 3) for a in "xyz"]].to_numpy().reshape(-1, 3, 3)
    T_ref = pose_from_triplet(tri)
    P = _poses_at(t[JACKAL.topics.odom_filtered], leica.stamp_ns.to_numpy())
    e = relative_error(T_ref[:-1], T_ref[1:], se2_inv(P[:-1]) @ P[1:])
    assert np.abs(e - legs[["e_x", "e_y", "e_theta"]].to_numpy()).max() < 0.5e-3


def test_the_rule_on_whole_and_straddling_legs(sim):
    """Whole legs: the rule finds the truth. The straddling leg (IMU half the way): initialised."""
    _, r = sim
    found = extract_legs([parse_baglist(b) for b in r.baglists], progress=False)
    truth = pd.read_csv(r.truth_legs)
    both = found.merge(truth, on=["bag", "loop", "direction"], suffixes=("", "_truth"), validate="one_to_one")
    whole = both[both.imu_fraction.isin([0.0, 1.0])]
    assert len(whole) == 2 * LOOPS - 1 and (whole.imu_ok == whole.imu_ok_truth).all()
    assert both.loc[both.imu_fraction == 0.5, "imu_ok"].tolist() == [True]


@pytest.mark.parametrize("kind", U.IMU_OUTAGE_KINDS)
def test_the_rule_on_a_leg_with_a_sliver_of_imu(tmp_path, truth, kind):
    """With the IMU working over 5 % of a leg the rule calls it initialised; over 0.1 % (3 mm), not."""
    states = {}
    for share in (0.05, 0.001):
        f = 1 - share if kind == "late_start" else share
        r = simulate_uncertainty(tmp_path / f"{share}", seed=5, truth=truth, loops=1, imu_outage=U.ImuOutage(kind, f))
        legs = extract_legs([parse_baglist(b) for b in r.baglists], progress=False)
        states[share] = bool(legs.imu_ok.iloc[0])
        assert pd.read_csv(r.truth_legs).imu_fraction.iloc[0] == pytest.approx(share)
    assert states == {0.05: True, 0.001: False}


def test_no_change_in_a_short_bag(tmp_path, truth):
    """at_leg beyond the bag's legs: the IMU never starts (late start) or never fails."""
    late = simulate_uncertainty(tmp_path / "late", seed=5, truth=truth, loops=1, imu_outage=U.ImuOutage("late_start", 7))
    fail = simulate_uncertainty(tmp_path / "fail", seed=5, truth=truth, loops=1, imu_outage=U.ImuOutage("failure", 7))
    assert pd.read_csv(late.truth_legs).imu_fraction.tolist() == [0.0, 0.0]
    assert pd.read_csv(fail.truth_legs).imu_fraction.tolist() == [1.0, 1.0]
    assert JACKAL.topics.imu not in bags.list_topics(late.bags[0])  # never started: no message
    plain = simulate_uncertainty(tmp_path / "plain", seed=5, truth=truth, loops=1)
    a, b = pd.read_csv(fail.truth_legs), pd.read_csv(plain.truth_legs)
    assert a[list(U.TRUTH_LEGS_COLUMNS)].equals(b)  # never failed: the bag without an outage
    assert fail.bags[0].read_bytes() == plain.bags[0].read_bytes()


def test_outage_validation(tmp_path, truth):
    with pytest.raises(JouError, match="kind"):
        U.ImuOutage("reboot", 1.0)
    with pytest.raises(JouError, match="at_leg"):
        U.ImuOutage("failure", -1.0)
    with pytest.raises(JouError, match="imu_outage"):
        simulate_uncertainty(tmp_path / "x", truth=truth, loops=1, imu_outage=("failure", 1.0))


def test_imu_outage_study(tmp_path, truth):
    outages = [U.ImuOutage("late_start", 8.5), U.ImuOutage("failure", 8.5)]  # leg 8: forward, loop 5
    study = imu_outage_study(tmp_path, truth, outages, loops=8, seed=2)
    assert set(study.outage) == {0, 1} and len(study) == 2 * 16
    summary = outage_summary(study)
    assert summary.whole_legs.tolist() == [15, 15] and summary.whole_agree.tolist() == [15, 15]
    assert summary.straddling.tolist() == [1, 1] and summary.straddling_ok.tolist() == [1, 1]
    mid = study[study.imu_fraction == 0.5]
    # the fused forward legs: loops 5-8 (late start), 1-5 (failure)
    assert mid.n_group.tolist() == [4, 5] and np.isnan(mid.loo_p.iloc[0]) and 0 <= mid.loo_p.iloc[1] <= 1
    assert study.loc[study.n_group < 5, "loo_p"].isna().all() and study.loc[study.n_group >= 5, "loo_p"].notna().all()
    assert (study.imu_ok_truth == (study.imu_fraction == 1.0)).all()
