"""Tests of the experiment-3 simulator (jou_lib.simulate.uncertainty).

The main fixture simulates a small hand-made ground truth (two trajectories, both IMU states,
3 loops per segment) once per module; the independent check recomputes every leg's error from
the bag's Leica triplets and odometry with jou_lib.core.geometry and compares it with truth_legs.csv.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jou_lib.io import bags
from jou_lib.errors import JouError
from jou_lib.core.geometry import p, pose_from_triplet, relative_error, se2, se2_inv, yaw_from_quaternion
from jou_lib.models.quadratic import QuadraticModel, SideFit
from jou_lib.io.formats import write_model
from jou_lib.simulate import SimulationResult, simulate_uncertainty
from jou_lib.simulate import uncertainty as U
from jou_lib.core.statistics import GroupStats, mean_and_covariance
from jou_lib.io.formats import read_stats, write_stats
from jou_lib.io.setup import default_setup, triplet_indices
from jou_lib.simulate.rates import RATES_HZ

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml


LOOPS = 3
TOPICS = [
    JACKAL.topics.odom_raw,
    JACKAL.topics.odom_filtered,
    JACKAL.topics.imu,
    JACKAL.topics.cmd_vel,
    JACKAL.topics.vive,
    JACKAL.topics.guidance,
    JACKAL.reference.topic,
]
TYPES = {
    JACKAL.topics.odom_raw: "nav_msgs/msg/Odometry",
    JACKAL.topics.odom_filtered: "nav_msgs/msg/Odometry",
    JACKAL.topics.imu: "sensor_msgs/msg/Imu",
    JACKAL.topics.cmd_vel: "geometry_msgs/msg/Twist",
    JACKAL.topics.vive: "geometry_msgs/msg/PoseStamped",
    JACKAL.topics.guidance: "geometry_msgs/msg/PoseArray",
    JACKAL.reference.topic: "geometry_msgs/msg/PoseArray",
}


def _group(traj, vx, vt, ok, mean, cov6, n=20, n_out=0):
    return GroupStats(traj, vx, vt, ok, n, n_out, 3.0, *mean, *cov6, source="test")


def _hand_groups() -> list[GroupStats]:
    """Two trajectories with both IMU states; 'turn' has the thesis's vθ = −0.2 (IMU bad first)."""
    c = (10e-6, -2e-6, -3e-6, 28e-6, 13e-6, 20e-6)
    return [
        _group("straight", 0.5, 0.0, True, (0.048, -0.009, -0.007), c),
        _group("straight", -0.5, 0.0, True, (-0.049, 0.006, -0.006), c),
        _group("straight", 0.5, 0.0, False, (0.045, -0.074, -0.044), c),
        _group("straight", -0.5, 0.0, False, (-0.047, -0.050, 0.037), c, n_out=1),
        _group("turn", 0.5, -0.2, True, (0.012, 0.146, -0.009), c),
        _group("turn", -0.5, 0.2, True, (-0.182, -0.135, 0.005), c),
        _group("turn", 0.5, -0.2, False, (-0.062, 0.322, 0.112), c),
        _group("turn", -0.5, 0.2, False, (-0.103, 0.046, -0.121), c),
    ]


