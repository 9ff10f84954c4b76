"""Sessions: what several bags share (``body_in_base: auto``, ``clock_rate: auto``) estimated once from
all their motion (jou_lib.pipeline.alignment.align_session), against synthetic robots with a known
truth (tests/synth_robot.py): a steady circle that cannot fix the body alone borrows it, a bag whose
marker moved is named, ``session.alone`` and ``session.leave_out`` do what they say."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import synth_robot as S
from _cli import one_error, run
from jou_lib.errors import JouError
from jou_lib.io.formats import read_legs
from jou_lib.io.setup import setup_from_dict
from jou_lib.pipeline.extract import extract_legs

BODY = (0.04, -0.01, 0.3)  # the marker body's pose in base_link on monday
RATE = 1.024  # the mocap's clock runs 2.4 % fast against the robot's (one crystal: every bag)
CIRCLE = S.Drive(((0.0, 0.0, 3.0), (0.1, 0.25, 40.0), (0.0, 0.0, 3.0)))  # one curvature: yaw and x trade off


def _record(drive, body, seed, epoch=S.T0 + 3_000_000_000):
    T = drive.duration
    return S.record(drive, jitter_m=5e-4, jitter_rad=2e-3, rate=RATE, ref_epoch_ns=epoch, body=body,
                    mocap_span=(0.0, T), odom_span=(1.0, T), seed=seed)  # fmt: skip


def _setup(**session) -> dict:
    doc = S.pose_setup(clock_search=10.0)
    doc["groups"] = {"by": "measured", "vx_edges": [-0.3, -0.05, 0.05, 0.3], "vtheta_edges": [-1.0, -0.1, 0.1, 1.0]}
    if session:
        doc["session"] = session
    return doc


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """monday: a calibration run and a steady circle (one body, one rate); tuesday: two calibration runs,
    the second with the marker body turned by 3 degrees."""
    d = tmp_path_factory.mktemp("session")
    recs = {
        "monday_cal.bag": _record(S.calibration_run(0.1, 0.4), BODY, 1),
        "monday_circle.bag": _record(CIRCLE, BODY, 2, epoch=S.T0 + 5_000_000_000),
        "tuesday_cal.bag": _record(S.calibration_run(0.1, 0.4), (0.0, 0.03, 1.6), 3),
        "tuesday_moved.bag": _record(S.calibration_run(0.1, 0.4), (0.0, 0.03, 1.6 + np.radians(3.0)), 4),
    }
    for name, rec in recs.items():
        rec.write(d / "bags" / name) if (d / "bags").mkdir(exist_ok=True) is None else None
    return d, recs


def _deviation(legs, recs) -> np.ndarray:
    return np.array([[leg.e_x, leg.e_y, leg.e_theta] - recs[leg.bag].leg_truth(leg.t_start_ns, leg.t_end_ns)["e"]
                     for leg in legs.itertuples()])  # fmt: skip


def test_a_steady_circle_alone_is_refused(lab):
    d, _ = lab
    with pytest.raises(JouError, match="body_in_base auto: this bag's motion fixes the body's yaw only to"):
        extract_legs([d / "bags" / "monday_circle.bag"], setup=setup_from_dict(_setup(), "lab.yaml"))


def test_a_session_shares_its_body_and_rate_and_the_circle_borrows_them(lab):
    d, recs = lab
    setup = setup_from_dict(_setup(by="pattern", pattern="^(monday)_"), "lab.yaml")
    legs = extract_legs([d / "bags" / "monday_cal.bag", d / "bags" / "monday_circle.bag"], setup=setup)
    notes = "\n".join(legs.attrs["notes"])
    assert legs.attrs["sessions"] == {"monday_cal.bag": "monday", "monday_circle.bag": "monday"}
    assert "session monday (2 bags): clock_rate auto: 1.02" in notes
    assert "session monday (2 bags): body_in_base auto (every bag together)" in notes
    assert "monday_circle.bag: its own motion does not fix the body's yaw: it takes the session's" in notes
    assert "differs from the other bags'" not in notes  # one body, one rate: no bag is named
    assert set(legs.bag) == {"monday_cal.bag", "monday_circle.bag"}
    dev = _deviation(legs, recs)
    assert np.max(np.abs(dev[:, :2])) < 3e-3 and np.max(np.abs(dev[:, 2])) < 1.2e-2
    circle = dev[legs.bag.to_numpy() == "monday_circle.bag"]
    assert len(circle) >= 5 and np.sqrt(np.mean(circle[:, 2] ** 2)) < 4e-3  # the jitter's 2 mrad at both ends


def test_a_bag_whose_marker_moved_is_named_and_alone_is_estimated_alone(lab, tmp_path, capsys):
    d, recs = lab
    bags = [d / "bags" / "tuesday_cal.bag", d / "bags" / "tuesday_moved.bag"]
    s = tmp_path / "lab.yaml"
    s.write_text(yaml.safe_dump(_setup(by="pattern", pattern="^(tuesday)_")))
    code, _, err = run(["extract", *bags, "--setup", s, "--out", tmp_path / "L.csv"], capsys)
    assert code == 0, err
    named = [line for line in err.splitlines() if "its own body yaw differs from the other bags' by" in line]
    assert named and all("list it in session.alone" in line for line in named), err
    assert any("tuesday_moved.bag" in line for line in named) or len(named) == 2
    s.write_text(yaml.safe_dump(_setup(by="pattern", pattern="^(tuesday)_", alone=["tuesday_moved.bag"])))
    code, _, err = run(["extract", *bags, "--setup", s, "--out", tmp_path / "L2.csv"], capsys)
    assert code == 0 and "differs from the other bags'" not in err and "tuesday_moved.bag: estimated alone (session.alone)" in err
    dev = _deviation(read_legs(tmp_path / "L2.csv"), recs)
    assert np.max(np.abs(dev[:, :2])) < 3e-3 and np.max(np.abs(dev[:, 2])) < 1.2e-2


def test_leave_out_leaves_a_bag_out_and_says_so(lab):
    d, _ = lab
    setup = setup_from_dict(_setup(leave_out=["monday_circle.bag", "nope.bag"]), "lab.yaml")
    legs = extract_legs([d / "bags" / "monday_cal.bag", d / "bags" / "monday_circle.bag"], setup=setup)
    assert set(legs.bag) == {"monday_cal.bag"}
    notes = "\n".join(legs.attrs["notes"])
    assert "monday_circle.bag: left out (session.leave_out)" in notes and "session.leave_out: nope.bag is none of the bags given" in notes


def test_by_bag_shares_nothing(lab):
    d, _ = lab
    with pytest.raises(JouError, match="monday_circle.bag.*body_in_base auto: this bag's motion"):
        extract_legs([d / "bags"], setup=setup_from_dict(_setup(by="bag"), "lab.yaml"))


@pytest.mark.parametrize("session, key, text", [
    ({"by": "day"}, "session.by", "expected 'input', 'bag', 'pattern' or 'all'"),
    ({"by": "pattern"}, "session.pattern", "by: pattern needs a pattern"),
    ({"pattern": "x"}, "session.pattern", "applies to 'by: pattern' only"),
    ({"by": "pattern", "pattern": "(["}, "session.pattern", "not a regular expression"),
    ({"alone": "a.bag"}, "session.alone", "expected a list of bag file names"),
    ({"alone": ["a.bag"], "leave_out": ["a.bag"]}, "session.alone", "estimated alone or left out, not both"),
    ({"shared": []}, "session.shared", "unknown key"),
])  # fmt: skip
def test_a_bad_session_rule_is_one_line_naming_the_key(tmp_path, capsys, session, key, text):
    s = tmp_path / "lab.yaml"
    doc = _setup()
    doc["session"] = session
    s.write_text(yaml.safe_dump(doc))
    one_error(*run(["extract", tmp_path, "--setup", s, "--out", tmp_path / "L.csv"], capsys)[::2], f"lab.yaml: {key}", text)
