"""The command matrix (issue 18 item 9): every command on every kind of setup, each cell either
working — exit 0 and a sane output, checked against a known answer where there is one — or refusing
in one line ``jou: error: <where>: <what>`` with exit 1 and nothing written.

Setups: the reference {triplets, pose topic, pose TUM file, pose session} × the legs {events, distance} × the groups
{command, measured}; commands: extract, stats, fit, apply, annotate, tum, export, rosparam (jou's
namespace and diff_drive_controller) and rosparam --for robot_localization (its default odom0). The
recordings are written once per module: the triplets by ``jou simulate uncertainty`` (three
trajectories of the thesis's truth, 5 loops), the pose references by :mod:`synth_robot` (a
differential drive at 0.2 m/s straight and on circles at ±0.5 rad/s, odometry 1 % long and turning 2 %
too much, a mocap at 100 Hz with 0.3 mm of jitter; its commands on /cmd_vel at 10 Hz), once with the
mocap on a topic and once as a TUM file beside the bag, and three runs of one session (a marker body
in base_link, a mocap clock 500 ppm fast and starting seconds apart from the robot's). LEGS, STATS and MODEL are made once per
working setup and reused by the other commands' cells.

What each cell does, and why (the decisions):

=============================  ==========================================================================
setup                          every command
=============================  ==========================================================================
triplets, events, command      works (the thesis's setup); rosparam --for robot_localization refuses
                               without --topic: the odometry under test, /odometry/filtered, is
                               robot_localization's own output (a node would subscribe to itself)
triplets, events, measured     refuses (groups.by): triplets are measured at the stops, so the mean
                               velocity between two measurements includes the standstills (3 m in 9 s
                               for a 0.5 m/s leg) and the chord is not the path: not the robot's velocity
triplets, distance, *          refuses (legs.split): the path between two stops is unknown to a
                               reference measured only at the stops
pose topic / TUM, events, *    refuses (legs.split): a pose reference streams samples; a leg from one
                               message to the next would last one sample period
pose topic / TUM, distance, *  works: extract (legs against the recording's closed-form truth), stats
                               (the three groups), fit (a forward-only model: the robot never reverses),
                               apply, annotate (every message annotated: with measured groups the range
                               is the bins' edges, so the odometry's own 2 % over-turning stays inside),
                               tum, export, rosparam (all three)
pose session, events, *        refuses (legs.split), as above
pose session, distance, *      works, as a pose topic: three runs of one session (``session.by: pattern``)
                               with ``auto`` body, clock offset and rate, given to one extract: the legs
                               against each run's truth, the session's rate against the truth within its
                               stated precision, the pooled body within 1 mm and 0.1 deg, no run named;
                               the one-bag commands on one run (aligned alone)
=============================  ==========================================================================

A refusal at setup load is the rule of every command ("a broken --setup is refused by every command,
also where the command would not need it"); the inputs of a refused setup's cells are the working
setup's of the same reference, so only the setup can be the cause. The cells run the real command
line (:func:`jou_lib.cli.main`) in this process.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))
import synth_robot as sr  # noqa: E402

from _cli import one_error, run  # noqa: E402
from jou_lib.core.geometry import yaw_from_quaternion  # noqa: E402
from jou_lib.io.bags import read_topics, write_bag  # noqa: E402
from jou_lib.io.formats import read_legs, read_model, read_stats  # noqa: E402
from jou_lib.io.formats.tum import write_tum  # noqa: E402
from jou_lib.io.setup import DEFAULT_SETUP  # noqa: E402
from jou_lib.studies.published import PUBLISHED_STATISTICS  # noqa: E402

REFS = ("triplets", "pose_topic", "pose_tum", "pose_session")
SPLITS = ("events", "distance")
GROUPS = ("command", "measured")
COMMANDS = ("extract", "stats", "fit", "apply", "annotate", "tum", "export", "rosparam", "rosparam_rl")
SETUPS = [(r, s, g) for r in REFS for s in SPLITS for g in GROUPS]

#: The setups refused at load: (the key, words of the error) — the module docstring's table.
REFUSED = {
    ("triplets", "events", "measured"): ("groups.by", "triplets are measured only at the stops"),
    ("triplets", "distance", "command"): ("legs.split", "triplets are measured only at the stops"),
    ("triplets", "distance", "measured"): ("legs.split", "triplets are measured only at the stops"),
    **{(r, "events", g): ("legs.split", "a pose reference streams samples") for r in REFS[1:] for g in GROUPS},
}
#: Cells of working setups that refuse, and why.
REFUSED_CELLS = {
    ("triplets", "events", "command", "rosparam_rl"): ("--topic", "robot_localization's own output"),
}

V, W = 0.2, 0.5  # m/s, rad/s of the pose recordings
#: The session's runs (pose_session): one marker body and one clock rate, each run its own clock offset.
SESSION_BODY, SESSION_RATE, SESSION_PATTERN = (0.04, -0.01, 0.3), 1.0005, "^(lab)_"
SESSION_RUNS = {"lab_run1.bag": 1_500_000_000, "lab_run2.bag": -800_000_000, "lab_run3.bag": 2_200_000_000}  # ns: its epoch
D0 = 0.5
VX_EDGES = [0.1, 0.3]
VTHETA_EDGES = [-0.6, -0.4, -0.05, 0.05, 0.4, 0.6]  # centres -0.5, 0, +0.5: the driven ones (±0.225: a turn's ramp)


def no_error(code: int, err: str) -> None:
    assert code == 0, err
    assert "Traceback" not in err and "Warning" not in err and "jou: error" not in err, err


# --- the recordings ---------------------------------------------------------------------------------


def _commands(drive: sr.Drive, hz: float = 10.0) -> pd.DataFrame:
    """geometry_msgs/Twist set points of the drive's segments (what a teleop script sends)."""
    t = np.arange(0.0, drive.duration, 1.0 / hz)
    ends = np.cumsum([d for *_, d in drive.segments])
    k = np.minimum(np.searchsorted(ends, t, side="right"), len(drive.segments) - 1)
    ns = sr.T0 + np.round(t * 1e9).astype(np.int64)
    z = np.zeros(len(t))
    return pd.DataFrame({"stamp_ns": ns, "time_ns": ns, "vx": [drive.segments[i][0] for i in k], "vy": z, "vz": z,
                         "wx": z, "wy": z, "wz": [drive.segments[i][1] for i in k]})  # fmt: skip


