"""Sessions under hostile input, against synthetic robots with a known truth (tests/synth_robot.py):
bags of two robots mixed in one folder, a session of one bag, a bag in two sessions. (A session whose
bags disagree — a marker moved — is tests/test_session_alignment.py; a session with every bag refused
is tests/test_session_one_clock.py.)"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest
import yaml

import synth_robot as S
from _cli import one_error, run
from jou_lib.io.bags import write_bag
from jou_lib.io.formats import read_legs
from jou_lib.io.setup import setup_from_dict
from jou_lib.pipeline.extract import extract_legs

BODY = (0.04, -0.01, 0.3)  # the marker body's pose in base_link
RATE = 1.024  # the mocap's clock 2.4 % fast (every bag: one crystal)
CIRCLE = S.Drive(((0.0, 0.0, 3.0), (0.1, 0.25, 40.0), (0.0, 0.0, 3.0)))  # one curvature: its motion alone cannot fix the body


def _record(drive, seed, epoch=S.T0 + 3_000_000_000):
    T = drive.duration
    return S.record(drive, jitter_m=5e-4, jitter_rad=2e-3, rate=RATE, ref_epoch_ns=epoch, body=BODY,
                    mocap_span=(0.0, T), odom_span=(1.0, T), seed=seed)  # fmt: skip


def _doc(**session) -> dict:
    doc = S.pose_setup(clock_search=10.0)  # body_in_base, clock_offset and clock_rate auto: a session shares them
    doc["groups"] = {"by": "measured", "vx_edges": [-0.3, -0.05, 0.05, 0.3], "vtheta_edges": [-1.0, -0.1, 0.1, 1.0]}
    if session:
        doc["session"] = session
    return doc


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """monday/: two calibration runs and a steady circle of the robot; other.bag: a calibration run of
    another robot (its own topics); tuesday/: a calibration run and a hard link to monday's first."""
    d = tmp_path_factory.mktemp("sessfaults")
    recs = {"cal1.bag": _record(S.calibration_run(0.1, 0.4), 1), "cal2.bag": _record(S.calibration_run(0.1, 0.4), 2),
            "circle.bag": _record(CIRCLE, 3, epoch=S.T0 + 5_000_000_000), "tue.bag": _record(S.calibration_run(0.1, 0.4), 4)}  # fmt: skip
    (d / "monday").mkdir()
    (d / "tuesday").mkdir()
    for name in ("cal1.bag", "cal2.bag", "circle.bag"):
        recs[name].write(d / "monday" / name)
    recs["tue.bag"].write(d / "tuesday" / "tue.bag")
    os.link(d / "monday" / "cal1.bag", d / "tuesday" / "again.bag")  # one bag in both folders
    other = _record(S.calibration_run(0.1, 0.4), 5)
    write_bag(d / "other.bag", {"/robot2/odom": ("nav_msgs/msg/Odometry", other.odom),
                                "/robot2/mocap": ("geometry_msgs/msg/PoseStamped", other.mocap)})  # fmt: skip
    s = d / "lab.yaml"
    s.write_text(yaml.safe_dump(_doc()))
    return d, recs, s


def _deviation(legs, recs) -> np.ndarray:
    return np.array([[leg.e_x, leg.e_y, leg.e_theta] - recs[leg.bag].leg_truth(leg.t_start_ns, leg.t_end_ns)["e"]
                     for leg in legs.itertuples()])  # fmt: skip


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_bag_of_another_robot_in_the_folder_is_one_line_naming_it(lab, tmp_path, capsys, jobs):
    """A folder (one session: by input) holding another robot's bag: the session cannot read it with
    this setup; one line naming that bag and the topic it lacks, nothing written."""
    d, _, s = lab
    mix = tmp_path / "mix"
    mix.mkdir()
    for name in ("cal1.bag", "cal2.bag"):
        os.link(d / "monday" / name, mix / name)
    os.link(d / "other.bag", mix / "other.bag")
    out = tmp_path / "L.csv"
    one_error(*run(["extract", mix, "--setup", s, "--jobs", jobs, "--out", out], capsys)[::2],
              "other.bag", S.ODOM_TOPIC, "missing")  # fmt: skip
    assert not out.exists()
    one_error(*run(["calibrate", s, mix, "--jobs", jobs, "--out", tmp_path / "calib"], capsys)[::2], "other.bag", S.ODOM_TOPIC)
    assert not (tmp_path / "calib").exists()


