"""The acceptance limits of ``auto`` (the clock's precision, the body's position) are fractions of the
legs' length, not fixed millimetres: a fast car on 20 m legs with a 10 Hz reference of 1.5–2 cm noise
(tests/synth_robot.py, 5–15 m/s) is aligned, and its legs agree with the truth within the stated
precision; the same recording judged against 0.5 m legs is refused (the clock) or leaves the body
undetermined, as with the fixed limits of before (5 mm, 10 mm at 0.5 m legs), each message saying
the effect as a share of the leg."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

import synth_robot as S
from _cli import one_error, run
from jou_lib.core.geometry import yaw_from_quaternion
from jou_lib.errors import JouError
from jou_lib.io.setup import setup_from_dict
from jou_lib.pipeline.alignment import BODY_MAX_SD_FRACTION, body_max_sd_m
from jou_lib.pipeline.clock import MAX_CLOCK_ERROR_FRACTION, estimate_clock
from jou_lib.pipeline.extract import extract_legs

JITTER_M = 0.015
BODY = (1.2, 0.3, 0.1)  # the antenna's (tracked body's) pose in base_link


def _car(seed: int, jitter_m: float = JITTER_M, turn: float = 0.25, body=(0.0, 0.0, 0.0), epoch_s: float = 3.0):
    """A car: 14 stretches at 5–15 m/s, each turning at up to ``turn`` rad/s, 2 s ramps between them; a
    10 Hz reference of ``jitter_m`` noise on its own clock, ``epoch_s`` behind the odometry's."""
    rng = np.random.default_rng(100 + seed)
    segs = [(0.0, 0.0, 3.0)]
    segs += [(float(rng.uniform(5, 15)), float(rng.uniform(-turn, turn)), float(rng.uniform(3, 6))) for _ in range(14)]
    segs.append((0.0, 0.0, 3.0))
    return S.record(S.Drive(tuple(segs), ramp_s=2.0), odom_hz=50, mocap_hz=10, jitter_m=jitter_m, seed=seed, body=body,
                    ref_epoch_ns=S.T0 + int(epoch_s * S.NS))  # fmt: skip