@pytest.fixture(scope="module")
def truth_csv(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("truth") / "stats.csv"
    write_stats(_hand_groups(), path)
    return path


@pytest.fixture(scope="module")
def sim(tmp_path_factory, truth_csv) -> SimulationResult:
    return simulate_uncertainty(tmp_path_factory.mktemp("sim") / "out", seed=7, truth=truth_csv, loops=LOOPS)


@pytest.fixture(scope="module")
def legs(sim) -> pd.DataFrame:
    return pd.read_csv(sim.truth_legs)


@pytest.fixture(scope="module")
def tables(sim) -> dict[str, dict[str, pd.DataFrame]]:
    return {b.name: bags.read_topics(b, TOPICS) for b in sim.bags}


def _parse_baglist(path: Path):
    lines = path.read_text(encoding="utf-8").splitlines()
    body = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    m = re.fullmatch(r'(LEFT|RIGHT) "([^"]+)"', body[0])
    assert m, body[0]
    entries = [ln.split() for ln in body[1:]]
    assert all(len(e) == 2 and e[1].isdigit() for e in entries), entries
    return lines, m.group(1), [(e[0], int(e[1])) for e in entries]


def _poses_at(df: pd.DataFrame, stamps: np.ndarray) -> np.ndarray:
    """SE(2) poses of the last odometry message at or before each stamp."""
    i = np.searchsorted(df.stamp_ns.to_numpy(), stamps, side="right") - 1
    assert np.all(i >= 0)
    yaw = yaw_from_quaternion(df.qx, df.qy, df.qz, df.qw)
    return se2(df.x.to_numpy()[i], df.y.to_numpy()[i], np.asarray(yaw)[i])


# --- the files -------------------------------------------------------------------------------


def test_layout(sim, legs, truth_csv):
    out = sim.out_dir
    assert sorted(f.name for f in out.iterdir()) == sorted(
        ["truth.csv", "truth_legs.csv", "straight.baglist", "turn.baglist", *(b.name for b in sim.bags)]
    )
    assert sim.truth.read_bytes() == truth_csv.read_bytes()
    assert [b.name for b in sim.bags] == ["straight_1.bag", "straight_2.bag", "turn_1.bag", "turn_2.bag"]
    assert sim.n_legs == len(legs) == 4 * 2 * LOOPS
    assert not [f for f in out.parent.iterdir() if f.name.startswith(".")]  # no temporary folder left


def test_baglist_format(sim, legs):
    for bl in sim.baglists:
        lines, side, entries = _parse_baglist(bl)
        assert lines[0].startswith("#") and "simulated" in lines[0] and "seed 7" in lines[0]
        traj = bl.stem
        assert side == ("RIGHT" if traj == "turn" else "LEFT")
        for name, n in entries:
            assert (sim.out_dir / name).is_file()
            rows = legs[legs.bag == name]
            assert (rows.trajectory == traj).all() and len(rows) == 2 * n == 2 * LOOPS


def test_truth_legs(legs):
    assert tuple(legs.columns) == U.TRUTH_LEGS_COLUMNS
    for _, g in legs.groupby("bag", sort=False):
        assert list(g.direction) == ["forward", "backward"] * LOOPS
        assert (np.sign(g.vx) == np.where(g.direction == "forward", 1, -1)).all()
        assert g.imu_ok.nunique() == 1  # the IMU state is constant within a bag
        assert (g.leica_end_ns.to_numpy()[:-1] == g.leica_start_ns.to_numpy()[1:]).all()
    fwd, bwd = legs[legs.direction == "forward"], legs[legs.direction == "backward"]
    assert np.allclose(fwd.vtheta.to_numpy(), -bwd.vtheta.to_numpy())  # the robot retraces its arc
    # IMU ok first, except for the thesis's vθ = −0.2 trajectory (IMU not initialised first)
    order = legs.drop_duplicates("bag")
    assert list(order.imu_ok) == [True, False, False, True]
    assert list(legs[legs.trajectory == "turn"].loop.unique()) == list(range(1, 2 * LOOPS + 1))
    # the one outlier of straight/backward/IMU not ok: 10 σ off in e_y
    out = legs[legs.is_outlier]
    assert len(out) == 1 and out.iloc[0].direction == "backward" and not out.iloc[0].imu_ok
    assert abs(out.iloc[0].e_y - (-0.050)) > 8 * np.sqrt(28e-6)
    assert (legs.d == 3.0).all()


# --- the bags --------------------------------------------------------------------------------


def test_topics_types_rates(sim, tables):
    for bag in sim.bags:
        present = bags.list_topics(bag)
        assert {t: present[t] for t in TOPICS} == TYPES
        t = tables[bag.name]
        rates = {getattr(JACKAL.topics, role): hz for role, hz in RATES_HZ.items()}
        rates[JACKAL.topics.guidance] = U.GUIDANCE_HZ
        for topic, hz in rates.items():
            dt = np.diff(t[topic].stamp_ns.to_numpy()) * 1e-9
            assert np.median(dt) == pytest.approx(1 / hz, rel=0.02), topic
        leica = t[JACKAL.reference.topic]
        assert len(leica) == 2 * LOOPS + 1 and [c for c in leica.columns if c[0] in "xyz"] == [
            f"{a}{j}" for j in (1, 2, 3) for a in "xyz"
        ]
        assert t[JACKAL.topics.guidance].attrs["n_poses"] == 6
        assert t[JACKAL.topics.odom_filtered].attrs["frame_id"] == "odom"
        assert t[JACKAL.topics.odom_filtered].attrs["child_frame_id"] == "base_link"


def test_cmd_vel_and_standstill(sim, legs, tables):
    for bag in sim.bags:
        t = tables[bag.name]
        g = legs[legs.bag == bag.name]
        cmd = t[JACKAL.topics.cmd_vel]
        # commanded values at cruise, zero at standstill (at every Leica measurement)
        assert cmd.vx.abs().max() == pytest.approx(0.5)
        assert np.allclose(np.sort(np.unique(np.round(cmd.wz[cmd.vx.abs() == 0.5], 9))), np.sort(g.vtheta.unique()))
        leica_ns = t[JACKAL.reference.topic].stamp_ns.to_numpy()
        assert (leica_ns[:-1] == g.leica_start_ns.to_numpy()).all() and leica_ns[-1] == g.leica_end_ns.iloc[-1]
        odo = t[JACKAL.topics.odom_filtered]
        s = odo.stamp_ns.to_numpy()
        for ln in leica_ns:  # the robot stands still ±0.5 s around each Leica measurement
            near = (s > ln - 500_000_000) & (s < ln + 500_000_000)
            assert np.all(odo.vx[near] == 0) and np.ptp(odo.x[near]) == 0 and np.ptp(odo.y[near]) == 0
            c = cmd[(cmd.stamp_ns > ln - 500_000_000) & (cmd.stamp_ns < ln + 500_000_000)]
            assert len(c) and np.all(c.vx == 0) and np.all(c.wz == 0)


def test_imu_state_filtered_vs_raw(sim, legs, tables):
    for bag in sim.bags:
        t = tables[bag.name]
        ok = bool(legs[legs.bag == bag.name].imu_ok.iloc[0])
        F, R = t[JACKAL.topics.odom_filtered], t[JACKAL.topics.odom_raw]
        assert (F.stamp_ns.to_numpy() == R.stamp_ns.to_numpy()).all()
        dxy = np.hypot(F.x - R.x, F.y - R.y).to_numpy()
        dth = np.abs(yaw_from_quaternion(F.qx, F.qy, F.qz, F.qw) - yaw_from_quaternion(R.qx, R.qy, R.qz, R.qw))
        leica_ns = t[JACKAL.reference.topic].stamp_ns.to_numpy()
        TF, TR = _poses_at(F, leica_ns), _poses_at(R, leica_ns)
        end = np.linalg.norm((se2_inv(TF[:-1]) @ TF[1:] - se2_inv(TR[:-1]) @ TR[1:])[:, :2, 2], axis=1)
        if ok:
            assert end.min() > 1e-3  # reset at each leg start, they end > 1 mm apart
            # the thesis's rule: after a few cm of driving they differ by ≥ 0.1 mm
            first = np.flatnonzero(np.abs(F.vx.to_numpy()) > 0)[0]
            x, y = F.x.to_numpy()[first:], F.y.to_numpy()[first:]
            few_cm = first + np.flatnonzero(np.hypot(x - x[0], y - y[0]) > 0.05)[0]
            assert dxy[few_cm] > 1e-4
        else:
            assert dxy.max() <= 1e-9 and np.max(dth) <= 1e-9 and end.max() <= 1e-9


def test_error_recomputed_from_the_bags(sim, legs, tables):
    """Independent check: eqs. (4.47)–(4.54) on the bag's Leica triplets and odometry."""
    for bag in sim.bags:
        t = tables[bag.name]
        g = legs[legs.bag == bag.name]
        leica = t[JACKAL.reference.topic]
        tri = leica[[f"{a}{j}" for j in (1, 2, 3) for a in "xyz"]].to_numpy().reshape(-1, 3, 3)
        T_ref = pose_from_triplet(tri)
        P = _poses_at(t[JACKAL.topics.odom_filtered], leica.stamp_ns.to_numpy())
        T_O = se2_inv(P[:-1]) @ P[1:]  # the odometry reset to the null pose at each leg start
        e = relative_error(T_ref[:-1], T_ref[1:], T_O)
        dev = np.abs(e - g[["e_x", "e_y", "e_theta"]].to_numpy())
        assert dev[:, :2].max() < 0.5e-3 and dev[:, 2].max() < 0.5e-3, dev.max(axis=0)
        assert dev.max() > 0  # the Leica's noise is there


def test_true_motion_drifts_and_leica_geometry(sim, tables):
    """The true pose is not reset between legs: the heading creeps left (CCW) loop by loop."""
    for bag in sim.bags:
        leica = tables[bag.name][JACKAL.reference.topic]
        tri = leica[[f"{a}{j}" for j in (1, 2, 3) for a in "xyz"]].to_numpy().reshape(-1, 3, 3)
        th = p(pose_from_triplet(tri))[:, 2]
        start_of_loop = th[0::2]
        assert np.all(np.diff(start_of_loop) > 0)  # ≈ 0.024 rad per loop
        rng = np.linalg.norm(tri, axis=-1)
        assert rng.min() > 1.0 and rng.max() < 5.0
        # reflectors 1 and 2 are 0.4 m apart, at the triplet's known geometry
        assert np.allclose(np.linalg.norm(tri[:, 0] - tri[:, 1], axis=1), 0.4, atol=2e-4)


def test_vive_and_guidance(sim, tables):
    for bag in sim.bags:
        t = tables[bag.name]
        leica = t[JACKAL.reference.topic]
        guid = t[JACKAL.topics.guidance]
        side = "RIGHT" if bag.name.startswith("turn") else "LEFT"
        cols = [f"{a}{j + 1}" for j in triplet_indices(side) for a in "xyz"]
        i = np.searchsorted(guid.stamp_ns.to_numpy(), leica.stamp_ns.to_numpy())
        i = np.clip(i, 0, len(guid) - 1)
        est = guid[cols].to_numpy()[i].reshape(-1, 3, 3)
        meas = leica[[f"{a}{j}" for j in (1, 2, 3) for a in "xyz"]].to_numpy().reshape(-1, 3, 3)
        err = np.linalg.norm(est - meas, axis=-1)
        assert err[0].max() < 0.01  # calibrated on the first triplet
        assert 0.005 < err.max() < 0.15  # a few cm, growing away from the calibration pose
        vive = t[JACKAL.topics.vive]
        q = vive[["qx", "qy", "qz", "qw"]].to_numpy()
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0)