def _setup_doc(ref: str, split: str, groups: str, topics: dict) -> dict:
    if ref == "triplets":
        doc = yaml.safe_load(DEFAULT_SETUP.read_text())
        doc["name"] = f"matrix-{ref}-{split}-{groups}"
        if split == "distance":
            doc["legs"] = {"split": "distance", "length": 3.0}
    else:
        reference = {"kind": "pose", "body_in_base": [0.0, 0.0, 0.0], "clock_offset": 0.0}
        reference |= {"topic": sr.MOCAP_TOPIC} if ref != "pose_tum" else {"file": "{stem}.tum"}
        if ref == "pose_session":  # every run of one session: its body and clock rate estimated from them all
            reference |= {"body_in_base": "auto", "clock_offset": "auto", "clock_rate": "auto", "clock_search": 3.0}
        doc = {"name": f"matrix-{ref}-{split}-{groups}", "topics": dict(topics), "reference": reference,
               "legs": {"split": split, "length": D0}}  # fmt: skip
        if ref == "pose_session":
            doc["session"] = {"by": "pattern", "pattern": SESSION_PATTERN}
    doc["groups"] = {"by": "command"} if groups == "command" else {"by": "measured", "vx_edges": VX_EDGES, "vtheta_edges": VTHETA_EDGES}
    return doc


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The recordings and every setup file (module docstring)."""
    root = tmp_path_factory.mktemp("matrix")
    # triplets: three trajectories of the thesis's truth (IMU initialised), 5 loops each
    truth = root / "truth.csv"
    lines = PUBLISHED_STATISTICS.read_text().splitlines()
    keep = [ln for ln in lines if ln.startswith(("straight,", "vtheta_+0.1,", "vtheta_+0.2,")) and ",true," in ln]
    truth.write_text("\n".join([next(ln for ln in lines if ln.startswith("trajectory,"))] + keep) + "\n")
    sim = root / "sim"
    code, _, err = run(["simulate", "uncertainty", "--truth", truth, "--loops", 5, "--seed", 3, "--out", sim])
    assert code == 0, err
    # pose references: straight, a left and a right circle, forward only
    drive = sr.Drive(((0.0, 0.0, 2.0), (V, 0.0, 16.0), (0.0, 0.0, 1.0), (V, W, 16.0), (0.0, 0.0, 1.0), (V, -W, 16.0),
                      (0.0, 0.0, 2.0)))  # fmt: skip
    rec = sr.record(drive, scale=0.01, gain=0.02, jitter_m=3e-4, jitter_rad=2e-4, seed=4)
    cmd = _commands(drive)
    topic, tum = root / "topic", root / "tum"
    topic.mkdir()
    tum.mkdir()
    odom, mocap = ("nav_msgs/msg/Odometry", rec.odom), ("geometry_msgs/msg/PoseStamped", rec.mocap)
    write_bag(topic / "run.bag", {sr.ODOM_TOPIC: odom, sr.MOCAP_TOPIC: mocap, "/cmd_vel": ("geometry_msgs/msg/Twist", cmd)})
    write_bag(tum / "run.bag", {sr.ODOM_TOPIC: odom, "/cmd_vel": ("geometry_msgs/msg/Twist", cmd)})
    m = rec.mocap
    write_tum(tum / "run.tum", m["stamp_ns"].to_numpy(), np.column_stack([m["x"], m["y"], yaw_from_quaternion(m["qx"], m["qy"], m["qz"], m["qw"])]))
    setups = {}
    for key in SETUPS:
        f = root / "setups" / f"{'-'.join(key)}.yaml"
        f.parent.mkdir(exist_ok=True)
        f.write_text(yaml.safe_dump(_setup_doc(*key, {"odom_filtered": sr.ODOM_TOPIC, "cmd_vel": "/cmd_vel"}), sort_keys=False))
        setups[key] = f
    session = root / "session"
    session.mkdir()
    recs = {}
    for k, (name, epoch) in enumerate(SESSION_RUNS.items()):
        recs[name] = sr.record(drive, scale=0.01, gain=0.02, jitter_m=3e-4, jitter_rad=2e-4, body=SESSION_BODY,
                               rate=SESSION_RATE, ref_epoch_ns=sr.T0 + epoch, seed=10 + k)  # fmt: skip
        write_bag(session / name, {sr.ODOM_TOPIC: ("nav_msgs/msg/Odometry", recs[name].odom),
                                   sr.MOCAP_TOPIC: ("geometry_msgs/msg/PoseStamped", recs[name].mocap),
                                   "/cmd_vel": ("geometry_msgs/msg/Twist", cmd)})  # fmt: skip
    bags = {"triplets": sim / "straight_1.bag", "pose_topic": topic / "run.bag", "pose_tum": tum / "run.bag",
            "pose_session": session / "lab_run1.bag"}  # fmt: skip
    extract_inputs = {"triplets": sorted(sim.glob("*.baglist")), "pose_topic": [topic / "run.bag"], "pose_tum": [tum / "run.bag"],
                      "pose_session": [session / name for name in SESSION_RUNS]}  # fmt: skip
    return {"root": root, "sim": sim, "rec": rec, "recs": recs, "setups": setups, "bags": bags, "extract_inputs": extract_inputs}


@pytest.fixture(scope="module")
def chains(world):
    """extract → stats → fit once per working setup (their cells check these runs)."""
    out = {}
    for key in SETUPS:
        if key in REFUSED:
            continue
        d = world["root"] / "chains" / "-".join(key)
        d.mkdir(parents=True)
        s = world["setups"][key]
        legs, stats, model = d / "LEGS.csv", d / "STATS.csv", d / "MODEL.yaml"
        runs = {"extract": run(["extract", *world["extract_inputs"][key[0]], "--setup", s, "--jobs", 1, "--out", legs])}
        runs["stats"] = run(["stats", legs, "--setup", s, "--out", stats])
        runs["fit"] = run(["fit", stats, "--setup", s, "--out", model])
        out[key] = {"runs": runs, "legs": legs, "stats": stats, "model": model, "dir": d}
    return out


def _working(key) -> tuple:
    """The working setup of the same reference: its files are the inputs of a refused setup's cells."""
    return (key[0], "events", "command") if key[0] == "triplets" else (key[0], "distance", "command")


