"""Faults of a pose reference and of the odometry (issue 20, items 2-5): each becomes correct, or one
line naming the place, and the legs around a fault survive. Oracle: tests/synth_robot.py recordings
(a robot driven 3 m forward and back at 0.2 m/s, a mocap with 0.2 mm / 1 mrad of jitter), whose every
leg's error is known; a faulty copy is compared with the clean one and with that truth."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

import synth_robot as S
from jou_lib.errors import JouError
from jou_lib.io.formats import write_tum
from jou_lib.io.setup import setup_from_dict
from jou_lib.pipeline.extract import extract_legs

BODY = (0.05, -0.02, 0.8)
NS = S.NS


@pytest.fixture(scope="module")
def rec() -> S.Recording:
    return S.record(S.straight_run(0.2, 3.0, still_s=2.0), jitter_m=2e-4, jitter_rad=1e-3, body=BODY, seed=4)


def _setup(**reference):
    ref = {"body_in_base": list(BODY), "clock_offset": 0.0, "clock_rate": 1.0} | reference
    return setup_from_dict(S.pose_setup(**ref), "faults.yaml")


def _legs(rec, tmp_path, name="f.bag", setup=None, **tables):
    return extract_legs(rec.write(tmp_path / name, **tables), setup=setup or _setup())


def _errors(legs) -> np.ndarray:
    return legs[["e_x", "e_y", "e_theta"]].to_numpy()


def _truthful(legs, rec) -> None:
    """Every leg's error is the truth's, within the jitter (0.2 mm, 1 mrad at both ends)."""
    for leg in legs.itertuples():
        d = np.abs(np.array([leg.e_x, leg.e_y, leg.e_theta]) - rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["e"])
        assert np.all(d <= [1.5e-3, 1.5e-3, 6e-3]), (leg.leg, d)


@pytest.fixture(scope="module")
def clean(rec, tmp_path_factory):
    legs = extract_legs(rec.write(tmp_path_factory.mktemp("clean") / "f.bag"), setup=_setup())
    assert len(legs) == 11 and not legs.attrs["skipped"]  # 6 m driven: 11 whole legs of 0.5 m after the first sample
    return legs


# --- item 2: quaternions that are not rotations ---------------------------------------------------


def test_a_scaled_quaternion_is_refused_naming_the_message(rec, tmp_path):
    m = rec.mocap.copy()
    m.loc[100, ["qx", "qy", "qz", "qw"]] *= 2.0
    with pytest.raises(JouError, match=r"f\.bag: /mocap/robot/pose: message 101 \(stamp \d+ ns\): the quaternion's norm is 2, "
                                       r"not 1 within 0\.01: not a rotation \(1 such message\(s\)\)"):  # fmt: skip
        _legs(rec, tmp_path, mocap=m)


def test_a_quaternion_a_little_off_is_normalised(rec, tmp_path, clean):
    m = rec.mocap.copy()
    m[["qx", "qy", "qz", "qw"]] *= 1.005  # rounding of a float32 export, and more
    legs = _legs(rec, tmp_path, mocap=m)
    np.testing.assert_allclose(_errors(legs), _errors(clean), atol=1e-9)


def test_a_zero_quaternion_in_a_tum_file_is_refused_naming_the_line(rec, tmp_path):
    m = rec.mocap
    yaw = 2 * np.arctan2(m["qz"], m["qw"])
    write_tum(tmp_path / "f.tum", m["stamp_ns"], np.column_stack([m["x"], m["y"], yaw]))
    lines = (tmp_path / "f.tum").read_text().splitlines()
    f = lines[51].split()
    lines[51] = " ".join(f[:4] + ["0.0"] * 4)  # line 52: the 51st pose
    (tmp_path / "f.tum").write_text("\n".join(lines) + "\n")
    setup = setup_from_dict(S.pose_setup(body_in_base=list(BODY), clock_offset=0.0, clock_rate=1.0, topic=None, file="{stem}.tum"), "t.yaml")
    with pytest.raises(JouError, match=r"f\.tum:52: the quaternion's norm is 0, not 1 within 0\.01: not a rotation"):
        _legs(rec, tmp_path, setup=setup)


# --- item 3: repeated and non-finite reference samples --------------------------------------------


def test_a_repeated_and_a_nan_sample_void_no_leg(rec, tmp_path, clean):
    m = rec.mocap.copy()
    m = pd.concat([m.iloc[:700], m.iloc[[699]], m.iloc[700:]], ignore_index=True)  # sample 700 twice
    m.loc[1500, "x"] = np.nan  # inside a leg
    legs = _legs(rec, tmp_path, mocap=m)
    notes = "\n".join(legs.attrs["notes"])
    assert "1 repeated reference stamp(s) counted once" in notes
    assert "1 non-finite reference sample(s) dropped (the first: sample 1501" in notes
    assert len(legs) == len(clean) and not legs.attrs["skipped"]
    _truthful(legs, rec)


def test_every_sample_twice_gives_the_same_legs(rec, tmp_path, clean):
    m = pd.concat([rec.mocap, rec.mocap]).sort_values("stamp_ns", kind="stable").reset_index(drop=True)
    m["time_ns"] = m["time_ns"] + np.arange(len(m)) % 2  # the copies recorded one after the other
    legs = _legs(rec, tmp_path, mocap=m)
    assert f"{len(rec.mocap)} repeated reference stamp(s) counted once" in "\n".join(legs.attrs["notes"])
    np.testing.assert_array_equal(legs["t_start_ns"], clean["t_start_ns"])
    np.testing.assert_allclose(_errors(legs), _errors(clean), atol=1e-12)


# --- item 4: clock steps and gaps ---------------------------------------------------------------


def _step_back(m: pd.DataFrame, at_s: float, step_s: float) -> pd.DataFrame:
    m = m.copy()
    after = m["time_ns"] >= S.T0 + int(at_s * NS)
    m.loc[after, "stamp_ns"] -= int(step_s * NS)  # an NTP step of the mocap's clock
    return m


def test_a_reference_clock_step_is_cut_and_each_part_aligned(rec, tmp_path):
    m = _step_back(rec.mocap, 18.0, 1.0)  # in the pause between the forward and the backward run
    legs = _legs(rec, tmp_path, mocap=m, setup=_setup(clock_offset="auto"))
    notes = "\n".join(legs.attrs["notes"])
    assert "the reference stamps step back 1.000 s at sample" in notes
    for part, true_s in ((1, 0.0), (2, 1.0)):  # each part's own offset, within 3σ: 0 before the step, +1 s after it
        m_ = re.search(rf"\(part {part} of 2\): clock offset ([-+]\d+\.\d+) s \(±(\d+\.\d) ms", notes)
        assert m_ and abs(float(m_.group(1)) - true_s) <= 3 * max(float(m_.group(2)), 0.1) * 1e-3, notes
    assert len(legs) >= 10  # the legs on either side (a leg across the pause, if any, is skipped)
    assert all("clock step" in s["reason"] for s in legs.attrs["skipped"])
    _truthful(legs, rec)


def test_a_reference_clock_step_with_a_fixed_offset_is_refused(rec, tmp_path):
    with pytest.raises(JouError, match="a fixed clock_offset cannot hold on both sides of the step; use clock_offset: auto"):
        _legs(rec, tmp_path, mocap=_step_back(rec.mocap, 18.0, 1.0))


def test_an_odometry_gap_while_driving_skips_the_legs_across_it(rec, tmp_path, clean):
    o = rec.odom
    t = (o["stamp_ns"] - S.T0) / NS
    legs = _legs(rec, tmp_path, odom=o[(t < 6.0) | (t > 11.0)].reset_index(drop=True))
    skipped = legs.attrs["skipped"]
    assert skipped and all("a gap of 5.0" in s["reason"] and "in /odom while the robot moves" in s["reason"] for s in skipped)
    for s in skipped:  # the legs listed are the ones across the gap
        assert s["t_start_ns"] < S.T0 + 11 * NS and s["t_end_ns"] > S.T0 + 6 * NS
    assert len(legs) + len(skipped) == len(clean)
    _truthful(legs, rec)


def test_a_reference_gap_while_driving_skips_the_legs_across_it(rec, tmp_path, clean):
    m = rec.mocap
    t = (m["time_ns"] - S.T0) / NS
    legs = _legs(rec, tmp_path, mocap=m[(t < 6.0) | (t > 7.0)].reset_index(drop=True))
    skipped = legs.attrs["skipped"]
    assert len(skipped) == 1 and re.match(r"a gap of 1\.0\d s in the reference \(/mocap/robot/pose\) while the robot moves", skipped[0]["reason"])
    _truthful(legs, rec)


# --- item 5: a non-finite odometry sample ---------------------------------------------------------


def test_one_nan_odometry_sample_skips_only_the_legs_it_touches(rec, tmp_path, clean):
    o = rec.odom.copy()
    o.loc[400, "x"] = np.nan  # 8 s in, while driving
    legs = _legs(rec, tmp_path, odom=o, setup=_setup(clock_offset="auto"))  # the clock is estimated without it
    assert "1 non-finite odometry sample(s) dropped" in "\n".join(legs.attrs["notes"])
    skipped = legs.attrs["skipped"]
    assert len(skipped) == 1 and "a non-finite odometry sample (/odom)" in skipped[0]["reason"]
    t_nan = int(o["stamp_ns"].iloc[400])
    assert skipped[0]["t_start_ns"] <= t_nan <= skipped[0]["t_end_ns"]
    assert len(legs) == len(clean) - 1
    _truthful(legs, rec)
