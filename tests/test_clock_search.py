"""jou_lib.pipeline.clock as a package: the search's choices (ClockSearch), the names it exports, and a
robot turning on the spot (no raw numpy warning from the search)."""

from __future__ import annotations

import dataclasses
import importlib
import warnings

import numpy as np
import pytest
import yaml

import synth_robot as S
from _cli import run
from jou_lib.core.geometry import yaw_from_quaternion
from jou_lib.errors import JouError
from jou_lib.io.setup import PoseReference
from jou_lib.pipeline import clock
from jou_lib.pipeline.clock import ClockSearch, align_signals, estimate_clock, estimate_clock_offset, pose_signals


def _arrays(rec):
    m, o = rec.mocap, rec.odom
    ym = yaw_from_quaternion(*(m[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
    yo = yaw_from_quaternion(*(o[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
    return m["stamp_ns"].to_numpy(), np.c_[m["x"], m["y"], ym], o["stamp_ns"].to_numpy(), np.c_[o["x"], o["y"], yo]


def test_the_search_defaults_are_the_setups():
    # the setup's reference.clock_search is the search's half-width; both say 5 s today, and they must agree
    default = {f.name: f.default for f in dataclasses.fields(PoseReference)}["clock_search"]
    assert ClockSearch().max_offset_s == default == clock.DEFAULT_MAX_OFFSET_S
    s = ClockSearch()
    assert (s.min_overlap_s, s.max_false_alignment, s.smooth_s) == (
        clock.DEFAULT_MIN_OVERLAP_S, clock.DEFAULT_MAX_FALSE_ALIGNMENT, clock.DEFAULT_SMOOTH_S)  # fmt: skip
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.max_offset_s = 1.0  # type: ignore[misc]


def test_every_name_of_the_package_is_its_modules_object():
    # `from jou_lib.pipeline.clock import X` keeps working for every name it exported as one module
    for name in clock.__all__:
        obj = getattr(clock, name)
        homes = [m for m in ("signals", "search", "align", "model", "lines") if getattr(importlib.import_module(f"jou_lib.pipeline.clock.{m}"), name, None) is obj]
        assert homes, name
    for name in ("MIN_MOTION", "DEFAULT_MIN_OVERLAP_S", "apply_clock", "noise_sd", "ClockAlignment", "rate_signals"):
        assert name in clock.__all__


def test_the_search_is_one_argument():
    # the same search given as ClockSearch: a narrower half-width refuses what a wider one finds
    t = np.arange(0, 60_000_000_000, 20_000_000)
    s = t * 1e-9
    pose = np.c_[np.cos(0.4 * s), np.sin(0.3 * s), 0.5 * np.sin(0.7 * s) + 0.3 * np.sin(1.9 * s)]
    a = estimate_clock_offset(t - 2_500_000_000, pose, t, pose, ClockSearch(max_offset_s=3.0))
    assert round(a.offset_ns / 1e6) == 2500 and a.max_offset_s == 3.0
    with pytest.raises(JouError, match="edge of the search range"):
        estimate_clock_offset(t - 2_500_000_000, pose, t, pose, ClockSearch(max_offset_s=2.0))
    g = pose_signals(t, pose, 0.02)
    with pytest.raises(ValueError, match="precision must be"):
        align_signals(g, g, ClockSearch(precision="bootstrap"))


def test_estimate_clock_refuses_a_search_whose_choices_it_sets_itself():
    t = np.arange(0, 60_000_000_000, 20_000_000)
    s = t * 1e-9
    pose = np.c_[np.cos(0.4 * s), np.sin(0.3 * s), 0.5 * np.sin(0.7 * s) + 0.3 * np.sin(1.9 * s)]
    with pytest.raises(ValueError, match="max_offset_s, precision of the search itself"):
        estimate_clock(t, pose, t, pose, search=ClockSearch(max_offset_s=9.0, precision="hac"))


# --- a robot turning on the spot (issue 32, item 5): numpy's "Polyfit may be poorly conditioned" leaked
# from the scale fit of a part of the run whose yaw rate is steady to rounding (a noise-free record) ---


def _on_the_spot():
    # still, 30 s on the spot at 0.5 rad/s, still; no noise: the parts of the steady turn have a yaw rate
    # that varies by rounding only (and the odometry's position does not move at all)
    return S.record(S.Drive(((0.0, 0.0, 3.0), (0.0, 0.5, 30.0), (0.0, 0.0, 3.0))))


def test_a_robot_turning_on_the_spot_warns_nothing_and_is_aligned():
    rec = _on_the_spot()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        m = estimate_clock(*_arrays(rec))
    assert abs(m.offset_ns - rec.offset_at_anchor_ns) * 1e-9 < 3 * m.offset_precision_s
    assert "\n" not in m.summary()
    # the drift check ran on parts of the run, those of the steady turn among them (where the warning came from)
    assert len(m.parts) >= 2


def test_jou_extract_on_a_turn_on_the_spot_prints_no_warning(tmp_path):
    rec = _on_the_spot()
    bag = rec.write(tmp_path / "spot.bag")
    doc = S.pose_setup(body_in_base=[0.0, 0.0, 0.0], clock_offset="auto", clock_rate=1.0)
    (tmp_path / "spot.yaml").write_text(yaml.safe_dump(doc))
    with warnings.catch_warnings(record=True) as caught:  # what the command line would print on stderr
        warnings.simplefilter("always")
        code, _, err = run(["extract", bag, "--setup", tmp_path / "spot.yaml", "--out", tmp_path / "legs.csv"])
    assert code in (0, 1) and not caught, [str(w.message) for w in caught]
    assert "Warning" not in err and "Traceback" not in err, err
    assert err and all(line.startswith(("jou: ", "jou extract: ")) for line in err.splitlines()), err