def _argv(command: str, key, world, chains, out: Path) -> list:
    c = chains[_working(key) if key in REFUSED else key]
    s = world["setups"][key]
    bag = world["bags"][key[0]]
    return {
        "extract": ["extract", *world["extract_inputs"][key[0]], "--jobs", 1],
        "stats": ["stats", c["legs"]],
        "fit": ["fit", c["stats"]],
        "apply": ["apply", c["model"], bag],
        "annotate": ["annotate", c["model"], bag],
        "tum": ["tum", bag],
        "export": ["export", bag, "--topics", "odom_filtered"],
        "rosparam": ["rosparam", c["model"]],
        "rosparam_rl": ["rosparam", c["model"], "--for", "robot_localization", "--ros", 2],
    }[command] + ["--setup", s, "--out", out]


# --- the cells -----------------------------------------------------------------------------------


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("key", SETUPS, ids=["-".join(k) for k in SETUPS])
def test_cell(world, chains, tmp_path, key, command):
    refusal = REFUSED.get(key) or REFUSED_CELLS.get((*key, command))
    if refusal is None and command in ("extract", "stats", "fit"):  # made once by the chain fixture
        code, out_text, err = chains[key]["runs"][command]
        no_error(code, err)
        CHECKS[command](world, chains[key], key, err)
        return
    out = tmp_path / "out" / {"apply": "POSES.csv", "annotate": "annotated.bag", "tum": "tum", "export": "export",
                              "rosparam": "PARAMS.yaml", "rosparam_rl": "RL.yaml", "extract": "LEGS.csv",
                              "stats": "STATS.csv", "fit": "MODEL.yaml"}[command]  # fmt: skip
    code, out_text, err = run(_argv(command, key, world, chains, out))
    if refusal is not None:
        one_error(code, err, *refusal)
        assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir()), "something was written"
        return
    no_error(code, err)
    CHECKS[command](world, {**chains[key], "out": out, "stdout": out_text}, key, err)


