"""Topics as recorded: a bag whose topic names have no leading slash (allowed in ROS 1) is read with
the setup's names either way, the tables keyed by the setup's names."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd
import pytest

from jou_lib.errors import JouError
from jou_lib.io import bags
from jou_lib.io.setup import load_setup
from jou_lib.pipeline.recording import read_tables, recorded_name

BAG = Path(__file__).resolve().parents[1] / "data" / "sim" / "uncertainty" / "straight_2.bag"


def _slashless_copy(tmp_path: Path) -> Path:
    """The bag's supported topics written back with the leading slash removed."""
    present = bags.list_topics(BAG)
    tables = bags.read_topics(BAG, list(present))
    out = tmp_path / "slashless.bag"
    bags.write_bag(out, {t.lstrip("/"): (present[t], df) for t, df in tables.items()})
    return out


def _same(a: dict[str, pd.DataFrame], b: dict[str, pd.DataFrame]) -> None:
    assert list(a) == list(b)
    for topic in a:
        pd.testing.assert_frame_equal(a[topic], b[topic], check_exact=True)


@pytest.mark.skipif(not BAG.exists(), reason="simulated data not made (make data)")
def test_slashless_bag_with_the_setups_names(tmp_path: Path) -> None:
    copy = _slashless_copy(tmp_path)
    assert all(not t.startswith("/") for t in bags.list_topics(copy))
    setup = load_setup()
    _same(read_tables(copy, setup=setup), read_tables(BAG, setup=setup))


@pytest.mark.skipif(not BAG.exists(), reason="simulated data not made (make data)")
def test_slashless_setup_names_on_a_slashed_bag() -> None:
    setup = load_setup()
    names = {f.name: getattr(setup.topics, f.name) for f in dataclasses.fields(setup.topics)}
    bare = dataclasses.replace(setup, topics=dataclasses.replace(setup.topics, **{
        k: v.lstrip("/") for k, v in names.items() if v is not None}),
        reference=dataclasses.replace(setup.reference, topic=setup.reference.topic.lstrip("/")))  # fmt: skip
    got, want = read_tables(BAG, setup=bare), read_tables(BAG, setup=setup)
    assert list(got) == [t.lstrip("/") for t in want]
    for a, b in zip(got.values(), want.values(), strict=True):
        pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_recorded_name() -> None:
    present = ["odometry/filtered", "/cmd_vel", "imu"]
    assert recorded_name("/odometry/filtered", present) == "odometry/filtered"
    assert recorded_name("cmd_vel", present) == "/cmd_vel"
    assert recorded_name("imu", present) == "imu"
    assert recorded_name("/gone", present) == "/gone"
    assert recorded_name("/imu", ["imu", "/imu"]) == "/imu"  # recorded as named: that one


@pytest.mark.skipif(not BAG.exists(), reason="simulated data not made (make data)")
def test_a_topic_absent_either_way_names_the_setups_name(tmp_path: Path) -> None:
    present = bags.list_topics(BAG)
    tables = bags.read_topics(BAG, [t for t in present if t != "/cmd_vel"])
    out = tmp_path / "no_cmd.bag"
    bags.write_bag(out, {t.lstrip("/"): (present[t], df) for t, df in tables.items()})
    with pytest.raises(JouError) as err:
        read_tables(out, setup=load_setup())
    assert err.value.where == "no_cmd.bag: /cmd_vel" and "topic missing from the bag" in str(err.value)


@pytest.mark.skipif(not BAG.exists(), reason="simulated data not made (make data)")
def test_jou_apply_reads_a_slashless_bag_as_the_slashed_one(tmp_path: Path) -> None:
    """jou apply (the model's covariances along a bag) gives the same poses on the slash-less copy."""
    from jou_lib.pipeline.apply import apply_model

    model = Path(__file__).resolve().parents[1] / "data" / "thesis" / "published_model.yaml"
    copy = _slashless_copy(tmp_path)
    pd.testing.assert_frame_equal(apply_model(model, copy), apply_model(model, BAG), check_exact=True)


@pytest.mark.skipif(not BAG.exists(), reason="simulated data not made (make data)")
def test_jou_annotate_writes_a_slashless_bag_as_the_slashed_one(tmp_path: Path) -> None:
    """jou annotate reads and rewrites the odometry of the slash-less copy under its own name: the same
    covariances in the same number of messages."""
    import numpy as np

    from jou_lib.pipeline.annotate import annotate_bag

    model = Path(__file__).resolve().parents[1] / "data" / "thesis" / "published_model.yaml"
    a = annotate_bag(model, _slashless_copy(tmp_path), tmp_path / "a.bag")
    b = annotate_bag(model, BAG, tmp_path / "b.bag")
    assert a.topic == "odometry/filtered" and b.topic == "/odometry/filtered"
    assert a.n_edited == b.n_edited > 0
    np.testing.assert_array_equal(a.annotation.pose, b.annotation.pose)