# --- determinism, truths, errors -------------------------------------------------------------


def _small_truth(tmp_path) -> Path:
    path = tmp_path / "stats.csv"
    write_stats([g for g in _hand_groups() if g.trajectory == "straight"], path)
    return path


def test_deterministic(tmp_path):
    truth = _small_truth(tmp_path)
    a = simulate_uncertainty(tmp_path / "a", seed=3, truth=truth, loops=1)
    b = simulate_uncertainty(tmp_path / "b", seed=3, truth=truth, loops=1)
    c = simulate_uncertainty(tmp_path / "c", seed=4, truth=truth, loops=1)
    assert a.truth_legs.read_bytes() == b.truth_legs.read_bytes()
    assert a.truth_legs.read_bytes() != c.truth_legs.read_bytes()
    for x, y in zip(a.bags, b.bags, strict=True):
        assert x.read_bytes() == y.read_bytes()
    assert a.bags[0].read_bytes() != c.bags[0].read_bytes()


def test_draws_follow_the_truth():
    """The drawn errors have the group's mean and covariance (a large sample, no bags)."""
    g = _hand_groups()[2]
    seg = U._Segment(True, (5000,), U._direction_from_group(g, True), U._direction_from_group(g, True))
    legs = U._draw_segment(np.random.default_rng(1), seg, 1)
    e = legs.e[0::2]
    mu, cov = mean_and_covariance(e)
    sd = np.sqrt(np.diag(g.cov))
    assert np.all(np.abs(mu - g.mean) < 5 * sd / np.sqrt(len(e)))
    assert np.allclose(cov, g.cov, atol=5 * np.outer(sd, sd).max() * np.sqrt(2 / len(e)))