def _check_extract(world, c, key, err):
    legs = read_legs(c["legs"])
    assert len(legs) and (legs["d0"] == (3.0 if key[0] == "triplets" else D0)).all()
    if key[0] == "triplets":  # against the simulator's drawn errors (the Leica's noise: tens of µm)
        truth = pd.read_csv(world["sim"] / "truth_legs.csv")
        both = legs.merge(truth, left_on=["bag", "t_start_ns"], right_on=["bag", "leica_start_ns"], suffixes=("", "_truth"))
        assert len(both) == len(legs) == 30  # 3 trajectories × 5 loops × 2 directions
        for e in ("e_x", "e_y", "e_theta"):
            np.testing.assert_allclose(both[e], both[f"{e}_truth"], atol=5e-4)
        return
    runs = {"run.bag": world["rec"]} if key[0] != "pose_session" else world["recs"]
    assert set(legs["bag"]) == set(runs) and all((legs["bag"] == b).sum() >= 15 for b in runs)
    stems = legs["bag"].str.removesuffix(".bag")
    assert (legs["trajectory"] == (f"matrix-{'-'.join(key)}" if key[2] == "measured" else stems)).all()
    if key[0] == "pose_session":
        _check_session(err)
    for row in legs.itertuples():  # against the recording's closed form (4.54); the mocap's jitter is 0.3 mm, 0.2 mrad
        tr = runs[row.bag].leg_truth(row.t_start_ns, row.t_end_ns)
        np.testing.assert_allclose([row.e_x, row.e_y, row.e_theta], tr["e"], atol=2e-3)
        centres = (-W, 0.0, W) if key[2] == "command" else (-0.5, -0.225, 0.0, 0.225, 0.5)  # the bins: the turns' ramps too
        assert row.vx == pytest.approx(V) and row.vtheta in centres
        assert tr["path"] == pytest.approx(D0, abs=0.01)  # the reference's path, not its jitter


def _check_session(err):
    """The session's rate against the truth within its stated precision (3σ), the body pooled over the
    three runs within 1 mm and 0.1 deg (each run alone fixes it: straight and both circles), no run named."""
    import re

    m = re.search(r"session lab \(3 bags\): clock_rate auto: ([\d.]+) \([-+\d]+ ± ([\d.]+) ppm\)", err)
    assert m, err
    assert abs(float(m[1]) - SESSION_RATE) < max(3 * float(m[2]) * 1e-6, 1e-6), m[0]
    b = re.search(r"session lab \(3 bags\): body_in_base auto \(every bag together\): x ([-+\d.]+) ± [\d.]+ mm, "
                  r"y ([-+\d.]+) ± [\d.]+ mm, yaw ([-+\d.]+) ± ", err)  # fmt: skip
    assert b, err
    assert abs(float(b[1]) - 1e3 * SESSION_BODY[0]) < 1.0 and abs(float(b[2]) - 1e3 * SESSION_BODY[1]) < 1.0
    assert abs(float(b[3]) - math.degrees(SESSION_BODY[2])) < 0.1
    assert "differs from the other bags'" not in err and "refused" not in err, err


