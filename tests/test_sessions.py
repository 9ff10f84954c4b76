"""jou_lib.pipeline.sessions: several (setup, bags) pairs pooled, each session extracted with its own setup;
one session gives exactly the single call; trajectories pooled or kept apart; the errors of a malformed list."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from jou_lib.errors import JouError
from jou_lib.pipeline.extract import extract_legs
from jou_lib.pipeline.pose_tracks import leg_tracks
from jou_lib.pipeline.sessions import session_leg_tracks, session_legs, session_runs, session_table, sessions

from test_pose_tracks import _filtered, _raw, _setup, _straight, _write


def _setup_file(path, name, body):
    s = _setup(clock_offset=0.3, body=body)
    doc = {"name": name, "topics": {"odom_filtered": "/odometry/filtered", "odom_raw": "/odom"},
           "reference": {"kind": "pose", "topic": "/ref/pose", "body_in_base": list(body), "clock_offset": 0.3},
           "legs": {"split": "distance", "length": s.legs.length},
           "groups": {"by": "measured", "vx_edges": [-0.5, -0.1, 0.1, 0.5], "vtheta_edges": [-3.0, -0.1, 0.1, 3.0]}}  # fmt: skip
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def two_sessions(tmp_path_factory):
    """Two days, the body defined anew: day A's body at yaw 0.4, day B's at −1.0, each day's setup
    stating its own; the same trial name on both days."""
    d = tmp_path_factory.mktemp("sessions")
    (d / "a").mkdir()
    (d / "b").mkdir()
    for k in (1, 2):
        _write(d / "a" / f"trial_{k}.bag", 7.5, _straight, _filtered, _raw, body=(0.05, -0.02, 0.4), ref_lag_s=0.3)
    _write(d / "b" / "trial_1.bag", 7.5, _straight, _filtered, _raw, body=(0.0, 0.03, -1.0), ref_lag_s=0.3)
    _setup_file(d / "a.yaml", "lab", (0.05, -0.02, 0.4))
    _setup_file(d / "b.yaml", "lab", (0.0, 0.03, -1.0))
    return d


def test_one_session_is_the_single_call(two_sessions):
    d = two_sessions
    one = sessions(None, base=d, setup="a.yaml", bags="a/trial_*.bag")
    assert [s.name for s in one] == ["lab"] and [p.name for p in one[0].inputs] == ["trial_1.bag", "trial_2.bag"]
    legs = session_legs(one)
    ref = extract_legs(sorted((d / "a").glob("*.bag")), setup=d / "a.yaml")
    pd.testing.assert_frame_equal(legs.drop(columns="session"), ref.drop(columns="session"))
    assert (legs["session"] == "lab").all() and legs.attrs["notes"] == ref.attrs["notes"]
    lt, tracks = session_leg_tracks(one, trajectories="session")  # one session: nothing renamed
    ref_lt, ref_tracks = leg_tracks(sorted((d / "a").glob("*.bag")), d / "a.yaml")
    pd.testing.assert_frame_equal(lt.drop(columns="session"), ref_lt.drop(columns="session"))
    assert lt.attrs["clock_offset_s"] == ref_lt.attrs["clock_offset_s"]
    assert [t.trajectory for t in tracks] == [t.trajectory for t in ref_tracks]


def test_several_sessions_each_with_its_setup(two_sessions):
    d = two_sessions
    spec = [{"setup": "a.yaml", "bags": ["a"]}, {"setup": "b.yaml", "bags": ["b/trial_1.bag"]}]
    ss = sessions(spec, base=d)
    assert [s.name for s in ss] == ["lab-1", "lab-2"]  # the setups share a name: numbered
    legs = session_legs(ss)
    assert list(legs["session"].unique()) == ["lab-1", "lab-2"] and len(legs) == 9
    # the same drive on both days, each seen through its own body_in_base: the same leg errors
    a, b = (legs[(legs.session == s) & (legs.bag == "trial_1.bag")] for s in ("lab-1", "lab-2"))
    np.testing.assert_allclose(a[["e_x", "e_y", "e_theta"]].to_numpy(), b[["e_x", "e_y", "e_theta"]].to_numpy(), atol=1e-9)
    assert set(legs["trajectory"]) == {"lab"}  # measured groups: every leg carries the setup's name, the bins pool both days
    lt, tracks = session_leg_tracks(ss, trajectories="session")
    assert sorted(set(lt["trajectory"])) == ["lab-1/trial_1", "lab-1/trial_2", "lab-2/trial_1"]
    assert [t.trajectory for t in tracks] == list(lt["trajectory"])
    assert set(lt.attrs["clock_offset_s"]) == {"lab-1/trial_1", "lab-1/trial_2", "lab-2/trial_1"}
    assert all(n.startswith(("lab-1: ", "lab-2: ")) for n in lt.attrs["notes"])
    # with one setup for both days, day B's body yaw is 1.4 rad off: the legs show it
    wrong = session_legs(sessions([{"setup": "a.yaml", "bags": ["a", "b"], "name": "one"}], base=d))
    assert np.abs(wrong[wrong.bag == "trial_1.bag"]["e_y"]).max() > 0.1
    runs = session_runs(ss, trajectories="session")
    assert [(n, b.name, st.reference.body_in_base[2]) for n, b, st in runs] == [
        ("lab-1/trial_1", "trial_1.bag", 0.4), ("lab-1/trial_2", "trial_2.bag", 0.4), ("lab-2/trial_1", "trial_1.bag", -1.0)]
    per_bag = lambda bags, setup: pd.DataFrame({"trajectory": [b.stem for b in bags], "yaw": setup.reference.body_in_base[2]})  # noqa: E731
    tab = session_table(ss, per_bag, trajectories="session").set_index("trajectory")
    assert tab.loc["lab-2/trial_1", "session"] == "lab-2" and tab.loc["lab-2/trial_1", "yaw"] == -1.0
    assert tab.loc["lab-1/trial_2", "yaw"] == 0.4


@pytest.mark.parametrize("spec, match", [
    ([], "non-empty list"),
    ({"setup": "a.yaml", "bags": ["a"]}, "non-empty list"),
    ([{"setup": "a.yaml"}], "keys setup, bags"),
    ([{"setup": "a.yaml", "bags": ["a"], "colour": 1}], "keys setup, bags"),
    ([{"setup": "a.yaml", "bags": "a"}], "non-empty list of bags"),
    ([{"setup": "a.yaml", "bags": ["nothing/*.bag"]}], "no bag, baglist or folder"),
    ([{"setup": "a.yaml", "bags": ["a"], "name": "x"}, {"setup": "b.yaml", "bags": ["b"], "name": "x"}], "named alike"),
])  # fmt: skip
def test_malformed_sessions(two_sessions, spec, match):
    with pytest.raises(JouError, match=match):
        sessions(spec, base=two_sessions)
    with pytest.raises(JouError, match="one session"):
        sessions(None, base=two_sessions)
    with pytest.raises(ValueError):
        session_legs(sessions(None, base=two_sessions, setup="a.yaml", bags="a"), trajectories="merge")


def test_an_entry_of_a_sessions_list_is_one_session_of_loose_bags(tmp_path):
    """session.by: all — the bags of a sessions list's entry, given loose (not as a folder), form one
    session: one body in base_link estimated from all of them, as a folder of them would; a setup's
    by: all does the same for bags given to jou extract."""
    import synth_robot as sr

    from jou_lib.io.setup import setup_from_dict
    from jou_lib.pipeline.extract import extract_legs

    runs = tmp_path / "runs"
    for k, drive in enumerate((sr.calibration_run(0.1, 0.4), sr.straight_run(0.1, 2.0), sr.calibration_run(0.15, 0.6))):
        sr.record(drive, jitter_m=3e-4, jitter_rad=1e-3, body=(0.04, -0.01, 0.3), seed=k).write(runs / f"r{k}.bag")
    doc = sr.pose_setup(clock_rate=1.0)
    loose = sorted(runs.glob("*.bag"))
    folder = extract_legs([runs], setup=setup_from_dict(doc, "lab.yaml"))
    alone = extract_legs(loose, setup=setup_from_dict(doc, "lab.yaml"))  # by: input, loose bags: each its own session
    doc["session"] = {"by": "all"}
    together = extract_legs(loose, setup=setup_from_dict(doc, "lab.yaml"))
    assert set(together["session"]) == {"newcomer"} and set(alone["session"]) == {"r0", "r1", "r2"}
    cols = ["e_x", "e_y", "e_theta"]
    np.testing.assert_array_equal(together[cols].to_numpy(), folder[cols].to_numpy())
    assert alone[cols].shape != folder[cols].shape or not np.array_equal(alone[cols].to_numpy(), folder[cols].to_numpy())
    (tmp_path / "lab.yaml").write_text(yaml.safe_dump(sr.pose_setup(clock_rate=1.0)))
    spec = [{"setup": tmp_path / "lab.yaml", "bags": [str(p) for p in loose], "name": "monday"}]
    listed = session_legs(sessions(spec))
    np.testing.assert_array_equal(listed[cols].to_numpy(), folder[cols].to_numpy())


@pytest.mark.parametrize("n_sessions, bags, unit", [(3, 2, "session"), (1, 4, "bag"), (3, 1, "bag")])
def test_calibrates_default_unit_is_the_session_where_its_bags_share_estimates(n_sessions, bags, unit):
    """jou calibrate --heldout auto (the default): the session is the unit where a session's bags share a
    pooled estimate (here body_in_base: auto) and there are 3 sessions or more; else the bag, said when
    they share one (fewer sessions); nothing said when no bag shares anything with another."""
    from types import SimpleNamespace

    import synth_robot as sr

    from jou_lib.io.setup import setup_from_dict
    from jou_lib.pipeline.sessions import Session
    from jou_lib.workflows.calibrate import held_out_unit

    setup = setup_from_dict(sr.pose_setup(clock_rate=1.0), "lab.yaml")
    sess = [Session(f"s{k}", setup, ()) for k in range(n_sessions)]
    cl = SimpleNamespace(bags=pd.DataFrame({"session": [f"s{k}" for k in range(n_sessions) for _ in range(bags)],
                                            "bag": [f"b{k}_{j}.bag" for k in range(n_sessions) for j in range(bags)]}))  # fmt: skip
    got, why = held_out_unit("auto", cl, sess)
    assert got == unit
    assert bool(why) == (bags > 1)
    assert held_out_unit("bag", cl, sess) == ("bag", "")
