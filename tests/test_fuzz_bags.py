"""Broken bags through `jou extract` and `jou export`: truncated at many cut points, bytes flipped in
chunk data and in the index, topics missing or of the wrong type, NaN/inf in poses and triplets,
empty bags. Each case ends in exit 1 with one line naming the bag, or in a reported decision —
never a traceback, a hang or an output file left behind.
"""

from __future__ import annotations

import io
import shutil
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from jou_lib.io.bags import read_topics, write_bag
from jou_lib.cli import main
from jou_lib.io.setup import default_setup

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml


SETTINGS = settings(max_examples=30, deadline=30000, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def one_bag(tmp_path_factory):
    """One simulated bag of 2 loops (uncompressed) and its baglist."""
    root = tmp_path_factory.mktemp("fuzzbags")
    code, _, err = run(["simulate", "uncertainty", "--out", str(root / "sim"), "--loops", "2", "--seed", "9"])
    assert code == 0, err
    return root / "sim" / "straight_1.bag"


_BYTES: dict = {}


def _data(bag: Path) -> bytes:
    if bag not in _BYTES:
        _BYTES[bag] = bag.read_bytes()
    return _BYTES[bag]


def _case(tmp_path, data: bytes, loops: int = 2):
    case = tmp_path / "case"
    if case.exists():
        shutil.rmtree(case)
    case.mkdir(parents=True)
    (case / "run.bag").write_bytes(data)
    (case / "run.baglist").write_text(f'LEFT "fuzz"\nrun.bag {loops}\n')
    return case


def _check(code, err, out: Path, bag_name="run.bag"):
    if code == 0:
        assert out.exists()
        return
    assert code == 1, err
    lines = [ln for ln in err.splitlines() if ln.startswith("jou: error: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert bag_name in lines[0] or ".baglist" in lines[0], lines[0]
    assert not out.exists() and not list(out.parent.glob(f".{out.name}*"))


@seed(11)
@SETTINGS
@given(frac=st.floats(0.0, 0.999))
def test_truncated_bags(one_bag, tmp_path, frac):
    data = _data(one_bag)
    case = _case(tmp_path, data[: int(len(data) * frac)])
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    _check(code, err, out)


@seed(12)
@SETTINGS
@given(where=st.floats(0.0, 0.999), n=st.integers(1, 16), value=st.integers(0, 255))
def test_flipped_bytes(one_bag, tmp_path, where, n, value):
    data = _data(one_bag)
    b = bytearray(data)
    k = int(where * (len(b) - n))
    b[k : k + n] = bytes([value]) * n
    case = _case(tmp_path, bytes(b))
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    _check(code, err, out)


@seed(13)
@SETTINGS
@given(k=st.integers(0, 4095), value=st.integers(0, 255))
def test_flipped_bytes_in_the_index(one_bag, tmp_path, k, value):
    """The index (connection and chunk-info records) sits at the end of a ROS1 bag."""
    data = _data(one_bag)
    b = bytearray(data)
    i = len(b) - 1 - (k % min(4096, len(b) - 1))
    b[i] = value
    case = _case(tmp_path, bytes(b))
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    _check(code, err, out)


def _tables(bag: Path):
    topics = [JACKAL.topics.odom_raw, JACKAL.topics.odom_filtered, JACKAL.topics.cmd_vel, JACKAL.reference.topic]
    return {t: df for t, df in read_topics(bag, topics).items()}


def _rewrite(tables, path: Path, drop=(), retype=None):
    out = {}
    for topic, df in tables.items():
        if topic in drop:
            continue
        out[topic] = (df.attrs["msgtype"], df)
    if retype:
        topic, (msgtype, df) = retype
        out[topic] = (msgtype, df)
    write_bag(path, out)


@pytest.mark.parametrize("topic", [JACKAL.topics.odom_raw, JACKAL.topics.odom_filtered, JACKAL.topics.cmd_vel, JACKAL.reference.topic])
def test_missing_topic_names_bag_and_topic(one_bag, tmp_path, topic):
    tables = _tables(one_bag)
    case = _case(tmp_path, b"")
    _rewrite(tables, case / "run.bag", drop=(topic,))
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    assert code == 1 and topic in err and "run.bag" in err, err
    assert not out.exists()


def test_topic_of_the_wrong_type(one_bag, tmp_path):
    tables = _tables(one_bag)
    cmd = tables.pop(JACKAL.topics.cmd_vel)
    case = _case(tmp_path, b"")
    odo = tables[JACKAL.topics.odom_raw]
    _rewrite(tables, case / "run.bag", retype=(JACKAL.topics.cmd_vel, ("nav_msgs/msg/Odometry", odo)))
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    _check(code, err, out)
    assert len(cmd) > 0


def test_empty_bag(tmp_path):
    case = _case(tmp_path, b"")
    write_bag(case / "run.bag", {})
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    assert code == 1 and "run.bag" in err, err
    assert not out.exists()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_in_a_triplet_is_skipped_and_reported(one_bag, tmp_path, bad):
    tables = _tables(one_bag)
    leica = tables[JACKAL.reference.topic].copy()
    leica.attrs = tables[JACKAL.reference.topic].attrs
    leica.loc[leica.index[2], "x1"] = bad  # the third measurement: ends leg 2, starts leg 3
    tables[JACKAL.reference.topic] = leica
    case = _case(tmp_path, b"")
    _rewrite(tables, case / "run.bag")
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    # one loop survives (legs 1-2 need measurement 3: lost; legs 3-4 start at it: lost) -> or a clear error
    _check(code, err, out)
    if code == 0:
        assert "skip" in err.lower() or "degenerate" in err.lower() or "left out" in err.lower(), err


def test_nan_in_odometry_gives_a_clear_result(one_bag, tmp_path):
    tables = _tables(one_bag)
    odo = tables[JACKAL.topics.odom_filtered].copy()
    odo.attrs = tables[JACKAL.topics.odom_filtered].attrs
    odo.loc[odo.index[len(odo) // 2], ["x", "y"]] = np.nan
    tables[JACKAL.topics.odom_filtered] = odo
    case = _case(tmp_path, b"")
    _rewrite(tables, case / "run.bag")
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    _check(code, err, out)
    if code == 0:  # a NaN pose must not silently become a number in the legs
        import pandas as pd

        legs = pd.read_csv(out)
        assert legs[["e_x", "e_y", "e_theta"]].notna().all().all()


def test_salvage_reads_a_cut_bag_up_to_its_last_complete_chunk(one_bag, tmp_path):
    import pandas as pd

    data = _data(one_bag)
    full_case = _case(tmp_path / "full", data)
    assert run(["extract", str(full_case / "run.baglist"), "--out", str(full_case / "legs.csv")])[0] == 0
    full = pd.read_csv(full_case / "legs.csv")
    case = _case(tmp_path, data[: int(len(data) * 0.8)], loops=2)
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    assert code == 1 and "run.bag" in err and not out.exists()  # without --salvage: a clear error
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out), "--salvage"])
    assert code == 0, err
    assert "salvage: run.bag: salvaged" in err and "lost the last" in err
    part = pd.read_csv(out)
    assert 0 < len(part) < len(full)
    pd.testing.assert_frame_equal(part, full.iloc[: len(part)])  # the same legs, cut short


def test_salvage_bag_keeps_an_exact_prefix(one_bag, tmp_path):
    from jou_lib.io.bags import salvage_bag

    data = _data(one_bag)
    topics = [JACKAL.topics.odom_filtered, JACKAL.reference.topic, JACKAL.topics.imu]
    full = read_topics(one_bag, topics)
    for frac in (0.3, 0.7, 0.99):
        cut = tmp_path / f"cut{frac}.bag"
        cut.write_bytes(data[: int(len(data) * frac)])
        report = salvage_bag(cut, tmp_path / f"rep{frac}.bag")
        part = read_topics(tmp_path / f"rep{frac}.bag", topics)
        assert report.messages > 0 and report.kept_bytes < len(data)
        for t in topics:
            a = part[t].reset_index(drop=True)
            assert len(a) <= len(full[t])
            assert a.equals(full[t].iloc[: len(a)].reset_index(drop=True)), t
    with pytest.raises(Exception, match="nothing to salvage|no complete chunk"):
        (tmp_path / "tiny.bag").write_bytes(data[:5000])
        salvage_bag(tmp_path / "tiny.bag", tmp_path / "out.bag")
    assert not (tmp_path / "out.bag").exists()


def test_unsorted_and_repeated_stamps_are_reported_and_handled(one_bag, tmp_path):
    import pandas as pd

    tables = _tables(one_bag)
    case0 = _case(tmp_path / "ref", b"")
    _rewrite(tables, case0 / "run.bag")
    assert run(["extract", str(case0 / "run.baglist"), "--out", str(case0 / "legs.csv")])[0] == 0
    odo = tables[JACKAL.topics.odom_raw].copy()
    odo.attrs = tables[JACKAL.topics.odom_raw].attrs
    st = odo["stamp_ns"].to_numpy().copy()
    st[100], st[101] = st[101], st[100]  # one pair swapped
    st[300] = st[299]  # one repeated
    odo["stamp_ns"] = st
    tables[JACKAL.topics.odom_raw] = odo
    case = _case(tmp_path, b"")
    _rewrite(tables, case / "run.bag")
    out = case / "legs.csv"
    code, _, err = run(["extract", str(case / "run.baglist"), "--out", str(out)])
    assert code == 0, err
    assert "header stamps go backwards 1 times and repeat 1 times" in err
    # the stated rule: matching by receive time, so the legs are those of the clean bag
    pd.testing.assert_frame_equal(pd.read_csv(out), pd.read_csv(case0 / "legs.csv"))