def _check_stats(world, c, key, err):
    groups = read_stats(c["stats"])
    if key[0] == "triplets":
        assert sorted((g.vx, g.vtheta) for g in groups) == [(-0.5, -0.2), (-0.5, -0.1), (-0.5, 0.0), (0.5, 0.0), (0.5, 0.1), (0.5, 0.2)]
    else:
        got = sorted((g.vx, g.vtheta) for g in groups)
        if key[0] != "pose_session":
            assert got == [(V, -W), (V, 0.0), (V, W)]
        elif key[2] == "command":  # by command each run is its trajectory: its three groups
            assert got == sorted([(V, -W), (V, 0.0), (V, W)] * 3)
        else:  # three runs' legs on the turns' ramps (the bins at ±0.225 rad/s) may fill a group too
            assert {(V, -W), (V, 0.0), (V, W)} <= set(got) <= {(V, -W), (V, -0.225), (V, 0.0), (V, 0.225), (V, W)}
            assert len(got) == len(set(got))
        assert all(g.n >= 4 and g.d0 == D0 for g in groups)


def _check_fit(world, c, key, err):
    model = read_model(c["model"])
    if key[0] == "triplets":
        assert model.sides == ("forward", "backward")
    else:  # the robot never reverses: a forward-only model, said
        assert model.sides == ("forward",) and "forward side only" in err
        if key[0] != "pose_session":
            assert sorted(model.forward.vtheta) == [-W, 0.0, W]
        else:  # the groups of _check_stats
            assert {-W, 0.0, W} <= set(model.forward.vtheta) <= {-W, -0.225, 0.0, 0.225, W}


def _check_apply(world, c, key, err):
    poses = pd.read_csv(c["out"])
    n = len(read_topics(world["bags"][key[0]], [_odom(key)])[_odom(key)])
    assert len(poses) == n and poses["applied"].any()
    assert np.isfinite(poses[["x", "y", "theta", "c_xx", "c_yy", "c_thetatheta"]].to_numpy()).all()
    assert "outside the fitted range" not in err  # commands at the groups' own values; measured within the bins


def _check_annotate(world, c, key, err):
    text = c["stdout"]
    n = len(read_topics(world["bags"][key[0]], [_odom(key)])[_odom(key)])
    assert c["out"].is_file() and f"of {n} {_odom(key)} messages annotated" in text
    if key[0] != "triplets":  # every message: standstills and circles inside the range (the bins' edges)
        assert f"{n} of {n} " in text and "0 kept their covariance" in text, text


def _check_tum(world, c, key, err):
    files = sorted(p.name for p in c["out"].iterdir())
    stem = world["bags"][key[0]].stem
    assert files == [f"{stem}_filtered.tum", f"{stem}_reference.tum"] if key[0] != "triplets" else "straight_1_reference.tum" in files
    assert all(p.stat().st_size > 100 for p in c["out"].iterdir())


def _check_export(world, c, key, err):
    files = list(c["out"].iterdir())
    assert len(files) == 1 and files[0].suffix == ".parquet"
    assert len(pd.read_parquet(files[0])) == len(read_topics(world["bags"][key[0]], [_odom(key)])[_odom(key)])


def _check_rosparam(world, c, key, err):
    doc = yaml.safe_load(c["out"].read_text())
    (ns,) = doc
    assert doc[ns]["topics"]["odom_filtered"] == _odom(key)
    assert all(math.isfinite(v) for side in ("forward", "backward") if side in doc[ns] for abc in doc[ns][side].values() for v in abc)
    # and the controller's diagonals at the model's own velocity
    dd = c["out"].with_name("DD.yaml")
    code, _, err2 = run(["rosparam", c["model"], "--for", "diff_drive_controller", "--vx", 0.5 if key[0] == "triplets" else V,
                         "--setup", world["setups"][key], "--out", dd])  # fmt: skip
    no_error(code, err2)
    (node,) = yaml.safe_load(dd.read_text())
    assert all(v > 0 for v in yaml.safe_load(dd.read_text())[node]["pose_covariance_diagonal"])


def _check_rosparam_rl(world, c, key, err):
    doc = yaml.safe_load(c["out"].read_text())
    assert doc["ekf_filter_node"]["ros__parameters"]["odom0"] == _odom(key) == sr.ODOM_TOPIC


def _odom(key) -> str:
    return "/odometry/filtered" if key[0] == "triplets" else sr.ODOM_TOPIC


CHECKS = {"extract": _check_extract, "stats": _check_stats, "fit": _check_fit, "apply": _check_apply, "annotate": _check_annotate,
          "tum": _check_tum, "export": _check_export, "rosparam": _check_rosparam, "rosparam_rl": _check_rosparam_rl}  # fmt: skip


