"""Tests of jou_lib.simulate.vive_leica and jou_lib.pipeline.vive: experiment 2 (thesis §6.3, §4.5).

Oracles: the simulator's true ``T_L_V`` (known by construction), scipy's ``align_vectors`` for
the guidance calibration (4.40)–(4.42), and the thesis's figure 6.16: errors growing with the
distance from the calibration pose, the largest ≈ 90 mm, 24 stops of an 8 × 3 grid.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy.spatial.transform import Rotation
from scipy.stats import spearmanr

from jou_lib.pipeline import vive
from jou_lib.io.bags import read_topics
from jou_lib.core.geometry import se3, se3_inv
from jou_lib.simulate import vive_leica as vl
from jou_lib.io.setup import SIDES, default_setup

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml
REFLECTORS_R = np.vstack([JACKAL.reference.triplet(s) for s in SIDES])  # reflectors 1-6



def _tables(sim: dict) -> dict[str, pd.DataFrame]:
    return {JACKAL.topics.vive: sim["vive"], JACKAL.reference.topic: sim["leica"]}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("vive_leica")
    paths = vl.simulate_vive_leica(out, seed=0)
    return out, paths, vive.vive_errors(out)


def test_files(written):
    out, paths, errors = written
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["vive_leica.bag", "reflectors_T.csv", "vive_leica.yaml", "truth_vive_leica.csv"]
    )
    meta = yaml.safe_load(paths["setup"].read_text())
    assert meta["side"] == "RIGHT" and meta["triplet"] == [4, 5, 6] and meta["bag"] == "vive_leica.bag"
    tables = read_topics(paths["bag"], [JACKAL.topics.vive, JACKAL.reference.topic, JACKAL.topics.guidance])
    assert len(tables[JACKAL.reference.topic]) == 24
    assert tables[JACKAL.reference.topic].attrs["n_poses"] == 3
    assert tables[JACKAL.topics.guidance].attrs["n_poses"] == 6
    assert tables[JACKAL.topics.vive].attrs["frame_id"] == "vive"
    truth = pd.read_csv(paths["truth"])
    assert len(truth) == 24
    assert sorted(zip(truth["marker_col"], truth["marker_row"])) == [(i, j) for i in range(8) for j in range(3)]
    assert np.ptp(truth["x_W"]) == pytest.approx(3.5, abs=0.1) and np.ptp(truth["y_W"]) == pytest.approx(2.0, abs=0.1)


def test_reflectors_in_tracker_frame(written):
    _, paths, _ = written
    rT = vive.read_reflectors_T(paths["reflectors_T"])
    expect = REFLECTORS_R - JACKAL.tracker_in_base[:3, 3]  # T_R_TRACKER is a pure translation
    assert rT == pytest.approx(expect, abs=1e-12)


def test_errors_grow_with_distance_to_about_90_mm(written):
    _, _, e = written
    assert len(e) == 24
    assert e["error"].iloc[0] < 1e-3  # the calibration stop
    far = int(np.argmax(e["distance"]))
    assert e["distance"].iloc[far] == pytest.approx(np.hypot(3.5, 2.0), abs=0.1)
    assert e["error"].iloc[far] == pytest.approx(0.090, abs=0.020)
    assert e["error"].max() == pytest.approx(0.090, abs=0.020)
    assert spearmanr(e["distance"], e["error"]).statistic > 0.8
    # good enough to guide the Leica (well within a reflector's acceptance), not as a reference
    assert 0.02 < e["error"].median() < 0.09
    v = e[["v_x", "v_y", "v_z"]].to_numpy()
    c = e[["c_x", "c_y", "c_z"]].to_numpy()
    ch = e[["chat_x", "chat_y", "chat_z"]].to_numpy()
    assert v == pytest.approx(ch - c, abs=1e-12)  # eq. (6.2) without the ×25


def test_dir_bag_and_tables_agree(written):
    out, paths, e_dir = written
    rT = vive.read_reflectors_T(paths["reflectors_T"])
    e_bag = vive.vive_errors(paths["bag"], rT, side="RIGHT")
    pd.testing.assert_frame_equal(e_dir, e_bag)
    sim = vl.simulate_stops(0)
    e_tab = vive.vive_errors(_tables(sim), sim["reflectors_T"])
    assert e_tab["error"].to_numpy() == pytest.approx(e_dir["error"].to_numpy(), abs=1e-9)


def test_guidance_topic_matches_the_analysis(written):
    """The recorded guidance estimates (calibrated by the simulated tool) equal the analysis's."""
    _, paths, e = written
    g = read_topics(paths["bag"], [JACKAL.topics.guidance])[JACKAL.topics.guidance]
    est = g[[f"{c}{i}" for i in (4, 5, 6) for c in "xyz"]].to_numpy().reshape(-1, 3, 3).mean(axis=1)
    # the guidance is published 1 s before (after, at the first stop) the Leica: the robot stands
    # still, so only the Vive's jitter differs
    assert np.abs(est - e[["chat_x", "chat_y", "chat_z"]].to_numpy()).max() < 0.005


