"""``jou inspect``: the draft setup it writes gives the legs of the hand-written setups in
data/setups/ on every bag kind the repository carries (simulated triplets, imported TurtleBot/Vicon
and Plaza/RTK), the report holds what a bag holds, and its refusals are one line.

The oracle is the hand-written setup: the legs extracted with it and with the draft are compared. Where
the draft leaves a value to jou (``body_in_base: auto``) or makes another honest choice (the Plaza's
velocity bins), the test says which keys differ, and that with those keys as written by hand the legs
are identical; the legs themselves (bag, index) are the same either way.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from jou_lib.io.setup import load_setup, setup_from_dict
from jou_lib.pipeline.alignment import body_max_sd_m
from jou_lib.pipeline.extract import extract_legs
from jou_lib.studies.bag_survey import nice_length, paths_between, planar_motion, reference_leg_length, timing
from jou_lib.studies.setup_draft import nice_ceil

from _cli import one_error, run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SETUPS = ROOT / "data" / "setups"
SIM = ROOT / "data" / "sim" / "uncertainty"
TURTLEBOT = ROOT / "data" / "imported" / "turtlebot2_vicon"
PLAZA = ROOT / "data" / "imported" / "plaza_mower"
VIVE = ROOT / "data" / "sim" / "vive_leica" / "vive_leica.bag"

needs = pytest.mark.skipif(not (SIM.is_dir() and TURTLEBOT.is_dir() and PLAZA.is_dir()), reason="make data has not been run")


def _draft(tmp_path: Path, *inputs) -> tuple[Path, str]:
    target = tmp_path / "draft.yaml"
    code, out, err = run(["inspect", *inputs, "--write-setup", target])
    assert code == 0, err
    assert target.is_file()
    return target, out


def _flat(doc: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in doc.items():
        if isinstance(v, dict) and k != "reflectors":
            out |= _flat(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = v
    return out


def _differing(draft: Path, hand: Path) -> set[str]:
    a, b = _flat(yaml.safe_load(draft.read_text())), _flat(yaml.safe_load(hand.read_text()))
    return {k for k in a.keys() | b.keys() if a.get(k) != b.get(k)}


def _with_hand(draft: Path, hand: Path, keys: set[str], where: Path) -> Path:
    """The draft with ``keys`` as the hand-written setup has them."""
    d, h = yaml.safe_load(draft.read_text()), yaml.safe_load(hand.read_text())
    for key in keys:
        *parents, last = key.split(".")
        src, dst = h, d
        for p in parents:
            src, dst = src.get(p, {}), dst.setdefault(p, {})
        if last in src:
            dst[last] = src[last]
        else:
            dst.pop(last, None)
    where.write_text(yaml.safe_dump(d))
    return where


def _legs(inputs, setup) -> pd.DataFrame:
    df = extract_legs([str(i) for i in inputs], setup=setup, jobs=1)
    return df.drop(columns=["trajectory"]) if "trajectory" in df else df  # measured groups: the setup's name


@needs
def test_the_triplet_draft_is_the_thesis_setup_and_gives_its_legs(tmp_path):
    """Simulated experiment 3: every key that makes legs is the thesis setup's (topics, the layout
    matched by its distances, events, d0 = 3 m from the reference's chords, by command); the legs are
    identical but for the Vive's columns (the tracker's mount, which no bag holds), and with the
    hand-written mount identical in every column."""
    inputs = [SIM / "straight.baglist", SIM / "vtheta_-0.2.baglist"]
    draft, out = _draft(tmp_path, *inputs)
    assert _differing(draft, SETUPS / "jackal_thesis.yaml") == {"name", "vive.tracker_in_base"}  # not in a bag
    assert "check on straight_1.bag:" in out and "legs extracted" in out
    a, b = _legs(inputs, load_setup(draft)), _legs(inputs, SETUPS / "jackal_thesis.yaml")
    assert len(a) > 20
    vive = [c for c in a if c.startswith("vive_")]  # the tracker's mount on the robot is not in a bag
    assert a[vive].isna().all().all() and b[vive].notna().all().all()
    pd.testing.assert_frame_equal(a.drop(columns=vive), b.drop(columns=vive))
    same = _with_hand(draft, SETUPS / "jackal_thesis.yaml", {"vive.tracker_in_base"}, tmp_path / "same.yaml")
    pd.testing.assert_frame_equal(_legs(inputs, load_setup(same)), b)


@needs
def test_the_turtlebot_draft_gives_the_hand_written_legs(tmp_path):
    """The TurtleBot/Vicon: the draft differs in the name, body_in_base (auto: estimated per bag,
    instead of the value pooled over the trials by hand), the arcs' vθ edge (a third of the largest
    yaw rate, not 0.45 rad/s) and what a bag cannot tell (the wheels). The same legs of the same bags,
    cut within a quarter of a leg's 2 s of each other; with the hand-written body offset and edges,
    identical legs."""
    draft, _ = _draft(tmp_path, TURTLEBOT)
    differ = _differing(draft, SETUPS / "turtlebot2_vicon.yaml")
    assert differ == {"name", "reference.body_in_base", "groups.vtheta_edges",
                      "wheels.track", "wheels.radii", "wheels.ticks_per_rev", "wheels.imported_by"}  # fmt: skip
    a, b = _legs([TURTLEBOT], load_setup(draft)), _legs([TURTLEBOT], SETUPS / "turtlebot2_vicon.yaml")
    assert len(a) > 50 and list(zip(a["bag"], a["leg"])) == list(zip(b["bag"], b["leg"]))
    for col in ("t_start_ns", "t_end_ns"):  # the cuts follow the base_link's path, which the body offset moves
        dt = np.abs(a[col].to_numpy() - b[col].to_numpy()) * 1e-9
        assert np.median(dt) < 0.1 and dt.max() < 0.5  # a 0.5 m leg lasts about 2 s
    same = _with_hand(draft, SETUPS / "turtlebot2_vicon.yaml", {"reference.body_in_base", "groups.vtheta_edges"},
                      tmp_path / "same.yaml")  # fmt: skip
    pd.testing.assert_frame_equal(_legs([TURTLEBOT], load_setup(same)), b)


@needs
def test_the_plaza_draft_gives_the_hand_written_legs_where_the_motion_fixes_the_body(tmp_path):
    """The Plaza mower: the same leg length (10 m) and split. Its bins are wider than the hand-written
    ones (which do not cover every leg), and body_in_base is auto where the hand-written setup states
    0 (the RTK pose is the mower's own): each bag keeps every hand-written leg — Plaza2's motion fixes
    the body's x only to about ±21 mm, more than 1 cm but 0.2 % of a 10 m leg, within the limit of 2 %
    of legs.length (it was undetermined, and its turning legs skipped, under a fixed 1 cm). With the
    hand-written bins and body offset the legs are identical. As one session (the folder, the default)
    the two bags' body yaws disagree and both are named."""
    draft, _ = _draft(tmp_path, PLAZA)
    differ = _differing(draft, SETUPS / "plaza_mower.yaml")
    assert differ == {"name", "reference.body_in_base", "groups.vx_edges", "groups.vtheta_edges"}
    # as drafted, the folder is one session: the two bags' own body yaws disagree (0.3 deg, 4 sigma), and
    # both are named (which one is off, two bags cannot tell)
    pooled = extract_legs([str(PLAZA)], setup=load_setup(draft), jobs=1)
    named = [n for n in pooled.attrs["notes"] if "its own body yaw differs from the other bags'" in n]
    assert {n.split(": ")[1] for n in named} == {"Plaza1.bag", "Plaza2.bag"}, named
    alone = tmp_path / "alone.yaml"  # each bag on its own: the per-bag estimates
    alone.write_text(Path(draft).read_text() + "session: {by: bag}\n")
    a = extract_legs([str(PLAZA)], setup=load_setup(alone), jobs=1)
    b = _legs([PLAZA], SETUPS / "plaza_mower.yaml")
    drafted, hand = set(zip(a["bag"], a["leg"])), set(zip(b["bag"], b["leg"]))
    assert hand <= drafted
    (note,) = [n for n in a.attrs["notes"] if n.startswith("Plaza2.bag: /rtk/pose: body_in_base auto: x ")]
    assert "undetermined" not in note, note
    sd_x = float(note.split(" x ")[1].split(" mm")[0].split(" ± ")[1]) * 1e-3
    assert 0.01 < sd_x <= body_max_sd_m(load_setup(alone).d0), note
    same = _with_hand(draft, SETUPS / "plaza_mower.yaml", differ - {"name"}, tmp_path / "same.yaml")
    pd.testing.assert_frame_equal(_legs([PLAZA], load_setup(same)), b)


@needs
def test_the_report_lists_topics_roles_and_sessions(tmp_path):
    code, out, err = run(["inspect", TURTLEBOT])
    assert code == 0, err
    assert not list(tmp_path.iterdir())
    for bag in sorted(TURTLEBOT.glob("*.bag")):
        assert f"{bag.name}: 4 topics" in out
    assert "odom_filtered /odometry/filtered" in out and "odom_raw      /odom" in out
    assert "pose          /vicon/phil_turtlebot" in out
    assert "turtlebot2_vicon: 6 bag(s)" in out
    # the imu of trial_6 has one receive gap of 1.02 s: the count and the largest gap are printed
    line = next(ln for ln in out.splitlines() if "/imu/data" in ln and "1489 msgs" in ln)
    assert "1 gaps (max 1.020 s)" in line


def test_timing_against_closed_forms():
    """100 Hz with one 1 s gap, receive 20 ms after the stamp ± a known jitter, one stamp back."""
    rng = np.random.default_rng(0)
    t = np.arange(1000) * 10_000_000
    t[500:] += 1_000_000_000
    jitter = rng.normal(0.0, 0.002, len(t))
    stamp = t - (20_000_000 + (jitter * 1e9).astype(np.int64))
    stamp[700] = stamp[699] - 1
    tm = timing(stamp, t)
    assert tm.count == 1000 and tm.gaps == 1 and tm.stamps_back == 1
    assert tm.rate_hz == pytest.approx(100.0) and tm.max_gap_s == pytest.approx(1.01)
    assert tm.stamp_offset_s == pytest.approx(0.020, abs=3e-4) and tm.jitter_s == pytest.approx(0.002, rel=0.1)


def test_motion_and_leg_lengths_against_closed_forms():
    """A circle of radius 2 m at 0.5 m/s driven forward for 40 s: path 20 m, speed 0.5, yaw rate 0.25."""
    t = np.arange(0, 40.0, 0.01)
    th = 0.25 * t
    x, y = 2 * np.sin(th), 2 * (1 - np.cos(th))
    m = planar_motion((t * 1e9).astype(np.int64), x, y, th)
    # speeds over 1 s windows are chords: 2 r sin(ω / 2) per second
    assert m.path_m == pytest.approx(0.5 * t[-1], rel=1e-6) and m.speed_p90_mps == pytest.approx(4 * np.sin(0.125), rel=1e-4)
    assert m.reverse_fraction == 0.0 and m.yaw_rate_p95_radps == pytest.approx(0.25, rel=1e-3)
    path, chord = paths_between((t * 1e9).astype(np.int64), x, y, np.array([0, 4e9, 8e9, 60e9], dtype=np.int64))
    assert path[:2] == pytest.approx([2.0, 2.0], rel=1e-4) and np.isnan(path[2])
    assert chord[0] == pytest.approx(2 * 2 * np.sin(1.0 / 2), rel=1e-4)  # the chord of a 1 rad arc
    # straight legs: the reference's chords; odometry 2 % long throughout
    d, how = reference_leg_length([3.06, 3.06, 3.06, 2.0], [3.06, 3.06, 3.06, 1.5], [3.0, 3.0, 3.0, 1.45])
    assert d == pytest.approx(3.0) and "straight" in how
    assert [nice_length(v) for v in (0.46, 0.7, 7.8, 3.1, 3.2)] == [0.5, 0.5, 10.0, 2.0, 5.0]  # 2 | 5 at sqrt(10)
    assert [nice_ceil(v) for v in (0.27, 0.32, 4.06, 1.0)] == [0.5, 0.5, 5.0, 1.0]


# --- faults ----------------------------------------------------------------------------------


@pytest.mark.skipif(not VIVE.is_file(), reason="make data has not been run")
def test_a_bag_without_odometry_writes_nothing(tmp_path):
    target = tmp_path / "x.yaml"
    code, _, err = run(["inspect", VIVE, "--write-setup", target])
    one_error(code, err, "vive_leica.bag", "no nav_msgs/Odometry", "no setup written")
    assert not target.exists()
    code, out, err = run(["inspect", VIVE])  # without --write-setup it is a report, not an error
    assert code == 0 and "no odometry" in out, err


@needs
def test_a_truncated_bag_is_one_line_naming_it(tmp_path):
    bag = tmp_path / "cut.bag"
    shutil.copy(TURTLEBOT / "trial_0.bag", bag)
    with open(bag, "r+b") as fh:
        fh.truncate(bag.stat().st_size // 2)  # the index at the end is gone
    target = tmp_path / "x.yaml"
    code, _, err = run(["inspect", bag, "--write-setup", target])
    one_error(code, err, "cut.bag", "--salvage")
    assert not target.exists()


@needs
def test_a_target_that_exists_or_is_the_bag_is_refused_before_reading(tmp_path):
    bag = tmp_path / "trial_0.bag"
    shutil.copy(TURTLEBOT / "trial_0.bag", bag)
    before = bag.read_bytes()
    code, _, err = run(["inspect", bag, "--write-setup", bag])
    one_error(code, err, "trial_0.bag", "input")
    assert bag.read_bytes() == before
    old = tmp_path / "mine.yaml"
    old.write_text("name: mine\n")
    code, _, err = run(["inspect", bag, "--write-setup", old])
    one_error(code, err, "mine.yaml", "exists")
    assert old.read_text() == "name: mine\n"


def test_a_draft_without_a_layout_is_written_with_its_gap_said(tmp_path):
    """A triplet reference that matches no known layout: the file says what to state, and the check
    fails with the setup's own one-line reason (not a traceback)."""
    from jou_lib.studies.bag_survey import Motion, TopicSurvey, Triplets
    from jou_lib.studies.setup_draft import draft_setup, render_yaml

    odo = TopicSurvey("/odom", "nav_msgs/msg/Odometry", motion=Motion(30.0, 0.1, 0.5, 0.5, 0.2, 0.5, 0.5))
    tri = TopicSurvey("/tracker", "geometry_msgs/msg/PoseArray", n_points=3, triplets=Triplets(10, (0.5, 0.4, 0.3), 3.0, 27.0))
    cmd = TopicSurvey("/cmd_vel", "geometry_msgs/msg/Twist")
    draft = draft_setup("r", [odo, tri, cmd], layouts={}, leg_path_m=(3.0, "test"))
    assert draft.problems and draft.problems[0].startswith("reference.reflectors")
    text = render_yaml(draft)
    assert "# TO DO: reference.reflectors" in text
    with pytest.raises(Exception, match="reference.reflectors: missing"):
        setup_from_dict(yaml.safe_load(text), "draft.yaml")


def test_a_synthetic_robots_draft_finds_its_truth(tmp_path):
    """A robot simulated from its plan (tests/synth_robot.py): wheel odometry on /odom, a mocap body
    2 cm ahead, 1 cm left and turned 90° on a clock 0.25 s ahead. The draft names the two topics, leaves
    body and clock to jou, and its legs' errors are the closed-form truth (4.54) to the mocap's jitter."""
    import synth_robot as sr

    bags = tmp_path / "bags"
    bags.mkdir()
    body = (0.02, 0.01, math.pi / 2)
    recs = []
    for k in range(2):
        rec = sr.record(sr.calibration_run(v=0.2, radius=0.5), body=body, jitter_m=3e-4, jitter_rad=2e-4,
                        ref_epoch_ns=sr.T0 + 250_000_000, seed=k)  # fmt: skip
        rec.write(bags / f"run_{k}.bag")
        recs.append(rec)
    draft, out = _draft(tmp_path, bags)
    doc = yaml.safe_load(draft.read_text())
    assert doc["topics"] == {"odom_filtered": sr.ODOM_TOPIC}
    assert doc["reference"] == {"kind": "pose", "topic": sr.MOCAP_TOPIC, "body_in_base": "auto", "clock_offset": "auto"}
    assert doc["legs"]["split"] == "distance" and "check on run_0.bag:" in out and "legs extracted" in out
    legs = extract_legs([str(bags)], setup=load_setup(draft), jobs=1)
    assert len(legs) >= 10
    for row in legs.itertuples():
        truth = recs[int(row.bag[4])].leg_truth(row.t_start_ns, row.t_end_ns)
        np.testing.assert_allclose([row.e_x, row.e_y, row.e_theta], truth["e"], atol=2e-3)  # as tests/test_command_matrix.py


@needs
def test_bags_of_two_robots_get_no_common_draft(tmp_path):
    """A folder holding a TurtleBot trial and a Plaza run: no one setup reads both; nothing written."""
    mix = tmp_path / "mix"
    mix.mkdir()
    shutil.copy(TURTLEBOT / "trial_0.bag", mix)
    shutil.copy(PLAZA / "Plaza1.bag", mix)
    target = tmp_path / "x.yaml"
    code, _, err = run(["inspect", mix, "--write-setup", target])
    one_error(code, err, "mix", "is missing from Plaza1.bag", "no setup written")
    assert not target.exists()
    code, out, err = run(["inspect", mix])
    assert code == 0 and "mix: note: /vicon/phil_turtlebot (geometry_msgs/PoseStamped) is missing from Plaza1.bag" in out, err


def test_a_thousand_topics_are_listed_and_a_draft_without_odometry_is_refused(tmp_path, capsys):
    """A bag of 1000 topics (none an odometry): every topic listed once, no traceback; --write-setup
    refuses in one line naming the missing role and writes nothing."""
    from jou_lib.io import bags

    stamps = np.array([1_700_000_000_000_000_000, 1_700_000_000_100_000_000], np.int64)
    table = pd.DataFrame({"stamp_ns": stamps, "time_ns": stamps, "x": [0.0, 1.0], "y": [0.0, 0.0], "z": [0.0, 0.0]})
    table.attrs["frame_id"] = "map"
    bag = tmp_path / "many.bag"
    bags.write_bag(bag, {f"/p{k:04d}": ("geometry_msgs/msg/PointStamped", table) for k in range(1000)})
    code, out, err = run(["inspect", bag], capsys)
    assert code == 0 and "Traceback" not in err, err
    assert "many.bag: 1000 topics" in out and sum(line.startswith("  /p") for line in out.splitlines()) == 1000
    one_error(*run(["inspect", bag, "--write-setup", tmp_path / "d.yaml"], capsys)[::2],
              "topics.odom_filtered", "no nav_msgs/Odometry topic that moves", "no setup written")  # fmt: skip
    assert not (tmp_path / "d.yaml").exists()


@needs
def test_an_unindexed_bag_is_one_line_naming_it_and_the_mend(tmp_path):
    """A ROS1 recording killed before it wrote its index (what ``rosbag record`` leaves as .bag.active:
    the header's index_pos 0, the chunks complete, no index records): one line naming the bag and the
    two ways to read it, nothing written."""
    import struct

    data = bytearray((TURTLEBOT / "trial_0.bag").read_bytes())
    header = bytes(data[17 : 17 + struct.unpack_from("<I", data, 13)[0]])  # the bag header record's fields
    fields, i = {}, 0
    while i < len(header):
        n = struct.unpack_from("<I", header, i)[0]
        key = header[i + 4 : i + 4 + n].split(b"=", 1)[0]
        fields[key] = 17 + i + 4 + len(key) + 1  # the value's offset in the file
        i += 4 + n
    index_pos = struct.unpack_from("<Q", data, fields[b"index_pos"])[0]
    cut = data[:index_pos]  # the chunks, not the index after them
    struct.pack_into("<Q", cut, fields[b"index_pos"], 0)
    for key in (b"conn_count", b"chunk_count"):
        struct.pack_into("<I", cut, fields[key], 0)
    bag = tmp_path / "active.bag"
    bag.write_bytes(bytes(cut))
    target = tmp_path / "x.yaml"
    for argv in (["inspect", bag], ["inspect", bag, "--write-setup", target]):
        one_error(*run(argv)[::2], "active.bag: cannot read", "not indexed", "--salvage", "rosbag reindex")
    assert not target.exists()
    code, _, err = run(["extract", bag, "--salvage", "--setup", SETUPS / "turtlebot2_vicon.yaml", "--out", tmp_path / "L.csv"])
    assert code == 0 and len(pd.read_csv(tmp_path / "L.csv")) > 0, err  # the mend the line names reads it


def test_an_mcap_cut_short_is_one_line_naming_it_and_the_mend(tmp_path):
    """A ROS 2 recording to MCAP killed mid-run (no summary, no footer), as a file and as a bag folder:
    one line naming it and the tool that mends it, nothing written."""
    from test_mcap import _jazzy_mcap

    data = _jazzy_mcap(tmp_path / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    folder = tmp_path / "rec"
    folder.mkdir()
    (folder / "rec_0.mcap").write_bytes(data[: len(data) // 2])
    target = tmp_path / "x.yaml"
    for bag, name in ((cut, "cut.mcap"), (folder, "rec_0.mcap")):  # a folder without metadata.yaml: a folder of bags
        for argv in (["inspect", bag], ["inspect", bag, "--write-setup", target]):
            one_error(*run(argv)[::2], f"{name}: cannot read", "mcap recover")
    assert not target.exists()