# --- what the matrix found --------------------------------------------------------------------------


def test_measured_groups_hold_over_their_bins(world, chains):
    """With measured groups the model's range was its groups' bin centres (−0.5 … +0.5 rad/s here), so
    the odometry's own velocity on a circle driven at the edge — 2 % over-turning, 1 % long: vθ' =
    0.5 · 1.02 / 1.01 = 0.505 rad/s — fell outside and annotate kept most circle messages' covariance.
    A group stands for legs anywhere in its bin: the range is the bins' edges (−0.6 … +0.6)."""
    from jou_lib.io.setup import load_setup
    from jou_lib.pipeline.annotate import annotation_covariances

    key = ("pose_topic", "distance", "measured")
    model = read_model(chains[key]["model"])
    setup = load_setup(world["setups"][key])
    assert model.fitted_range(V) == (-W, W)
    assert setup.bins == (tuple(VX_EDGES), tuple(VTHETA_EDGES)) and model.fitted_range(V, setup.bins) == (-0.6, 0.6)
    odom = read_topics(world["bags"][key[0]], [sr.ODOM_TOPIC])[sr.ODOM_TOPIC]
    before = annotation_covariances(model, odom).counts
    after = annotation_covariances(model, odom, bins=setup.bins).counts
    # on the two circles (50 Hz) the odometry's curvature is the circle's, ramps included: at least their
    # 15.5 s at full speed, at most the 16 s with the ramp down after them and the velocity's 0.25 s half-window either side
    assert 2 * 15.5 * 50 <= before["outside_range"] <= 2 * 17.0 * 50, before
    assert after["outside_range"] == 0 and after["annotated"] == len(odom)


def test_a_curvature_model_over_its_bins():
    """κ over a group's bin is vθ/vx over the bin's corners (vx keeps its sign in a usable bin): for the
    bins vx [0.1, 0.3] and vθ [0.4, 0.6], κ ∈ [0.4/0.3, 0.6/0.1] 1/m; a vx bin with an edge at 0 leaves
    κ unbounded, and the group counts with its own point."""
    from jou_lib.models.quadratic import SideFit

    fit = SideFit(np.zeros((3, 9)), np.zeros(9), vtheta=(-0.5, 0.0, 0.5), vx=(0.2, 0.2, 0.2))
    bins = (VX_EDGES, VTHETA_EDGES)
    lo, hi = fit.binned_range("curvature", *bins)
    assert lo == pytest.approx(-0.6 / 0.1) and hi == pytest.approx(0.6 / 0.1)
    assert fit.binned_range("vtheta", *bins) == (-0.6, 0.6)
    one = SideFit(np.zeros((3, 9)), np.zeros(9), vtheta=(0.5,), vx=(0.2,))
    assert one.binned_range("curvature", *bins) == pytest.approx((0.4 / 0.3, 0.6 / 0.1))
    assert one.binned_range("curvature", [0.0, 0.3], VTHETA_EDGES) == (2.5, 2.5)  # unbounded: its own point
    assert one.binned_range("vtheta", [0.1, 0.3], [0.6, 1.0]) == (0.5, 0.5)  # in no bin: its own point


def test_tum_and_extract_never_overwrite_a_tum_reference(world, tmp_path):
    """A TUM reference beside the bag is an input: ``jou tum`` into the bag's folder with a reference
    named like its output, or ``jou extract --out`` the reference, is refused and the file is kept
    (before: ``jou tum`` replaced the reference with its own export of it)."""
    import shutil

    d = tmp_path / "bags"
    d.mkdir()
    shutil.copyfile(world["bags"]["pose_tum"], d / "run.bag")
    shutil.copyfile(world["bags"]["pose_tum"].with_suffix(".tum"), d / "run_reference.tum")
    doc = yaml.safe_load(world["setups"][("pose_tum", "distance", "measured")].read_text())
    doc["reference"]["file"] = "{stem}_reference.tum"
    s = tmp_path / "s.yaml"
    s.write_text(yaml.safe_dump(doc))
    before = (d / "run_reference.tum").read_bytes()
    one_error(*run(["tum", d / "run.bag", "--setup", s, "--out", d])[::2], "run_reference.tum", "is also an input")
    one_error(*run(["extract", d / "run.bag", "--setup", s, "--out", d / "run_reference.tum"])[::2], "is also an input")
    assert (d / "run_reference.tum").read_bytes() == before and sorted(p.name for p in d.iterdir()) == ["run.bag", "run_reference.tum"]