def test_a_session_of_one_bag_is_the_bag_alone(lab):
    """A session of one bag shares with no other: its legs are those of the bag given alone (same
    alignment, same numbers), next to a session of two; and they are the truth to the jitter."""
    d, recs, _ = lab
    setup = setup_from_dict(_doc(by="pattern", pattern="^(cal1|tue)"), "lab.yaml")  # cal1 alone; tue alone; cal2 "no match"
    together = extract_legs([d / "monday" / "cal1.bag", d / "monday" / "cal2.bag", d / "tuesday" / "tue.bag"], setup=setup)
    assert together.attrs["sessions"] == {"cal1.bag": "cal1", "cal2.bag": "cal2 (no match)", "tue.bag": "tue"}
    alone = extract_legs([d / "monday" / "cal1.bag"], setup=setup_from_dict(_doc(), "lab.yaml"))
    mine = together[together.bag == "cal1.bag"].reset_index(drop=True)
    pd.testing.assert_frame_equal(mine.drop(columns=["trajectory"]), alone.drop(columns=["trajectory"]))
    dev = _deviation(together, recs)
    assert len(together) >= 15 and np.max(np.abs(dev[:, :2])) < 3e-3 and np.max(np.abs(dev[:, 2])) < 1.2e-2


def test_a_session_of_one_bag_that_cannot_be_aligned_alone_is_one_line(lab, tmp_path, capsys):
    """The steady circle, the only bag of its session: nothing to borrow; one line naming it."""
    d, _, _ = lab
    s = tmp_path / "lab.yaml"
    s.write_text(yaml.safe_dump(_doc(by="bag")))
    out = tmp_path / "L.csv"
    one_error(*run(["extract", d / "monday" / "circle.bag", d / "monday" / "cal1.bag", "--setup", s, "--out", out], capsys)[::2],
              "circle.bag", "body_in_base auto")  # fmt: skip
    assert not out.exists()


def test_a_bag_in_two_sessions_is_counted_once_in_the_first(lab, tmp_path, capsys):
    """One bag file in two folders (a hard link: two sessions by input): read once, counted in the
    session where it is first given, said so; the other session goes on with its other bag. Its legs
    are those of its first session (the same as with the second folder left out)."""
    d, recs, s = lab
    out = tmp_path / "L.csv"
    code, _, err = run(["extract", d / "monday", d / "tuesday", "--setup", s, "--out", out], capsys)
    assert code == 0, err
    said = [ln for ln in err.splitlines() if "again.bag" in ln]
    assert len(said) == 1 and "again.bag is given twice (also as" in said[0] and "cal1.bag): read once" in said[0], err
    legs = read_legs(out)
    assert sorted(set(legs.bag)) == ["cal1.bag", "cal2.bag", "circle.bag", "tue.bag"]  # not again.bag
    assert not legs.duplicated(["bag", "leg"]).any()
    monday = extract_legs([d / "monday"], setup=setup_from_dict(_doc(), "lab.yaml"))
    np.testing.assert_array_equal(legs[legs.bag == "cal1.bag"][["e_x", "e_y", "e_theta"]].to_numpy(),
                                  monday[monday.bag == "cal1.bag"][["e_x", "e_y", "e_theta"]].to_numpy())  # fmt: skip
    assert np.max(np.abs(_deviation(legs, recs)[:, :2])) < 3e-3


def test_a_bag_in_two_entries_of_a_sessions_list_is_refused(lab):
    """A ``SESSIONS`` list (the notebooks' parameter) naming one bag in two sessions: each session may
    have its own setup (body, clock), so there is no one right reading of it, and pooling both counts
    its legs twice. Expected: refused, naming the bag and both sessions."""
    from jou_lib.errors import JouError
    from jou_lib.pipeline.sessions import session_legs, sessions

    d, _, s = lab
    spec = [{"setup": s, "bags": [d / "monday" / "cal1.bag", d / "monday" / "cal2.bag"], "name": "monday"},
            {"setup": s, "bags": [d / "monday" / "cal1.bag", d / "tuesday" / "tue.bag"], "name": "tuesday"}]  # fmt: skip
    with pytest.raises(JouError, match=r"cal1\.bag.*(monday|tuesday)"):
        session_legs(sessions(spec))
