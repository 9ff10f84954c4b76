"""Interoperability (jou_lib.export): the ROS-parameter YAML, TUM files, and evo's relative pose
error on a simulated bag against jou's leg errors (skipped when evo is absent)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from jou_lib.cli import main
from jou_lib.io.formats import read_tum, rosparam_dict, ROSPARAM_NAMESPACE, write_rosparam, write_tum
from jou_lib.pipeline.trajectories import export_tum, reference_trajectories
from jou_lib.pipeline.legs import extract_bag_legs
from jou_lib.models.quadratic import COMPONENTS, fit_model
from jou_lib.models.physical import PhysicalModel, PhysicsParams
from jou_lib.studies.published import PUBLISHED_STATISTICS
from jou_lib.simulate import simulate_uncertainty
from jou_lib.io.formats import read_stats


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    return d, simulate_uncertainty(d / "sim", seed=9, physics=PhysicsParams(), loops=2)


def test_rosparam_keys(tmp_path):
    model = fit_model(read_stats(PUBLISHED_STATISTICS))
    doc = write_rosparam(model, tmp_path / "p.yaml", scaling="compounded")
    loaded = yaml.safe_load((tmp_path / "p.yaml").read_text())
    assert loaded == doc and list(loaded) == [ROSPARAM_NAMESPACE]
    ns = loaded[ROSPARAM_NAMESPACE]
    assert {"model", "scaling", "d0", "reference_speed", "update_distance", "imu_min_distance", "imu_min_difference",
            "topics", "components", "forward", "backward", "per_metre_noise"} == set(ns)  # fmt: skip
    assert ns["components"] == list(COMPONENTS) and ns["forward"]["e_y"] == [float(v) for v in model.forward.coefficients[:, 1]]
    q = ns["per_metre_noise"]
    assert len(q["forward"]) == 6 * len(q["vtheta"])
    phys = rosparam_dict(PhysicalModel(PhysicsParams()))[ROSPARAM_NAMESPACE]
    assert phys["model"] == "physical" and phys["lever_left"] == [-0.1, 0.22] and len(phys["q_per_metre"]) == 3

    def xmlrpc_ok(v):  # only types a ROS parameter server holds
        if isinstance(v, dict):
            return all(isinstance(k, str) and xmlrpc_ok(x) for k, x in v.items())
        if isinstance(v, list):
            return all(isinstance(x, (int, float)) for x in v) or all(isinstance(x, str) for x in v)
        return isinstance(v, (str, int, float, bool))

    assert xmlrpc_ok(loaded) and xmlrpc_ok(rosparam_dict(PhysicalModel(PhysicsParams())))


def test_tum_round_trip(tmp_path):
    t = np.array([1_554_109_200_000_000_000, 1_554_109_200_020_000_001], dtype=np.int64)
    P = np.array([[1.0, -2.0, 0.3], [1.5, 0.25, -3.0]])
    write_tum(tmp_path / "a.tum", t, P)
    t2, P2 = read_tum(tmp_path / "a.tum")
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_allclose(P2, P, atol=1e-15)
    first = [ln for ln in (tmp_path / "a.tum").read_text().splitlines() if not ln.startswith("#")][0]
    assert first.split()[0] == "1554109200.000000000" and len(first.split()) == 8


def test_reference_trajectories_give_the_legs(sim):
    _, res = sim
    bag = res.bags[2]
    tr = reference_trajectories(bag)
    legs, _ = extract_bag_legs(bag)
    from jou_lib.core.geometry import p, se2, se2_inv

    R = se2(*tr["reference"][1].T)
    F = se2(*tr["filtered"][1].T)
    e = p(se2_inv(se2_inv(R[:-1]) @ R[1:]) @ (se2_inv(F[:-1]) @ F[1:]))
    np.testing.assert_allclose(e, [[leg["e_x"], leg["e_y"], leg["e_theta"]] for leg in legs], atol=1e-12)


def test_evo_relative_pose_error_agrees_with_jou(sim, tmp_path):
    evo = pytest.importorskip("evo")
    from evo.core import metrics
    from evo.tools import file_interface

    _, res = sim
    for bag in res.bags[:3]:
        paths = export_tum(bag, tmp_path)
        ref = file_interface.read_tum_trajectory_file(str(paths[0]))
        est = file_interface.read_tum_trajectory_file(str(paths[1]))
        legs, _ = extract_bag_legs(bag)
        for relation, jou in (
            (metrics.PoseRelation.translation_part, [np.hypot(leg["e_x"], leg["e_y"]) for leg in legs]),
            (metrics.PoseRelation.rotation_angle_rad, [abs(leg["e_theta"]) for leg in legs]),
        ):
            rpe = metrics.RPE(relation, delta=1, delta_unit=metrics.Unit.frames, all_pairs=False)
            rpe.process_data((ref, est))
            np.testing.assert_allclose(rpe.error, jou, atol=1e-9), evo.__version__


def test_cli_tum_and_rosparam(sim, capsys):
    d, res = sim
    assert main(["tum", str(res.bags[0]), "--out", str(d / "tum")]) == 0
    assert len(list((d / "tum").glob("*.tum"))) == 3
    assert main(["rosparam", str(res.truth), "--out", str(d / "rp.yaml"), "--scaling", "compounded"]) == 0
    assert yaml.safe_load((d / "rp.yaml").read_text())[ROSPARAM_NAMESPACE]["model"] == "physical"
    assert main(["rosparam", str(d / "missing.yaml"), "--out", str(d / "rp2.yaml")]) == 1
    assert "missing.yaml: no such file" in capsys.readouterr().err and not (d / "rp2.yaml").exists()
