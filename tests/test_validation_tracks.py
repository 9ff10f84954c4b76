"""Leg tracks from physics-mode bags (jou_lib.studies.validation.extract_tracks): the intermediate Leica
measurements are extracted with their own function, agree with the simulator's truth, and the
accumulator run over them gives consistent NEES for the model the bags were made from."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.io.bags import list_topics
from jou_lib.errors import JouError
from jou_lib.models.physical import PhysicalModel, PhysicsParams
from jou_lib.simulate import simulate_uncertainty
from jou_lib.simulate import uncertainty as U
from jou_lib.studies import validation as V

PARAMS = PhysicsParams(lever_left=(0.15, 0.03), lever_right=(0.15, -0.03), q_theta=6e-6)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    return simulate_uncertainty(tmp_path_factory.mktemp("phys") / "out", seed=4, physics=PARAMS, loops=2)


@pytest.fixture(scope="module")
def tracks(sim):
    return V.extract_tracks(sim.baglists)


def test_tracks_match_the_truth(sim, tracks):
    assert len(tracks) == sim.n_legs
    cp = pd.read_csv(sim.truth_checkpoints)
    legs = pd.read_csv(sim.truth_legs)
    for t in tracks:
        assert t.imu_ok and len(t.index) == 3 and np.all(np.diff(t.index) > 0)
        np.testing.assert_allclose(t.T_odo[0], np.eye(3), atol=1e-12)
        sub = cp[(cp.bag == t.bag) & (cp.loop == t.loop) & (cp.direction == t.direction)]
        end = legs[(legs.bag == t.bag) & (legs.loop == t.loop) & (legs.direction == t.direction)]
        want = np.vstack([sub[["e_x", "e_y", "e_theta"]].to_numpy(), end[["e_x", "e_y", "e_theta"]].to_numpy()])
        np.testing.assert_allclose(t.errors, want, atol=5e-4)  # the Leica's noise
        np.testing.assert_allclose(t.distance, list(sub["distance"] * (1 + PARAMS.scale)) + [3.0 * (1 + PARAMS.scale)], atol=0.012)
    legs_tab = V.tracks_legs(tracks)
    assert (legs_tab.groupby(["trajectory", "direction"]).size() == 2).all()


def test_accumulated_truth_is_consistent_on_the_bags(tracks):
    tab, res = V.consistency_table({"truth": PhysicalModel(PARAMS)}, tracks, ("compounded", "linear"), return_residuals=True)
    comp = tab[tab.scaling == "compounded"]
    assert len(comp) == 3 and (comp["n"] == 20).all()
    # 20 legs: loose bounds, the truth's NEES is of order 3
    assert (comp["anees"] < 6).all() and (comp["anees"] > 1).all(), comp
    assert {"r_x", "r_y", "r_theta", "s_xx", "nees"} <= set(res.columns)


def test_bags_without_intermediate_measurements(tmp_path, sim):
    from jou_lib.models.quadratic import fit_model
    from jou_lib.io.formats import write_model
    from jou_lib.studies.published import PUBLISHED_STATISTICS
    from jou_lib.io.formats import read_stats

    m = tmp_path / "m.yaml"
    write_model(fit_model(read_stats(PUBLISHED_STATISTICS)), m)
    plain = simulate_uncertainty(tmp_path / "plain", seed=1, truth=m, loops=1)
    tr = V.extract_tracks(plain.baglists[:1])
    assert len(tr) == 2 and all(len(t.index) == 1 for t in tr)  # only the leg end
    assert U.TOPIC_LEICA_INTERMEDIATE not in list_topics(plain.bags[0])
    with pytest.raises(JouError, match="no such"):
        V.extract_tracks(tmp_path / "missing.baglist")


def test_physics_dataset_is_made_once(tmp_path):
    params = PhysicsParams()
    first = V.physics_dataset(tmp_path / "d", params, seed=3, loops=1, checkpoints=(1.5,))
    stamp = {p: p.stat().st_mtime_ns for p in (tmp_path / "d").iterdir()}
    again = V.physics_dataset(tmp_path / "d", params, seed=3, loops=1, checkpoints=(1.5,))
    assert first == again and len(first) == 5
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "d").iterdir()} == stamp  # reused, not rewritten
    other = V.physics_dataset(tmp_path / "d", params, seed=4, loops=1, checkpoints=(1.5,))
    from jou_lib.simulate import source_fingerprint

    assert other == first and (tmp_path / "d" / ".complete").read_text().endswith(f"(1.5,), {source_fingerprint()!r})")
    # made by other simulator code (an older fingerprint in the marker): made anew
    marker = tmp_path / "d" / ".complete"
    marker.write_text(marker.read_text().replace(source_fingerprint(), "0" * 16))
    stamp = {p: p.stat().st_mtime_ns for p in (tmp_path / "d").iterdir() if p.suffix == ".bag"}
    V.physics_dataset(tmp_path / "d", params, seed=4, loops=1, checkpoints=(1.5,))
    assert all(p.stat().st_mtime_ns != t for p, t in stamp.items()) and source_fingerprint() in marker.read_text()
    tr = V.extract_tracks(other[:1])
    assert all(len(t.index) == 2 for t in tr)  # one checkpoint at 1.5 m and the leg end


def test_the_simulator_puts_the_reference_at_the_lever_arm(tmp_path):
    """A lever arm like the one fitted to the published statistics (ahead of the centre, near the centre
    line): with noise-free odometry the legs extracted from the bags have exactly the mean error of
    jou_lib.models.physical (eq. (L) plus scale, drift, turn bias), up to the Leica's noise — so the facing
    triplet's reflector 3 sits where ℓ says and the legs are still found."""
    from jou_lib.pipeline.legs import extract_bag_legs
    from jou_lib.models.physical import predict_mean, side_of_group

    params = PhysicsParams(lever_left=(0.16, 0.03), lever_right=(0.16, -0.03), scale=0.014, drift=-0.004,
                           turn_bias=-0.018, q_long=0.0, q_lat=0.0, q_theta=0.0)  # fmt: skip
    res = simulate_uncertainty(tmp_path / "geom", seed=2, physics=params, loops=1, checkpoints=())
    old = PhysicsParams(scale=params.scale, drift=params.drift, turn_bias=params.turn_bias)  # the Jackal setup's layout
    n = far = 0
    for bag in res.bags:
        legs, _ = extract_bag_legs(bag)
        assert len(legs) == 2
        for leg in legs:
            side = side_of_group(leg["vx"], leg["vtheta"])
            got = np.array([leg["e_x"], leg["e_y"], leg["e_theta"]])
            want = predict_mean(params, leg["vx"], leg["vtheta"], 3.0, side)
            # the Leica's noise (≈ 20 µm per coordinate) moves the heading of a 0.4 m triplet by ≈ 0.07 mrad
            np.testing.assert_allclose(got[:2], want[:2], atol=1e-3)
            assert abs(got[2] - want[2]) < 5e-4
            far += np.abs(predict_mean(old, leg["vx"], leg["vtheta"], 3.0, side) - want)[:2].max() > 0.01
            n += 1
    assert n == 10 and far >= 8  # the test can tell the layouts apart
    # the bag's facing triplet: reflector 3 at the lever arm, the triplet shifted rigidly (same shape)
    from jou_lib.io.setup import default_setup

    jackal = default_setup().reference
    for side in ("LEFT", "RIGHT"):
        legs = U._Legs(np.array([0.5]), np.array([0.1]), np.array([3.0]), np.zeros((1, 3)), np.zeros((1, 3)),
                       np.zeros(1, bool), np.ones(1, np.int64), True)  # fmt: skip
        b = U._Bag(legs, np.eye(3), side, jackal.reflectors, params, np.random.default_rng(0), ())
        layout = jackal.triplet(side)
        np.testing.assert_allclose(b.triplet_R[2, :2], params.lever(side), atol=1e-15)
        np.testing.assert_allclose(b.triplet_R - b.triplet_R[2], layout - layout[2], atol=1e-15)
