"""``jou apply``, ``jou annotate`` and ``jou rosparam`` with the models of a robot that is not the thesis's
(issue 18, items 8-10): a forward-only model (quadratic in the curvature, in vθ at 0.1 m/s, or physical)
on a bag that also drives backward, and setups that group by measured velocity (the IndexError of
item 9) or by command.

Oracles: a bag of exact arcs (a small robot at 0.1 and 0.05 m/s, circles both ways, one backward
stretch), whose commands say exactly which odometry messages are backward; a model fitted to group
statistics that follow a quadratic law in κ exactly, so that the §7 covariance after driving an arc is
the law's Σ(κ) per d0 times the distance (linear scaling, 7.3) — the same per metre at both speeds for
one κ."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
import yaml

from jou_lib.cli import main
from jou_lib.core.geometry import quaternion_from_yaw
from jou_lib.core.statistics import GroupStats, cov_to_vec, vec_to_cov
from jou_lib.io.bags import write_bag
from jou_lib.io.bags.rewrite import read_covariances
from jou_lib.io.formats import read_model, write_model, write_physical_model
from jou_lib.io.setup import setup_from_dict
from jou_lib.models.physical import PhysicalModel, PhysicsParams
from jou_lib.models.quadratic import design_matrix, fit_model
from jou_lib.pipeline.annotate import annotate_bag
from jou_lib.pipeline.apply import apply_model, measured_velocities
from jou_lib.studies.published import PUBLISHED_MODEL

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
RATE = 50.0  # Hz, odometry
D0 = 0.5  # m
#: (v m/s, ω rad/s, duration s): circles both ways at 0.1 m/s, one at 0.05 m/s (κ = 1 again), a backward stretch
SEGMENTS = [(0.0, 0.0, 1.0), (0.1, 0.1, 8.0), (0.0, 0.0, 1.0), (0.1, -0.1, 8.0), (0.0, 0.0, 1.0), (0.05, 0.05, 8.0),
            (0.0, 0.0, 1.0), (-0.1, 0.0, 4.0), (0.0, 0.0, 1.0)]  # fmt: skip
STARTS = np.concatenate([[0.0], np.cumsum([d for *_, d in SEGMENTS])])
SIGMA0 = np.diag([1.0e-6, 2.0e-6, 4.0e-6])
SIGMA2 = np.diag([0.5e-6, 2.0e-6, 3.0e-6])
#: The law per d0: e = [2e-3 - 2e-3 κ², -4e-3 κ, -1e-2 κ], Σ = Σ0 + κ² Σ2.
X_LAW = np.column_stack([[-2e-3, 0.0, 2e-3], [0.0, -4e-3, 0.0], [0.0, -1e-2, 0.0],
                         np.stack([cov_to_vec(SIGMA2), np.zeros(6), cov_to_vec(SIGMA0)])])  # fmt: skip
ODOM, CMD = "/odom", "/cmd_vel"


def _sigma(kappa: float) -> np.ndarray:
    return vec_to_cov((design_matrix([kappa])[0] @ X_LAW)[3:])


def _odometry() -> pd.DataFrame:
    t = np.arange(0, STARTS[-1], 1 / RATE)
    P = np.zeros((len(t), 3))
    x = y = th = 0.0
    for (v, w, _), a in zip(SEGMENTS, STARTS):
        sel = (t >= a) & (t < a + _)
        s = t[sel] - a
        if abs(w) < 1e-12:
            P[sel] = np.column_stack([x + v * s * np.cos(th), y + v * s * np.sin(th), np.full(len(s), th)])
        else:
            P[sel] = np.column_stack([x + v / w * (np.sin(th + w * s) - np.sin(th)), y - v / w * (np.cos(th + w * s) - np.cos(th)), th + w * s])
        dur = _
        if abs(w) < 1e-12:
            x, y = x + v * dur * np.cos(th), y + v * dur * np.sin(th)
        else:
            x, y = x + v / w * (np.sin(th + w * dur) - np.sin(th)), y - v / w * (np.cos(th + w * dur) - np.cos(th))
            th = th + w * dur
    q = quaternion_from_yaw(P[:, 2])
    ns = T0 + np.round(t * NS).astype(np.int64)
    z = np.zeros(len(t))
    v_of = np.select([(t >= a) & (t < a + d) for (_, _, d), a in zip(SEGMENTS, STARTS)], [v for v, *_ in SEGMENTS])
    w_of = np.select([(t >= a) & (t < a + d) for (_, _, d), a in zip(SEGMENTS, STARTS)], [w for _, w, _ in SEGMENTS])
    df = pd.DataFrame({"stamp_ns": ns, "time_ns": ns, "x": P[:, 0], "y": P[:, 1], "z": z, "qx": q[:, 0], "qy": q[:, 1],
                       "qz": q[:, 2], "qw": q[:, 3], "vx": v_of, "vy": z, "vz": z, "wx": z, "wy": z, "wz": w_of})  # fmt: skip
    df.attrs.update(frame_id="odom", child_frame_id="base_link")
    return df


def _commands() -> pd.DataFrame:
    rows = []
    for (v, w, d), a in zip(SEGMENTS, STARTS):
        for s in np.arange(0, d, 0.1):
            rows.append((T0 + int(round((a + s) * NS)), v, w))
    ns, v, w = (np.array(c) for c in zip(*rows))
    z = np.zeros(len(ns))
    return pd.DataFrame({"stamp_ns": ns, "time_ns": ns, "vx": v, "vy": z, "vz": z, "wx": z, "wy": z, "wz": w})


def _setup(by: str, cmd: bool = True):
    topics = {"odom_filtered": ODOM} | ({"cmd_vel": CMD} if cmd else {})
    groups = {"by": "command"} if by == "command" else {"by": "measured", "vx_edges": [-0.2, -0.02, 0.02, 0.2],
                                                          "vtheta_edges": [-0.2, -0.02, 0.02, 0.2]}  # fmt: skip
    return {"name": f"small-{by}", "topics": topics, "reference": {"kind": "pose", "topic": "/mocap"},
            "legs": {"split": "distance", "length": D0}, "groups": groups}  # fmt: skip


def _law_groups(variable_speeds=((0.1, (-1.0, -0.5, 0.0, 0.5, 1.0)), (0.05, (-2.0, 0.0, 2.0)))) -> list[GroupStats]:
    out = []
    for v, ks in variable_speeds:
        for k in ks:
            y = design_matrix([k])[0] @ X_LAW
            out.append(GroupStats(f"v{v}", v, k * v, True, 20, 0, D0, *y, source="law"))
    return out


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    d = tmp_path_factory.mktemp("small_robot")
    bag = d / "run.bag"
    filt = _odometry()
    write_bag(bag, {ODOM: ("nav_msgs/msg/Odometry", filt), CMD: ("geometry_msgs/msg/Twist", _commands())})
    setups = {}
    for name, doc in (("command", _setup("command")), ("measured", _setup("measured"))):
        (d / f"{name}.yaml").write_text(yaml.safe_dump(doc))
        setups[name] = d / f"{name}.yaml"
    models = {"curvature": d / "curvature.yaml", "vtheta": d / "vtheta.yaml", "physical": d / "physical.yaml"}
    write_model(fit_model(_law_groups(), variable="curvature"), models["curvature"])
    write_model(fit_model(_law_groups(((0.1, (-1.0, -0.5, 0.0, 0.5, 1.0)),))), models["vtheta"])  # one speed: vθ
    write_physical_model(PhysicalModel(PhysicsParams(), D0, sides=("forward",)), models["physical"])
    t = (filt["time_ns"].to_numpy() - T0) / NS
    backward = (t >= STARTS[7]) & (t < STARTS[8])  # the command in force has vx < 0
    return d, bag, setups, models, filt, backward


def _cov(df):
    return vec_to_cov(df[["c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta"]].to_numpy())


def test_apply_with_measured_groups_runs_and_takes_the_odometrys_velocities(robot):
    """Item 9: a setup grouping by measured velocity (no cmd_vel) ended in an IndexError."""
    d, bag, _, _, filt, _ = robot
    setup = setup_from_dict(_setup("measured", cmd=False), source="m.yaml")
    df = apply_model(read_model(PUBLISHED_MODEL), bag, setup=setup)
    assert len(df) == len(filt) and df.attrs["velocity_source"] == "odometry" and df["applied"][1:].all()
    # the odometry's 0.1 m/s circles at 0.1 rad/s are curvature 1/m: 0.5 rad/s at the published model's 0.5 m/s
    assert any(re.search(r"(\d+) of \1 forward poses are measured at vtheta -0\.5 … 0\.5 rad/s, outside the fitted "
                         r"range \[-0\.2, 0\.2\]", n) for n in df.attrs["notes"])  # fmt: skip
    # measured velocities on the arc's interior: vθ exact, vx the chord's over the ≤ 0.5 s window (at most
    # κ²s²/24 = 1.04e-4 of v below it for s = 5 cm)
    t = (filt["time_ns"].to_numpy() - T0) / NS
    yaw = 2 * np.arctan2(filt["qz"], filt["qw"])
    vx, vth = measured_velocities(filt["stamp_ns"].to_numpy(), np.column_stack([filt["x"], filt["y"], yaw]))
    inner = (t > STARTS[1] + 0.3) & (t < STARTS[2] - 0.3)
    np.testing.assert_allclose(vth[inner], 0.1, rtol=1e-9)
    assert np.all(vx[inner] <= 0.1) and np.all(vx[inner] >= 0.1 * (1 - 0.05**2 / 24) - 1e-15)


def test_annotate_follows_the_setups_grouping_not_the_presence_of_cmd_vel(robot, tmp_path):
    d, bag, _, _, _, _ = robot
    for by, source in (("measured", "odometry"), ("command", "cmd_vel")):
        res = annotate_bag(read_model(PUBLISHED_MODEL), bag, tmp_path / f"{by}.bag", setup_from_dict(_setup(by), source="s.yaml"))
        assert res.annotation.velocity_source == source


@pytest.mark.parametrize("which", ["curvature", "vtheta", "physical"])
def test_apply_does_not_apply_a_one_sided_model_on_the_missing_side(robot, which, capsys):
    d, bag, setups, models, filt, backward = robot
    df = apply_model(models[which], bag, setup=setups["command"], update_distance=100.0)
    assert df.attrs["n_missing_side"] == int(backward.sum()) == 200
    assert any(f"{int(backward.sum())} of {len(filt)} poses are backward (vx < 0), a side the model does not have" in n
               for n in df.attrs["notes"])  # fmt: skip
    applied = df["applied"].to_numpy()
    assert not applied[backward].any() and applied[1:][~backward[1:]].all()
    S = _cov(df)
    np.testing.assert_array_equal(S[backward], np.broadcast_to(S[np.flatnonzero(backward)[0] - 1], S[backward].shape))  # Σ does not grow
    i0, i1 = np.flatnonzero(backward)[[0, -1]]
    for a, b in (("x", "ekf_x"), ("y", "ekf_y"), ("theta", "ekf_theta")):  # the increment passes through uncorrected
        c, e = df[a].to_numpy(), df[b].to_numpy()
        if a == "theta":
            np.testing.assert_allclose(c[i1] - c[i0 - 1], e[i1] - e[i0 - 1], atol=1e-12)
        else:
            assert abs(np.hypot(df["x"][i1] - df["x"][i0 - 1], df["y"][i1] - df["y"][i0 - 1])
                       - np.hypot(df["ekf_x"][i1] - df["ekf_x"][i0 - 1], df["ekf_y"][i1] - df["ekf_y"][i0 - 1])) < 1e-12
    assert main(["apply", str(models[which]), str(bag), "--out", str(d / f"p_{which}.csv"), "--setup", str(setups["command"])]) == 0
    assert "200 of 1650 poses are backward" in capsys.readouterr().err


@pytest.mark.parametrize("which", ["curvature", "vtheta"])
def test_the_covariance_per_metre_follows_the_curvature_at_both_speeds(robot, which):
    """Linear scaling (7.3): Σ after the three arcs = Σ_k Σ(κ_k) D_k / d0, D_k the distance of the steps
    into the messages under segment k's command (a stop's first step closes the arc before it: κ = 0),
    the third arc (0.05 m/s, 0.05 rad/s) at the same κ = 1 as the first — for the vθ model fitted at
    0.1 m/s because commands are mapped to its recorded speed."""
    d, bag, setups, models, filt, _ = robot
    df = apply_model(models[which], bag, setup=setups["command"], update_distance=100.0)
    t = (filt["time_ns"].to_numpy() - T0) / NS
    xy = filt[["x", "y"]].to_numpy()
    step = np.r_[0.0, np.hypot(*np.diff(xy, axis=0).T)]  # the step into each message, (7.1)
    D = [step[(t >= STARTS[k]) & (t < STARTS[k + 1])].sum() for k in range(6)]
    kappa = [w / v if v else 0.0 for v, w, _ in SEGMENTS[:6]]
    end = np.flatnonzero(t < STARTS[6])[-1]
    expect = sum(_sigma(k) * dk for k, dk in zip(kappa, D)) / D0
    np.testing.assert_allclose(_cov(df)[end], expect, rtol=1e-9, atol=1e-18)
    assert abs(D[5] - 0.4) < 3e-3 and abs(D[1] - 0.8) < 3e-3 and 0 < D[2] < 3e-3


def test_annotate_keeps_the_missing_sides_messages(robot, tmp_path, capsys):
    d, bag, setups, models, filt, backward = robot
    for which in ("curvature", "physical"):
        out = tmp_path / f"{which}.bag"
        assert main(["annotate", str(models[which]), str(bag), "--out", str(out), "--setup", str(setups["command"])]) == 0
        text, err = capsys.readouterr()
        assert "200 missing side" in text and "200 of 1650 messages are backward (vx < 0)" in err
        cov = read_covariances(out, ODOM)
        assert not cov["pose"][backward].any() and not cov["twist"][backward].any()  # write_bag's zeros kept
        assert (cov["pose"][~backward][:, 14] == 1e-6).all() and cov["pose"][~backward][:, 35].max() > 0  # annotated (z variance)
    # measured velocities: the backward stretch seen through the 0.5 s window of measured_velocities
    res = annotate_bag(models["curvature"], bag, tmp_path / "m.bag", setups["measured"])
    t = (filt["time_ns"].to_numpy() - T0) / NS
    inside = ((t > STARTS[7] + 0.25) & (t < STARTS[8] - 0.25)).sum()
    overlap = ((t > STARTS[7] - 0.25) & (t < STARTS[8] + 0.25)).sum()
    assert inside <= res.annotation.counts["missing_side"] <= overlap


def test_rosparam_with_a_one_sided_curvature_model(robot, capsys):
    d, _, setups, models, _, _ = robot
    out = d / "jou.yaml"
    assert main(["rosparam", str(models["curvature"]), "--out", str(out), "--scaling", "compounded"]) == 0
    assert "curvature.yaml has the forward side only" in capsys.readouterr().err
    doc = yaml.safe_load(out.read_text())["jou_odometry_uncertainty"]
    assert doc["variable"] == "curvature" and doc["sides"] == ["forward"] and "backward" not in doc
    assert set(doc["per_metre_noise"]) == {"curvature", "forward"}
    assert len(doc["per_metre_noise"]["forward"]) == 6 * len(doc["per_metre_noise"]["curvature"])
    for which in ("curvature", "physical"):
        args = ["rosparam", str(models[which]), "--for", "diff_drive_controller", "--out", str(d / f"dd_{which}.yaml")]
        assert main([*args, "--vx", "-0.1"]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and re.search(r"--vx: -0\.1 m/s is backward \(vx < 0\), a side the model does not have", err)
        assert main([*args, "--vx", "0.1", "--vtheta", "0.1"]) == 0
        assert "the forward side only" in (d / f"dd_{which}.yaml").read_text()
        assert f"{which}.yaml has the forward side only" in capsys.readouterr().err
    pose = next(iter(yaml.safe_load((d / "dd_curvature.yaml").read_text()).values()))["pose_covariance_diagonal"]
    S = _sigma(1.0) * 0.15 / D0  # κ = 0.1/0.1 = 1 over the 0.15 m update distance, linear (4.68)
    np.testing.assert_allclose([pose[0], pose[1], pose[5]], np.diag(S), rtol=1e-9)
    args = ["rosparam", str(models["curvature"]), "--for", "diff_drive_controller", "--out", str(d / "dd.yaml")]
    assert main([*args, "--vx", "0.1", "--vtheta", "0.3"]) == 1  # κ = 3 1/m, outside [-2, 2]
    assert "the curvature 3 1/m, outside the range the model was fitted on [-2, 2]" in capsys.readouterr().err
    assert main(["rosparam", str(models["curvature"]), "--for", "robot_localization", "--topic", "/odom", "--out", str(d / "rl.yaml")]) == 0
    text = (d / "rl.yaml").read_text()
    assert "the forward side only" in text and "backward (vx < 0) is a side the model does not have" in text


def test_stops_are_put_on_a_side_the_model_has():
    """A stop belongs to no side: with a backward-only model it is not counted as the missing forward side."""
    from jou_lib.models.quadratic import QuadraticModel
    from jou_lib.pipeline.apply import model_velocities

    back = fit_model([GroupStats(g.trajectory, -g.vx, g.vtheta, True, 20, 0, D0, *g.mean, *cov_to_vec(g.cov))
                      for g in _law_groups(((0.1, (-1.0, 0.0, 1.0)),))])  # fmt: skip
    assert isinstance(back, QuadraticModel) and back.sides == ("backward",)
    cmd = _commands()
    t = cmd["time_ns"].to_numpy()
    vx, vt, moving = model_velocities(back, t, t, np.zeros((len(t), 3)), cmd)
    assert not moving[0] and vx[0] < 0 and vt[0] == 0.0  # the first stop: backward, straight
    np.testing.assert_array_equal(vx[moving] > 0, cmd["vx"].to_numpy()[moving] > 0)
    np.testing.assert_allclose(vx[vx < 0], -0.1)  # the backward side's recorded speed, stops included
    np.testing.assert_allclose(vx[vx > 0], 0.5)  # a side the model lacks records none: the thesis's 0.5 m/s