def _arrays(rec):
    m, o = rec.mocap, rec.odom
    yaw = [yaw_from_quaternion(*(t[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw"))) for t in (m, o)]
    return (m["stamp_ns"].to_numpy(np.int64), np.c_[m["x"], m["y"], yaw[0]],
            o["stamp_ns"].to_numpy(np.int64), np.c_[o["x"], o["y"], yaw[1]])  # fmt: skip


def _setup(length: float, **reference) -> dict:
    doc = S.pose_setup(**reference)
    doc["legs"]["length"] = length
    doc["groups"] = {"by": "measured", "vx_edges": [-20.0, -1.0, 1.0, 20.0], "vtheta_edges": [-1.0, -0.02, 0.02, 1.0]}
    return doc


@pytest.fixture(scope="module")
def cars(tmp_path_factory):
    d = tmp_path_factory.mktemp("cars")
    recs = {f"car{k}.bag": _car(k) for k in range(3)}
    for name, rec in recs.items():
        rec.write(d / name)
    return d, recs


def test_at_0_5_m_legs_the_limits_are_the_fixed_ones_of_before():
    # the lab robots' results (0.5 m legs) are those of the fixed limits: 5 mm of a leg's end, 10 mm of the body
    assert MAX_CLOCK_ERROR_FRACTION * 0.5 == pytest.approx(0.005)
    assert body_max_sd_m(0.5) == pytest.approx(0.010)
    assert body_max_sd_m(20.0) == pytest.approx(20.0 * BODY_MAX_SD_FRACTION)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_clock_limit_scales_with_the_leg(seed):
    """The clock of a fast car is found within its stated precision; refused against 0.5 m legs (it
    misplaces a leg's end by centimetres), accepted against 20 m legs; and the refusal sets in where
    the misplacement passes 1 % of the leg, whatever the leg."""
    rec = _car(seed)
    tr, R, to, O = _arrays(rec)
    with pytest.raises(JouError, match=r"misplaces a leg's end by up to \d+\.\d mm \(\d\.?\d* % of a 0\.5 m leg\) .*"
                                       r"limits 1 % of legs\.length, 5 mm, and 10 mrad"):  # fmt: skip
        estimate_clock(tr, R, to, O, rate=1.0, leg_length_m=0.5)
    m = estimate_clock(tr, R, to, O, rate=1.0, leg_length_m=20.0)
    assert abs(m.offset_ns - rec.offset_at_anchor_ns) <= 4 * m.offset_precision_s * 1e9
    end_m = m.leg_end_error[0]
    assert 0.005 < end_m < 0.2  # beyond the fixed 5 mm of before, within 1 % of 20 m
    just = end_m / MAX_CLOCK_ERROR_FRACTION  # the leg whose 1 % it is
    estimate_clock(tr, R, to, O, rate=1.0, leg_length_m=1.05 * just)
    with pytest.raises(JouError, match="pins the clock only"):
        estimate_clock(tr, R, to, O, rate=1.0, leg_length_m=0.95 * just)


def test_a_fast_car_on_20_m_legs_gives_legs_within_the_stated_precision(cars):
    d, recs = cars
    setup = setup_from_dict(_setup(20.0, clock_rate=1.0, body_in_base=[0.0, 0.0, 0.0]), source="car.yaml")
    legs = extract_legs([d], setup=setup, jobs=1)
    for name, rec in recs.items():
        mine = legs[legs["bag"] == name]
        driven = float(np.trapezoid(np.abs(rec.drive.velocities(rec.t)[0]), rec.t))
        assert len(mine) >= driven / 20.0 - 2, name  # every 20 m of the drive, less the ends
        (note,) = [n for n in legs.attrs["notes"] if n.startswith(f"{name}:") and "clock offset" in n]
        end_m = float(note.split("a leg's end within ")[1].split(" mm")[0]) * 1e-3
        assert 0.005 < end_m < 0.2, note
        dev = np.array([[leg.e_x, leg.e_y] - rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["e"][:2] for leg in mine.itertuples()])
        # each end: the reference's noise and the clock's misplacement (at the 95th-percentile speed: an upper bound)
        sigma = math.sqrt(2 * JITTER_M**2 + end_m**2)
        assert np.sqrt(np.mean(dev**2, axis=0)).max() <= 1.5 * sigma, (name, dev)
        assert np.abs(dev).max() <= 4.5 * sigma, (name, dev)


def test_the_fast_car_against_0_5_m_legs_is_refused_saying_the_share(cars, tmp_path):
    d, _ = cars
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(_setup(0.5, clock_rate=1.0, body_in_base=[0.0, 0.0, 0.0])))
    code, _, err = run(["extract", "--jobs", "1", "--setup", path, d / "car0.bag", "--out", tmp_path / "LEGS.csv"])
    one_error(code, err, "car0.bag: /mocap/robot/pose: the motion pins the clock only to", "% of a 0.5 m leg",
              "limits 1 % of legs.length, 5 mm, and 10 mrad", "give reference.clock_offset in seconds")
    assert not (tmp_path / "LEGS.csv").exists()


@pytest.fixture(scope="module")
def turning_car(tmp_path_factory):
    """A car turning gently (at most 0.15 rad/s), 2 cm of reference noise: its motion fixes the antenna's
    y to about ±12 mm — more than the 10 mm of before, 0.06 % of a 20 m leg."""
    rec = _car(1, jitter_m=0.02, turn=0.15, body=BODY, epoch_s=0.0)
    return rec.write(tmp_path_factory.mktemp("turning") / "turning.bag"), rec


def _body_note(legs, name: str) -> str:
    (note,) = [n for n in legs.attrs["notes"] if n.startswith(f"{name}:") and "body_in_base auto" in n]
    return note


def test_the_body_limit_scales_with_the_leg(turning_car):
    bag, rec = turning_car
    long = extract_legs([bag], setup=setup_from_dict(_setup(20.0, clock_offset=0.0, clock_rate=1.0), source="car.yaml"))
    note = _body_note(long, bag.name)
    assert "undetermined" not in note, note
    for c, truth in (("x", BODY[0]), ("y", BODY[1])):
        value, sd = (float(v) * 1e-3 for v in note.split(f" {c} ")[1].split(" mm")[0].split(" ± "))
        assert abs(value - truth) <= 4 * sd, note
        if c == "y":
            assert 0.010 < sd < body_max_sd_m(20.0), note  # beyond the fixed 10 mm of before
    # no leg is skipped for the body: the turning legs are kept, and agree with the truth
    assert not [s for s in long.attrs["skipped"] if "undetermined" in s["reason"]]
    turns = np.array([abs(rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["turn"]) for leg in long.itertuples()])
    assert (turns > 0.05).sum() >= 10
    dev = np.array([[leg.e_x, leg.e_y] - rec.leg_truth(leg.t_start_ns, leg.t_end_ns)["e"][:2] for leg in long.itertuples()])
    assert np.sqrt(np.mean(dev**2, axis=0)).max() <= 1.5 * math.sqrt(2) * 0.02
    # judged against 0.5 m legs the same estimate of y is undetermined, and the note says its share
    short = extract_legs([bag], setup=setup_from_dict(_setup(0.5, clock_offset=0.0, clock_rate=1.0), source="car.yaml"))
    note = _body_note(short, bag.name)
    assert "y undetermined by this bag's motion (±" in note and "% of a 0.5 m leg (limit 2 %)" in note, note