def test_model_truth_and_imu_faults(tmp_path):
    X = np.zeros((3, 9))
    X[2, :3] = [0.04, -0.01, -0.006]  # c: constant mean per d0
    X[1, 1] = -0.5  # b: e_y linear in vθ
    X[2, 3:] = [10e-6, 0, 0, 20e-6, 0, 20e-6]
    Xb = X.copy()
    Xb[2, :3] = [-0.04, 0.01, -0.006]
    model = QuadraticModel(d0=1.5, forward=SideFit(X, np.zeros(9)), backward=SideFit(Xb, np.zeros(9)))
    path = tmp_path / "model.yaml"
    write_model(model, path)
    r = simulate_uncertainty(tmp_path / "out", seed=1, truth=path, loops=2, imu_faults={"vtheta_+0.2": 1})
    assert r.truth.name == "truth.yaml" and r.truth.read_bytes() == path.read_bytes()
    legs = pd.read_csv(r.truth_legs)
    assert list(legs.trajectory.unique()) == [name for name, _ in U.MODEL_TRAJECTORIES]
    assert len(legs) == 5 * 2 * 2 and not legs.is_outlier.any()
    bad = legs[~legs.imu_ok]
    assert set(bad.trajectory) == {"vtheta_+0.2"} and set(bad.loop) == {2}
    assert bad.bag.nunique() == 1 and bad.bag.iloc[0] not in set(legs[legs.imu_ok].bag)
    t = bags.read_topics(r.out_dir / bad.bag.iloc[0], [JACKAL.topics.odom_filtered, JACKAL.topics.odom_raw])
    F, R = t[JACKAL.topics.odom_filtered], t[JACKAL.topics.odom_raw]
    assert np.array_equal(F[["x", "y", "qz", "qw"]].to_numpy(), R[["x", "y", "qz", "qw"]].to_numpy())
    # the model's mean, scaled by d/d0 = 2, plus the sampling spread
    ok = legs[legs.imu_ok & (legs.direction == "forward") & (legs.vtheta == 0.0)]
    assert np.all(np.abs(ok.e_x - 0.08) < 0.05)


