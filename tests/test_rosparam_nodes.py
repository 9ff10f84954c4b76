"""``jou rosparam --for diff_drive_controller | robot_localization`` (jou_lib.io.formats.rosparam_nodes):
YAML a ROS1 or ROS2 launch file loads unchanged, the parameter names the nodes read, and the numbers
against closed forms of the model."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from jou_lib.cli import main
from jou_lib.io.formats import read_stats, write_model, write_physical_model
from jou_lib.io.formats.rosparam_nodes import RL_STATE, diff_drive_params, node_parameter_file, robot_localization_params
from jou_lib.models.quadratic import fit_model
from jou_lib.models.physical import PhysicalModel, PhysicsParams
from jou_lib.studies.published import PUBLISHED_STATISTICS
from jou_lib.models.ros_covariance import UNUSED_VARIANCE
from jou_lib.core.statistics import vec_to_cov

#: A physical model without mean errors: its per-metre noise is diag(q) and, driven straight, its
#: compounded covariance over d is closed form (q_long d, q_lat d + q_θ d³/3, q_θ d).
STRAIGHT = PhysicalModel(PhysicsParams(scale=0.0, drift=0.0, turn_bias=0.0))


@pytest.fixture(scope="module")
def refit():
    return fit_model(read_stats(PUBLISHED_STATISTICS))


def _params(doc, ros):
    (node,) = doc
    body = doc[node]
    if ros == 2:
        assert list(body) == ["ros__parameters"]
        body = body["ros__parameters"]
    return node, body


def _xmlrpc_doubles(v):
    return isinstance(v, list) and len(v) == 6 and all(type(x) is float for x in v)


@pytest.mark.parametrize("ros", [1, 2])
def test_diff_drive_closed_form(tmp_path, ros):
    q = STRAIGHT.params
    path = tmp_path / "dd.yaml"
    write_physical_model(q, tmp_path / "p.yaml")
    assert main(["rosparam", str(tmp_path / "p.yaml"), "--out", str(path), "--for", "diff_drive_controller", "--ros", str(ros),
                 "--vx", "0.4", "--rate", "20", "--update-distance", "0.5", "--scaling", "compounded"]) == 0  # fmt: skip
    text = path.read_text()
    node, p = _params(yaml.safe_load(text), ros)
    assert node == "jackal_velocity_controller"  # the namespace of the setup's /jackal_velocity_controller/odom
    assert set(p) == {"pose_covariance_diagonal", "twist_covariance_diagonal"}
    assert all(_xmlrpc_doubles(p[k]) for k in p) and "1.0e-06" in text  # doubles, never ints
    d, u = 0.5, UNUSED_VARIANCE
    np.testing.assert_allclose(p["pose_covariance_diagonal"], [q.q_long * d, q.q_lat * d + q.q_theta * d**3 / 3, u, u, u, q.q_theta * d], rtol=1e-9)
    # per second: q |vx| / dt = q · 0.4 · 20
    np.testing.assert_allclose(p["twist_covariance_diagonal"], [q.q_long * 8, q.q_lat * 8, u, u, u, q.q_theta * 8], rtol=1e-12)
    assert text.startswith("# jou rosparam --for diff_drive_controller")


def test_diff_drive_quadratic_linear_is_the_model_over_the_update_distance(refit):
    for vx, vt in ((0.5, 0.0), (-0.5, 0.1), (0.25, 0.05)):
        doc = diff_drive_params(refit, 1, vx=vx, vtheta=vt, distance=0.15)
        pose = doc["jackal_velocity_controller"]["pose_covariance_diagonal"]
        vt_m = vt * 0.5 / abs(vx)  # the set point at the model's 0.5 m/s, same curvature
        S = vec_to_cov(refit.side(vx).evaluate(vt_m)[3:]) * 0.15 / refit.d0
        assert np.all(np.linalg.eigvalsh(S) >= 0)  # PSD here, so no projection
        np.testing.assert_allclose(np.array(pose)[[0, 1, 5]], np.diag(S), rtol=1e-12)
    assert list(diff_drive_params(refit, 2, node="/base_controller/")) == ["base_controller"]


@pytest.mark.parametrize("ros", [1, 2])
def test_robot_localization_snippet(tmp_path, refit, ros):
    write_model(refit, tmp_path / "m.yaml")
    path = tmp_path / "rl.yaml"
    assert main(["rosparam", str(tmp_path / "m.yaml"), "--out", str(path), "--for", "robot_localization", "--ros", str(ros)]) == 0
    text = path.read_text()
    node, p = _params(yaml.safe_load(text), ros)
    assert node == ("ekf_se" if ros == 1 else "ekf_filter_node")
    assert p["odom0"] == "/odometry/filtered" and p["two_d_mode"] is True
    assert p["odom0_differential"] is False and p["odom0_relative"] is False
    cfg = p["odom0_config"]
    assert len(cfg) == 15 == len(RL_STATE) and all(type(b) is bool for b in cfg)
    assert [RL_STATE[i] for i, b in enumerate(cfg) if b] == ["vx", "vy", "vyaw"]
    assert "var(vx, vy, vyaw)" in text  # the covariance to expect, in the comments
    assert list(robot_localization_params(refit, 1, topic="/wheel/odom", node="ekf")["ekf"].values())[1] == "/wheel/odom"


def test_bad_input(tmp_path, refit, capsys):
    write_model(refit, tmp_path / "m.yaml")
    m = str(tmp_path / "m.yaml")
    out = tmp_path / "p.yaml"
    for args, expect in (
        (["--ros", "2"], "--ros: applies to --for diff_drive_controller"),
        (["--for", "diff_drive_controller", "--vtheta", "0.5"], "outside the range it was fitted on"),
        (["--for", "diff_drive_controller", "--vx", "0"], "--vx: the nominal velocity"),
        (["--for", "diff_drive_controller", "--rate", "-1"], "--rate: must be > 0"),
        (["--for", "diff_drive_controller", "--topic", "/x"], "--topic: applies to --for robot_localization only"),
        (["--for", "robot_localization", "--vtheta", "0.1"], "--vtheta: applies to --for diff_drive_controller only"),
        (["--for", "robot_localization", "--node", "a b"], "--node: expected a node name"),
        (["--for", "robot_localization", "--setup", str(tmp_path / "none.yaml")], "none.yaml: no such file"),
    ):
        assert main(["rosparam", m, "--out", str(out), *args]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("jou: error: ") and expect in err, err
        assert not out.exists()
    with pytest.raises(Exception):
        node_parameter_file("amcl", refit)