def test_noise_free_calibration_recovers_T_L_V_exactly():
    sim = vl.simulate_stops(0, noise=False)
    e = vive.vive_errors(_tables(sim), sim["reflectors_T"])
    T = np.array(e.attrs["T_L_V"])
    assert T == pytest.approx(sim["T_L_V"], abs=1e-9)
    # independent oracle: scipy's alignment of the triplet (4.40)–(4.41), then (4.42)
    rT = sim["reflectors_T"][[3, 4, 5]]
    rL = sim["leica"][[f"{c}{i}" for i in (1, 2, 3) for c in "xyz"]].to_numpy()[0].reshape(3, 3)
    cA, cB = rT.mean(axis=0), rL.mean(axis=0)
    rot, _ = Rotation.align_vectors(rL - cB, rT - cA)
    R = rot.as_matrix()
    T_L_T = se3(R, cB - R @ cA)
    v0 = sim["vive"].iloc[int(np.searchsorted(sim["vive"]["stamp_ns"], sim["leica"]["stamp_ns"].iloc[0], "right")) - 1]
    T_V_T0 = se3(Rotation.from_quat(v0[["qx", "qy", "qz", "qw"]].to_numpy(float)).as_matrix(), v0[["x", "y", "z"]].to_numpy(float))
    assert T_L_T @ se3_inv(T_V_T0) == pytest.approx(sim["T_L_V"], abs=1e-9)


def test_perfect_vive_gives_zero_errors():
    cfg = dataclasses.replace(vl.ViveLeicaConfig(), far_error_m=0.0, rot_error_deg_per_m=0.0)
    sim = vl.simulate_stops(3, cfg, noise=False)
    e = vive.vive_errors(_tables(sim), sim["reflectors_T"])
    assert e["error"].max() < 1e-9
    assert e["max_reflector_error"].max() < 1e-9


def test_leica_noise_model():
    assert vl.leica_sigma(0.0) == pytest.approx(7e-6)
    assert vl.leica_sigma(10.0) == pytest.approx(37e-6)
    sim = vl.simulate_stops(0)
    clean = vl.simulate_stops(0, noise=False)
    cols = [f"{c}{i}" for i in (1, 2, 3) for c in "xyz"]
    d = sim["leica"][cols].to_numpy() - clean["leica"][cols].to_numpy()
    assert 5e-6 < d.std() < 4e-5  # µm-level, ranges of 3–6 m


def test_deterministic_per_seed():
    a, b, c = vl.simulate_stops(1), vl.simulate_stops(1), vl.simulate_stops(2)
    for k in ("vive", "leica", "guidance", "truth"):
        pd.testing.assert_frame_equal(a[k], b[k])
    assert not np.allclose(a["truth"]["x_W"], c["truth"]["x_W"])


def test_errors_reports_bad_input(tmp_path):
    from jou_lib.errors import JouError

    sim = vl.simulate_stops(0)
    with pytest.raises(JouError):
        vive.vive_errors({JACKAL.topics.vive: sim["vive"]}, sim["reflectors_T"])
    with pytest.raises(JouError):
        vive.vive_errors(_tables(sim), sim["reflectors_T"], calibration_stop=24)
    bad = tmp_path / "reflectors_T.csv"
    bad.write_text("reflector,x,y\n1,0,0\n")
    with pytest.raises(JouError):
        vive.read_reflectors_T(bad)