def test_thesis_plan():
    """The default truth's loops, IMU states and bags are the thesis's (§6.4.3)."""
    if not U.PUBLISHED_STATISTICS.is_file():
        pytest.skip("published statistics not present")
    plan = U._plan_from_stats(read_stats(U.PUBLISHED_STATISTICS), "x", None, True, thesis=True)
    got = {t.name: [(s.imu_ok, s.bag_loops) for s in t.segments] for t in plan}
    assert got["straight"] == [(True, (13, 19)), (False, (21,))]
    assert got["vtheta_-0.2"] == [(False, (17,)), (True, (16,))]
    assert {k: sum(sum(b) for _, b in v) for k, v in got.items()} == {
        "straight": 53, "vtheta_+0.1": 57, "vtheta_-0.1": 73, "vtheta_+0.2": 46, "vtheta_-0.2": 33,
    }  # fmt: skip
    assert sum(d.n_outliers for t in plan for s in t.segments for d in (s.forward, s.backward)) == 3
    no = U._plan_from_stats(read_stats(U.PUBLISHED_STATISTICS), "x", None, False, thesis=True)
    assert sum(d.n_outliers for t in no for s in t.segments for d in (s.forward, s.backward)) == 0


def test_default_truth_small(tmp_path):
    if not U.PUBLISHED_STATISTICS.is_file():
        pytest.skip("published statistics not present")
    r = simulate_uncertainty(tmp_path / "out", loops=1)
    legs = pd.read_csv(r.truth_legs)
    assert r.truth.read_bytes() == U.PUBLISHED_STATISTICS.read_bytes()
    assert len(r.bags) == 7 and len(legs) == 14
    assert legs.is_outlier.sum() == 3  # +0.1 fwd, −0.2 fwd (IMU bad), −0.2 bwd (IMU ok)


