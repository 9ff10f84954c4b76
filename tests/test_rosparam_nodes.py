"""``jou rosparam --for diff_drive_controller | robot_localization`` (jou_lib.io.formats.rosparam_nodes):
YAML a ROS1 or ROS2 launch file loads unchanged, the parameter names the nodes read, and the numbers
against closed forms of the model."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from _cli import one_error  # noqa: E402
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
    args = ["rosparam", str(tmp_path / "m.yaml"), "--out", str(path), "--for", "robot_localization", "--ros", str(ros)]
    assert main(args + ["--topic", "/jackal_velocity_controller/odom"]) == 0
    text = path.read_text()
    node, p = _params(yaml.safe_load(text), ros)
    assert node == ("ekf_se" if ros == 1 else "ekf_filter_node")
    assert p["odom0"] == "/jackal_velocity_controller/odom" and p["two_d_mode"] is True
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


def test_robot_localization_is_not_given_its_own_output(tmp_path, refit, capsys):
    """Issue 20 item 11: robot_localization publishes odometry/filtered; the thesis's odometry under
    test is /odometry/filtered, so as odom0 a node would subscribe to itself. The default is the
    setup's odometry only where it is not the filter's output (in any namespace); else --topic is
    required, and the error says why and what to give."""
    write_model(refit, tmp_path / "m.yaml")
    out = tmp_path / "rl.yaml"
    base = ["rosparam", str(tmp_path / "m.yaml"), "--for", "robot_localization", "--out", str(out)]
    one_error(main(base), capsys.readouterr().err, "--topic", "/odometry/filtered", "robot_localization's own output",
               "subscribe to itself", "/jackal_velocity_controller/odom")  # the setup's odom_raw is suggested
    assert not out.exists()
    for topic, refused in (("/robot1/odometry/filtered", True), ("odometry/filtered", True), ("/odom", False),
                           ("/odometry/filtered_wheels", False), ("/wheel/odometry", False)):  # fmt: skip
        setup = tmp_path / "s.yaml"
        setup.write_text(yaml.safe_dump({"name": "s", "topics": {"odom_filtered": topic, "cmd_vel": "/cmd_vel"},
                                         "reference": {"kind": "pose", "topic": "/mocap"},
                                         "legs": {"split": "distance", "length": 0.5}}))  # fmt: skip
        code = main([*base, "--setup", str(setup)])
        if refused:
            one_error(code, capsys.readouterr().err, "--topic", topic)
            assert not out.exists()
        else:
            assert code == 0, capsys.readouterr().err
            assert _params(yaml.safe_load(out.read_text()), 1)[1]["odom0"] == topic
            out.unlink()
    # given explicitly, the topic is the user's (e.g. a node in another namespace, remapped)
    assert main([*base, "--topic", "/odometry/filtered"]) == 0
    assert _params(yaml.safe_load(out.read_text()), 1)[1]["odom0"] == "/odometry/filtered"


@pytest.mark.parametrize("ros, node, key", [
    (2, "/**", "/**"), (2, "**", "/**"), (2, "/**/ekf_filter_node", "/**/ekf_filter_node"),
    (2, "/robot1/ekf_filter_node", "/robot1/ekf_filter_node"), (2, "robot1/ekf_filter_node", "/robot1/ekf_filter_node"),
    (2, "ekf", "ekf"), (1, "/robot1/ekf_se", "robot1/ekf_se"), (1, "ekf_se/", "ekf_se"),
])  # fmt: skip
def test_namespaced_and_wildcard_nodes(tmp_path, refit, capsys, ros, node, key):
    """Issue 20 item 14: --node '/**' wrote the right key but said 'node **'. The key is written as rcl
    matches it (ROS 2: a namespace or a wildcard fully qualified) and the summary names it so."""
    write_model(refit, tmp_path / "m.yaml")
    out = tmp_path / "p.yaml"
    assert main(["rosparam", str(tmp_path / "m.yaml"), "--for", "robot_localization", "--ros", str(ros), "--node", node,
                 "--topic", "/wheel/odom", "--out", str(out)]) == 0  # fmt: skip
    assert f"for node {key} (ROS{ros})" in capsys.readouterr().out
    assert _params(yaml.safe_load(out.read_text()), ros)[0] == key


@pytest.mark.parametrize("ros, node", [(1, "/**"), (1, "*"), (2, "a b"), (2, "/ns//node"), (2, "1node"), (2, "/"), (2, "ns/***")])
def test_bad_node_names(tmp_path, refit, capsys, ros, node):
    write_model(refit, tmp_path / "m.yaml")
    out = tmp_path / "p.yaml"
    code = main(["rosparam", str(tmp_path / "m.yaml"), "--for", "diff_drive_controller", "--ros", str(ros), "--node", node,
                 "--out", str(out)])  # fmt: skip
    one_error(code, capsys.readouterr().err, "--node: expected a node name", "ROS 1 has no wildcards" if ros == 1 else "wildcards")
    assert not out.exists()


def _edit_model(src: Path, dst: Path, old: str, new: str) -> Path:
    text = src.read_text()
    assert old in text, old
    dst.write_text(text.replace(old, new, 1))
    return dst


def test_a_model_file_with_absurd_numbers(tmp_path, refit, capsys):
    """Issue 20 items 6 and 10: coefficients that are booleans, .inf, too large for a float or lists of
    the wrong length are refused naming the key; coefficients at 1e308 (a float, but absurd) and options
    such as --vx 1e308 give a one-line error where a parameter would not be finite, never a NaN in the
    file, and no raw numpy warning (here: any warning fails the test)."""
    good = tmp_path / "m.yaml"
    write_model(refit, good)
    line = next(ln for ln in good.read_text().splitlines() if ln.strip().startswith("e_x: ["))
    a, b, c = (x.strip() for x in line.split("[")[1].rstrip("]").split(","))
    for new, expect in ((f"e_x: [true, {b}, {c}]", "expected a number, got True"),
                        (f"e_x: [.inf, {b}, {c}]", "not finite"), (f"e_x: [1e999, {b}, {c}]", "not finite"),
                        (f"e_x: [{a}, {b}]", "expected a list [a, b, c]"), (f"e_x: [{a}, {b}, {c}, 1.0]", "expected a list [a, b, c]"),
                        (f'e_x: ["{a}", {b}, {c}]', "expected a number")):  # fmt: skip
        bad = _edit_model(good, tmp_path / "bad.yaml", line.strip(), new)
        for node in ("jou", "diff_drive_controller", "robot_localization"):
            out = tmp_path / "p.yaml"
            one_error(main(["rosparam", str(bad), "--for", node, "--topic" if node == "robot_localization" else "--out",
                             *(["/odom", "--out"] if node == "robot_localization" else []), str(out)]),
                       capsys.readouterr().err, "bad.yaml: forward.coefficients.e_x", expect)  # fmt: skip
            assert not out.exists()
    cxx = next(ln for ln in good.read_text().splitlines() if ln.strip().startswith("c_xx: ["))
    huge = _edit_model(good, tmp_path / "huge.yaml", cxx.strip(), "c_xx: [1.0e+308, 1.0e+308, 1.0e+308]")
    out = tmp_path / "p.yaml"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for scaling in ("linear", "compounded"):  # the coefficients as parameters (and Q from them): finite numbers
            assert main(["rosparam", str(huge), "--scaling", scaling, "--out", str(out)]) == 0
            text = out.read_text()
            assert "e+30" in text and ".nan" not in text and ".inf" not in text
            out.unlink()
        capsys.readouterr()
        for args in (["--for", "diff_drive_controller"], ["--for", "robot_localization", "--topic", "/odom"]):
            one_error(main(["rosparam", str(huge), *args, "--out", str(out)]), capsys.readouterr().err, "huge.yaml", "absurd values")
            assert not out.exists()
        m = str(good)
        for args, expect in ((["--vx", "1e308"], "--vx/--rate: 1e+308 m/s at 50 Hz gives a twist covariance beyond"),
                             (["--vx", "1e-300", "--vtheta", "1e10"], "--vtheta: 1e+10 rad/s at 1e-300 m/s is a curvature beyond"),
                             (["--vtheta", "nan"], "--vtheta: must be a finite number")):  # fmt: skip
            one_error(main(["rosparam", m, "--for", "diff_drive_controller", *args, "--out", str(out)]), capsys.readouterr().err, expect)
            assert not out.exists()
        # extreme, but representable: a correct result
        for args in (["--vx", "1e-300", "--vtheta", "1e-301"], ["--update-distance", "1e300"], ["--rate", "1e-300"]):
            assert main(["rosparam", m, "--for", "diff_drive_controller", *args, "--out", str(out)]) == 0
            p = _params(yaml.safe_load(out.read_text()), 1)[1]
            assert all(math.isfinite(v) for v in p["pose_covariance_diagonal"] + p["twist_covariance_diagonal"])
