"""Absurd values in setups, bags and logs (issue 20 items 7, 8, 10): each is a correct result or one
line ``jou: error: <where>: <what>`` with exit 1, nothing written, no traceback and no raw numpy
warning (any warning fails these tests: they run with warnings as errors).

Oracles: the synthetic recordings of tests/synth_robot.py, whose legs are known; a sample that is
dropped leaves exactly the legs that do not touch it.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))
import synth_robot as sr  # noqa: E402
from _import_files import arc_ticks, write_motive, write_ticks  # noqa: E402

from _cli import one_error, run  # noqa: E402
from jou_lib.io.formats import read_legs  # noqa: E402


@pytest.fixture(autouse=True)
def _warnings_are_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


SETUP = {"name": "lab", "topics": {"odom_filtered": sr.ODOM_TOPIC},
         "reference": {"kind": "pose", "topic": sr.MOCAP_TOPIC, "body_in_base": [0.0, 0.0, 0.0], "clock_offset": 0.0},
         "legs": {"split": "distance", "length": 0.5},
         "groups": {"by": "measured", "vx_edges": [0.1, 0.3], "vtheta_edges": [-1.0, 1.0]}}  # fmt: skip


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    root = tmp_path_factory.mktemp("bounds")
    drive = sr.Drive(((0.0, 0.0, 1.0), (0.2, 0.0, 12.0), (0.0, 0.0, 1.0)))
    rec = sr.record(drive, jitter_m=3e-4, seed=3)
    setup = root / "lab.yaml"
    setup.write_text(yaml.safe_dump(SETUP))
    return {"root": root, "rec": rec, "bag": rec.write(root / "run.bag"), "setup": setup}


def _setup(tmp_path: Path, **edits) -> Path:
    doc = yaml.safe_load(yaml.safe_dump(SETUP))
    for key, value in edits.items():
        section, _, name = key.partition("__")
        doc[section][name] = value
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


@pytest.mark.parametrize("edits, expect", [
    ({"topics__odom_filtered": None}, "topics.odom_filtered: expected a topic name, got null"),
    ({"reference__clock_offset": 1e12}, "reference.clock_offset: must lie within ±9.2e+09 s"),
    ({"reference__clock_offset": -1e300}, "reference.clock_offset: must lie within ±9.2e+09 s"),
    ({"legs__split": "events"}, "legs.split: events cuts a leg between consecutive reference messages"),
])  # fmt: skip
def test_a_setup_that_cannot_be(lab, tmp_path, capsys, edits, expect):
    """Item 8: these were tracebacks (a TypeError, an OverflowError); every command refuses them."""
    s = _setup(tmp_path, **edits)
    for argv in (["extract", lab["bag"]], ["tum", lab["bag"]], ["export", lab["bag"]]):
        out = tmp_path / "out"
        one_error(*run([*argv, "--setup", s, "--out", out], capsys)[::2], "s.yaml", expect)
        assert not out.exists()


def test_a_clock_offset_that_moves_the_stamps_out_of_int64(lab, tmp_path, capsys):
    """Within ±9.2e9 s but with stamps at 1.7e9 s: the sum leaves int64 ns; said, not wrapped around."""
    s = _setup(tmp_path, reference__clock_offset=9.1e9)
    one_error(*run(["extract", lab["bag"], "--setup", s, "--out", tmp_path / "L.csv"], capsys)[::2],
              "reference.clock_offset", "outside int64 nanoseconds")  # fmt: skip
    assert not (tmp_path / "L.csv").exists()


def test_a_leg_length_below_the_paths_resolution(lab, tmp_path, capsys):
    """Item 7: legs.length 1e-13 looped forever (a leg's end never passed its start in floating point);
    a leg must be longer than the chords the path is measured over (20 × the mocap's 0.3 mm: 6 mm)."""
    s = _setup(tmp_path, legs__length=1e-13)
    line = one_error(*run(["extract", lab["bag"], "--setup", s, "--out", tmp_path / "L.csv"], capsys)[::2], "legs.length: 1e-13 m")
    assert "is not longer than the chords the reference's path is measured over" in line
    s = _setup(tmp_path, legs__length=0.02)  # above the resolution: many short legs, each ending after it starts
    code, _, err = run(["extract", lab["bag"], "--setup", s, "--out", tmp_path / "L.csv"], capsys)
    assert code == 0, err
    legs = read_legs(tmp_path / "L.csv")
    assert len(legs) > 100 and (legs["t_end_ns"] > legs["t_start_ns"]).all()


def test_the_legs_of_a_bag_are_bounded(lab, tmp_path, capsys, monkeypatch):
    from jou_lib.pipeline import legs

    monkeypatch.setattr(legs, "MAX_LEGS_PER_BAG", 3)
    one_error(*run(["extract", lab["bag"], "--setup", lab["setup"], "--out", tmp_path / "L.csv"], capsys)[::2],
              "legs.length", "more than 3 legs (MAX_LEGS_PER_BAG)")  # fmt: skip


@pytest.mark.parametrize("value", [1e308, 1e30, float("nan")])
def test_an_absurd_reference_sample_is_dropped(lab, tmp_path, capsys, value):
    """Item 7: one reference sample at 1e308 (or 1e30) m looped forever: the path jumped past where a
    0.5 m step can still be added in floating point. It is no measurement: dropped like a NaN sample,
    and reported; the legs around it are the clean recording's but the one across it."""
    clean = tmp_path / "clean.csv"
    assert run(["extract", lab["bag"], "--setup", lab["setup"], "--out", clean], capsys)[0] == 0
    m = lab["rec"].mocap.copy()
    k = 600  # 6 s into the run: mid-leg
    m.loc[k, "x"] = value
    bag = lab["rec"].write(tmp_path / "glitch.bag", mocap=m)
    code, _, err = run(["extract", bag, "--setup", lab["setup"], "--out", tmp_path / "L.csv"], capsys)
    assert code == 0, err
    what = "non-finite reference sample(s) dropped" if math.isnan(value) else "reference sample(s) beyond 1e+08 m (MAX_POSITION_M"
    assert f"glitch.bag: {sr.MOCAP_TOPIC}: 1 {what}" in err and f"sample {k + 1}," in err
    a, b = read_legs(clean), read_legs(tmp_path / "L.csv")
    assert abs(len(a) - len(b)) <= 1
    same = b.merge(a, on=["t_start_ns", "t_end_ns"], suffixes=("", "_clean"))
    assert len(same) >= len(a) - 2  # a leg may start or end a sample apart near the dropped one
    np.testing.assert_allclose(same["e_x"], same["e_x_clean"], atol=1e-12)


@pytest.mark.parametrize("value", [1e308, float("nan")])
def test_apply_and_annotate_refuse_an_odometry_pose_that_is_no_measurement(lab, tmp_path, capsys, value):
    """A NaN pose made every later distance NaN (no update after it, NaN covariances, exit 0); a pose at
    1e308 m overflowed the velocities (a raw warning). Both name the message."""
    from jou_lib.io.formats import write_model
    from jou_lib.models.quadratic import QuadraticModel, SideFit

    o = lab["rec"].odom.copy()
    o.loc[200, "x"] = value
    bag = lab["rec"].write(tmp_path / "odo.bag", odom=o)
    X = np.zeros((3, 9))
    X[2, 3:] = [1e-6, 0, 0, 1e-6, 0, 1e-6]  # a constant covariance, no mean error
    model = tmp_path / "m.yaml"
    write_model(QuadraticModel(0.5, SideFit(X, np.zeros(9), (-0.5, 0.0, 0.5), (0.2, 0.2, 0.2)), None), model)
    for argv, out in ((["apply", model, bag], tmp_path / "P.csv"), (["annotate", model, bag], tmp_path / "A.bag")):
        one_error(*run([*argv, "--setup", lab["setup"], "--out", out], capsys)[::2], f"odo.bag: {sr.ODOM_TOPIC}: message 201",
                  "not finite or beyond 1e+08 m")  # fmt: skip
        assert not out.exists()
    # the extract drops it and breaks the leg across it instead (the pose pipeline's rule)
    code, _, err = run(["extract", bag, "--setup", lab["setup"], "--out", tmp_path / "L.csv"], capsys)
    assert code == 0 and "no leg across it" in err, err


# --- the importers (item 10) ---------------------------------------------------------------------


def _ticks(tmp_path: Path, times=None, left=None) -> Path:
    n = 300
    ms = 1_700_000_000_000 + 20 * np.arange(n)
    L, R = arc_ticks(n, 7, 11)
    return write_ticks(tmp_path / "t.csv", ms if times is None else times, L if left is None else left, R)


TICKS = ["--ticks-per-rev", "1000", "--radius", "0.05", "--track", "0.3", "--time-unit", "ms"]


def test_huge_values_in_a_ticks_log(tmp_path, capsys):
    n = 300
    L, _ = arc_ticks(n, 7, 11)
    for left, expect in (([*L[:100], "1e308", *L[101:]], "t.csv:102: left 1e308 is beyond any counter"),
                         ([*L[:100], 10**30, *L[101:]], "t.csv:102: left 1000000000000000000000000000000 is beyond any counter")):  # fmt: skip
        f = _ticks(tmp_path, left=left)
        one_error(*run(["import", "ticks", f, *TICKS, "--out", tmp_path / "x.bag"], capsys)[::2], expect)
    ms = 1_700_000_000_000 + 20 * np.arange(n)
    f = _ticks(tmp_path, times=[*ms[:-1], "1e308"])
    one_error(*run(["import", "ticks", f, *TICKS, "--out", tmp_path / "x.bag"], capsys)[::2], "t.csv:301", "outside the ROS1 time range")
    f = _ticks(tmp_path)
    one_error(*run(["import", "ticks", f, *TICKS[:4], "--track", "0.3", "--period", "1e308", "--out", tmp_path / "x.bag"], capsys)[::2],
              "outside the ROS1 time range")  # fmt: skip
    args = ["import", "ticks", f, "--ticks-per-rev", "1000", "--radius", "1e300", "--track", "0.3", "--time-unit", "ms"]
    one_error(*run([*args, "--out", tmp_path / "x.bag"], capsys)[::2], "t.csv: /odom: x of message 2", "not finite", "--radius")
    assert not (tmp_path / "x.bag").exists()


def test_huge_values_in_a_mocap_export_or_a_tum_file(tmp_path, capsys):
    from scipy.spatial.transform import Rotation

    n = 300
    x = 0.01 * np.arange(n)
    pos = np.c_[x, np.zeros(n), np.zeros(n)]
    pos[100, 0] = 1e308
    write_motive(tmp_path / "m.csv", 0.01 * np.arange(n), {"robot": (Rotation.identity(n).as_quat(), pos)})
    one_error(*run(["import", "motive", tmp_path / "m.csv", "--out", tmp_path / "m.bag"], capsys)[::2],
              "m.csv:108: robot: position", "beyond 1e+08 m (MAX_POSITION_M)")  # fmt: skip
    t = 1.7e9 + 0.02 * np.arange(n)
    good, bad = tmp_path / "o.tum", tmp_path / "r.tum"
    good.write_text("".join(f"{a:.6f} {b!r} 0 0 0 0 0 1\n" for a, b in zip(t, x.tolist())))
    bad.write_text("".join(f"{a:.6f} {b!r} 0 0 0 0 0 1\n" for a, b in zip(t, [*x[:100].tolist(), 1e308, *x[101:].tolist()])))
    for odom, ref in ((good, bad), (bad, good)):
        one_error(*run(["import", "tum", odom, ref, "--out", tmp_path / "t.bag"], capsys)[::2], f"{bad.name}:101", "beyond 1e+08 m")
    tt = 0.01 * np.arange(n)
    tt[-1] = 1e308
    write_motive(tmp_path / "mt.csv", tt, {"robot": (Rotation.identity(n).as_quat(), np.c_[x, np.zeros(n), np.zeros(n)])})
    one_error(*run(["import", "motive", tmp_path / "mt.csv", "--out", tmp_path / "m.bag"], capsys)[::2],
              "mt.csv:307: Time 1e+308 s is outside int64 nanoseconds")  # fmt: skip
    assert not list(tmp_path.glob("*.bag"))