@pytest.mark.parametrize(
    "kwargs, where",
    [
        ({"loops": 0}, "loops"),
        ({"loops": 1.5}, "loops"),
        ({"seed": -1}, "seed"),
        ({"imu_faults": 1}, "imu_faults"),
    ],
)
def test_argument_errors(tmp_path, kwargs, where):
    truth = _small_truth(tmp_path)
    with pytest.raises(JouError) as err:
        simulate_uncertainty(tmp_path / "out", truth=truth, **kwargs)
    assert err.value.where == where
    assert not (tmp_path / "out").exists()


def test_truth_file_errors(tmp_path):
    with pytest.raises(JouError, match="no such file"):
        simulate_uncertainty(tmp_path / "out", truth=tmp_path / "missing.csv")
    bad = tmp_path / "truth.txt"
    bad.write_text("x\n")
    with pytest.raises(JouError, match="STATS.csv"):
        simulate_uncertainty(tmp_path / "out", truth=bad)
    one_sided = tmp_path / "one.csv"
    write_stats([_hand_groups()[0]], one_sided)
    with pytest.raises(JouError, match="backward"):
        simulate_uncertainty(tmp_path / "out", truth=one_sided)
    model = tmp_path / "m.yaml"
    model.write_text("d0: 3\n")
    with pytest.raises(JouError):
        simulate_uncertainty(tmp_path / "out", truth=model)
    with pytest.raises(JouError, match="imu_faults"):
        X = np.zeros((3, 9))
        write_model(QuadraticModel(3.0, SideFit(X, np.zeros(9)), SideFit(X, np.zeros(9))), model)
        simulate_uncertainty(tmp_path / "out", truth=model, loops=2, imu_faults={"straight": 3})
    assert not (tmp_path / "out").exists()


def test_failure_leaves_nothing(tmp_path, monkeypatch):
    truth = _small_truth(tmp_path)
    calls = []

    def failing(path, topics, compression=None):
        calls.append(path)
        if len(calls) == 2:
            raise JouError(str(path), "disk full")
        real(path, topics, compression=compression)

    real = bags.write_bag
    monkeypatch.setattr(bags, "write_bag", failing)
    with pytest.raises(JouError, match="disk full"):
        simulate_uncertainty(tmp_path / "out", truth=truth, loops=1)
    assert not (tmp_path / "out").exists()
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def test_existing_out_dir_is_updated(tmp_path):
    truth = _small_truth(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    r = simulate_uncertainty(out, truth=truth, loops=1)
    assert (out / "keep.txt").read_text() == "mine" and r.truth_legs.is_file() and all(b.is_file() for b in r.bags)
    (tmp_path / "afile").write_text("")
    with pytest.raises(JouError, match="not a folder"):
        simulate_uncertainty(tmp_path / "afile", truth=truth, loops=1)


# --- physics mode ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def phys(tmp_path_factory):
    from jou_lib.models.physical import PhysicsParams

    params = PhysicsParams(lever_left=(0.12, 0.05), lever_right=(0.12, -0.07))  # not the layout's
    return params, simulate_uncertainty(tmp_path_factory.mktemp("phys") / "out", seed=11, physics=params, loops=2)


def test_physics_files_and_topics(phys):
    from jou_lib.io.formats import read_physical_model

    params, sim = phys
    names = sorted(f.name for f in sim.out_dir.iterdir())
    assert "truth.yaml" in names and "truth_checkpoints.csv" in names and sim.truth_checkpoints.is_file()
    assert read_physical_model(sim.truth).params == params
    assert len(sim.bags) == 5 and sim.n_legs == 5 * 2 * 2
    present = bags.list_topics(sim.bags[0])
    assert present[U.TOPIC_LEICA_INTERMEDIATE] == "geometry_msgs/msg/PoseArray"
    cp = pd.read_csv(sim.truth_checkpoints)
    assert len(cp) == sim.n_legs * len(U.CHECKPOINTS_M)
    assert set(cp["checkpoint"]) == set(U.CHECKPOINTS_M) and (cp["distance"] >= cp["checkpoint"]).all()
    assert (cp["distance"] - cp["checkpoint"]).max() < 0.5 * 0.02 + 1e-9  # the first 50 Hz sample past it


def test_physics_legs_extract_unchanged_and_match_the_truth(phys):
    from jou_lib.pipeline.extract import extract_legs

    _, sim = phys
    df = extract_legs(sim.baglists)
    truth = pd.read_csv(sim.truth_legs)
    m = df.merge(truth, on=["bag", "loop", "direction"], suffixes=("", "_t"))
    assert len(m) == sim.n_legs and m["imu_ok"].all()
    for c, tol in (("e_x", 5e-4), ("e_y", 5e-4), ("e_theta", 2.5e-4)):
        assert np.abs(m[c] - m[f"{c}_t"]).max() < tol, c


def test_physics_truth_is_the_physics_of_the_triplet_frame(phys):
    """e of truth_legs.csv against the closed form: the mean lever-arm + odometry error, within the noise."""
    from jou_lib.models.physical import predict

    params, sim = phys
    legs = pd.read_csv(sim.truth_legs)
    for r in legs.itertuples():
        side = "LEFT" if (r.vtheta if r.vx > 0 else -r.vtheta) >= 0 else "RIGHT"
        mu, S = predict(params, r.vx, r.vtheta, r.d, side)
        z = (np.array([r.e_x, r.e_y, r.e_theta]) - mu) / np.sqrt(np.diag(S))
        assert np.all(np.abs(z) < 5), (r, z)


def test_physics_deterministic_and_errors(tmp_path, phys):
    from jou_lib.models.physical import PhysicsParams

    params, sim = phys
    again = simulate_uncertainty(tmp_path / "again", seed=11, physics=params, loops=2)
    assert again.truth_legs.read_bytes() == sim.truth_legs.read_bytes()
    assert again.truth_checkpoints.read_bytes() == sim.truth_checkpoints.read_bytes()
    with pytest.raises(JouError, match="either a truth file or physics"):
        simulate_uncertainty(tmp_path / "x", truth=_small_truth(tmp_path), physics=params)
    with pytest.raises(JouError, match="imu_faults"):
        simulate_uncertainty(tmp_path / "x", physics=params, imu_faults=1)
    with pytest.raises(JouError, match="q_theta"):
        simulate_uncertainty(tmp_path / "x", physics=PhysicsParams(q_theta=-1.0))
    with pytest.raises(JouError, match="readout"):
        simulate_uncertainty(tmp_path / "x", physics=PhysicsParams(r_theta=1e-6))
    with pytest.raises(JouError, match="checkpoints"):
        simulate_uncertainty(tmp_path / "x", physics=params, checkpoints=(-1.0,))
    assert not (tmp_path / "x").exists()
