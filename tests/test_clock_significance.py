"""Clock alignment judged by its statistics (issue 27, item 4): a peak is accepted by its significance
against chance and by its precision, not by a fixed correlation.

Oracles: Bartlett's closed form for the correlation of two independent AR(1) series (and its Monte
Carlo spread); tests/synth_robot.py's known clock (the reference read 0.1 s late); two different
drives, which no offset makes one motion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from _cli import run
from synth_robot import T0, Drive, calibration_run, pose_setup, record, straight_run
from jou_lib.core.geometry import quaternion_from_yaw, yaw_from_quaternion
from jou_lib.errors import JouError
from jou_lib.pipeline.clock import ClockSearch, align_signals, estimate_clock, estimate_clock_offset, rate_signals
from jou_lib.pipeline.clock.correlation import _effective_n

LATENCY_S = 0.1  # the GNSS fix is stamped by the robot's ROS clock when it is read, 0.1 s late


def _arrays(rec):
    m, o = rec.mocap, rec.odom
    ym = yaw_from_quaternion(*(m[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
    yo = yaw_from_quaternion(*(o[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
    return m["stamp_ns"].to_numpy(), np.c_[m["x"], m["y"], ym], o["stamp_ns"].to_numpy(), np.c_[o["x"], o["y"], yo]


def _field_drive(v: float = 0.4) -> Drive:
    # an outdoor skid-steer's run at 0.4 m/s: straights, turns both ways, three stops
    return Drive(((0, 0, 3.0), (v, 0, 8.0), (v, 0.3, 6.0), (v, 0, 6.0), (0, 0, 2.0), (v, -0.3, 6.0), (v, 0, 8.0),
                  (0, 0, 2.0), (v, 0.2, 5.0), (v, 0, 5.0), (0, 0, 3.0)), ramp_s=1.0)  # fmt: skip


def _gnss(seed: int, drive: Drive | None = None):
    """A 10 Hz RTK-GNSS reference against a wheel odometry (2 % distance, 5 % heading errors), both on
    the robot's clock, the reference LATENCY_S late. Its position has 3 mm of white noise from fix to
    fix; its heading is a course over ground, 0.2 rad of noise that varies over about a second (a
    receiver's filtered velocity): third differences see little of it, so the yaw rate passes the
    motion test and then correlates poorly (0.3–0.5) with the odometry's, while the speed profile
    correlates at 0.99. (White noise of a few cm at 10 Hz would fail the motion test of both signals
    instead: nothing would reach the acceptance this tests.)"""
    rec = record(_field_drive() if drive is None else drive, jitter_m=0.003, mocap_hz=10,
                 ref_epoch_ns=T0 + int(LATENCY_S * 1e9), seed=seed, scale=0.02, gain=0.05)  # fmt: skip
    tr, R, to, O = _arrays(rec)
    rng = np.random.default_rng(1000 + seed)
    k = 10  # samples: one second at 10 Hz
    e = np.convolve(rng.normal(0.0, 1.0, len(tr) + 2 * k), np.bartlett(2 * k + 1), mode="valid")[: len(tr)]
    R = R.copy()
    R[:, 2] += 0.2 * e / e.std()
    return rec, (tr, R, to, O)


# --- Bartlett's effective sample size against its closed form and a Monte Carlo ---


def _ar1(rng, phi: float, n: int) -> np.ndarray:
    x = np.empty(n)
    x[0] = rng.normal() / math.sqrt(1 - phi**2)
    eps = rng.normal(size=n)
    for i in range(1, n):
        x[i] = phi * x[i - 1] + eps[i]
    return x


def test_the_effective_sample_size_is_bartletts():
    # two independent AR(1) series: Var r = (1/n)(1 + φ₁φ₂)/(1 − φ₁φ₂) (Bartlett 1935)
    rng = np.random.default_rng(7)
    n, p1, p2 = 2000, 0.9, 0.8
    closed = n * (1 - p1 * p2) / (1 + p1 * p2)
    draws = [(_ar1(rng, p1, n), _ar1(rng, p2, n)) for _ in range(200)]
    n_eff = np.array([_effective_n(a, b) for a, b in draws])
    assert abs(np.median(n_eff) / closed - 1) < 0.15
    r = np.array([np.corrcoef(a, b)[0, 1] for a, b in draws])
    # the spread of r over the draws is what n_eff says (200 draws: the sd of a variance ratio ≈ 0.1)
    assert abs(np.var(r) * closed - 1) < 0.3
    white = _effective_n(rng.normal(size=n), rng.normal(size=n))
    assert 0.8 * n < white <= n


# --- the reported case: a noisy-heading 10 Hz reference aligns on its speed profile ---


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_10hz_gnss_with_a_noisy_course_is_aligned_within_its_precision(seed):
    rec, args = _gnss(seed)
    m = estimate_clock(*args)
    a = m.alignment
    # the fixed threshold refused these: the weighted mean correlation is below 0.7 (yaw rate 2 : speed 1)
    assert a.correlation < 0.7
    per = {s.name: s.correlation for s in a.signals}
    assert per["yaw_rate"] < 0.6 and per["speed2"] > 0.95
    # accepted by its statistics: the speed profile's peak cannot be chance
    assert a.false_alignment_p <= 1e-3 and a.peak_z > 5
    err = (m.offset_ns - rec.offset_at_anchor_ns) * 1e-9
    assert abs(rec.offset_at_anchor_ns * 1e-9 + LATENCY_S) < 1e-6  # the truth: the latency, negative
    assert abs(err) < 3 * m.offset_precision_s, (err, m.offset_precision_s)
    assert m.offset_precision_s < 0.1 * a.period_s  # a tenth of a 100 ms sample


# --- no false alignment: two different drives are refused ---


@pytest.mark.parametrize("ref_drive, odo_drive", [
    (_field_drive(), calibration_run(0.4, 1.0)),
    (calibration_run(0.1, 0.4), straight_run(0.1, 2.0)),
])  # fmt: skip
def test_two_different_drives_are_not_aligned(ref_drive, odo_drive):
    # two guards, each enough: the peak's significance, and the precision a false peak has
    ref = record(ref_drive, jitter_m=5e-4, jitter_rad=2e-3)
    odo = record(odo_drive, jitter_m=5e-4, jitter_rad=2e-3, seed=3)
    tr, R, _, _ = _arrays(ref)
    _, _, to, O = _arrays(odo)
    with pytest.raises(JouError, match="may be chance: z = .* at most 0.001 is accepted") as ei:
        estimate_clock(tr, R, to, O, where="run.bag: /gnss")
    assert ei.value.where == "run.bag: /gnss" and "\n" not in str(ei.value)
    # without the significance test the false peak is still refused (the drives stop at similar times,
    # the first pair's speed profiles correlate at 0.59, just short of significance: 0.61 was needed)
    with pytest.raises(JouError, match="pins the clock only|no finite precision|the clocks drift"):
        estimate_clock(tr, R, to, O, search=ClockSearch(max_false_alignment=1.0))


def test_a_refusal_as_chance_says_what_would_be_needed():
    ref = record(calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3)
    odo = record(straight_run(0.1, 2.0), jitter_m=5e-4, jitter_rad=2e-3, seed=3)
    tr, R, _, _ = _arrays(ref)
    _, _, to, O = _arrays(odo)
    with pytest.raises(JouError, match=r"does not agree with the odometry's: the best peak, correlation 0\.\d+ \(speed2 "
                                       r"0\.\d+ over \d+ effective samples\) at offset [-+]\d\.\d+ s, may be chance: "
                                       r"z = \d\.\d for speed2, a false alignment as good has a probability up to "
                                       r"0\.\d+ over the \d+ lags and 1 signal\(s\) searched \(Davies' bound\), "
                                       r"at most 0\.001 is accepted \(z \d\.\d\): speed2 would need a correlation of "
                                       r"0\.\d+ over its \d+ effective samples, or a longer run with more motion; "
                                       r"precision reached (±[\d.]+ ms|none); give the clock offset in seconds$"):  # fmt: skip
        estimate_clock(tr, R, to, O)


def test_the_noisy_gnss_against_another_drive_is_refused():
    # the noisy reference of the accepted case, against odometry of a different run: refused
    _, (tr, R, _, _) = _gnss(0)
    _, (_, _, to, O) = _gnss(1, drive=calibration_run(0.4, 1.0))
    with pytest.raises(JouError, match="may be chance|drift|no finite precision|pins the clock only"):
        estimate_clock(tr, R, to, O)


def _course(x: np.ndarray, y: np.ndarray, hz: float = 10.0, v_min: float = 0.1) -> np.ndarray:
    """Course over ground from successive fixes (central differences), held where the speed is below v_min."""
    dx, dy = np.gradient(x) * hz, np.gradient(y) * hz
    cog = np.arctan2(dy, dx)
    moving = np.hypot(dx, dy) >= v_min
    idx = np.maximum.accumulate(np.where(moving, np.arange(len(cog)), 0))
    return cog[idx]


@pytest.mark.parametrize("seed", [1, 3])
def test_a_precision_refusal_says_what_was_reached_and_what_is_needed(seed):
    # 5 mm of fix noise at 10 Hz and the course computed from the fixes (0.1 rad of heading noise
    # fix to fix): the speed profile's peak is significant, but pins the clock only to ≈ ±13 ms, which
    # at 0.4 m/s misplaces a leg's end by more than the 5 mm allowed
    rec = record(_field_drive(), jitter_m=0.005, mocap_hz=10, ref_epoch_ns=T0 + int(LATENCY_S * 1e9), seed=seed,
                 scale=0.02, gain=0.05)  # fmt: skip
    tr, R, to, O = _arrays(rec)
    R = R.copy()
    R[:, 2] = _course(R[:, 0], R[:, 1])
    with pytest.raises(JouError, match=r"pins the clock only to ±\d+ ms .* by up to \d+\.\d mm .* which need "
                                       r"±\d+\.\d ms\): give reference.clock_offset in seconds") as ei:  # fmt: skip
        estimate_clock(tr, R, to, O, where="run.bag: /gnss")
    assert "\n" not in str(ei.value)
    reached = float(str(ei.value).split("only to ±")[1].split(" ms")[0])
    needed = float(str(ei.value).split("which need ±")[1].split(" ms")[0])
    assert needed < reached  # what is needed is what was not reached


def test_the_chance_of_a_false_alignment_is_what_it_says():
    # the null itself: 200 pairs of independent smooth random rates (≈ 1 s correlation, 40 s at 20 Hz,
    # searched over ±5 s). The stated probability of a false alignment as good, p, must be about right:
    # at most twice its level (the bound is approximate: Bartlett's n_eff from sample autocorrelations,
    # Davies' bound for the search) and not so conservative that it says nothing
    h, n = 0.05, 800
    t = np.arange(n) * int(h * 1e9)
    kernel = np.bartlett(41)
    p = []
    for seed in range(200):
        rng = np.random.default_rng(5000 + seed)
        a, b = (np.convolve(rng.normal(size=n + 40), kernel, mode="valid")[:n] for _ in range(2))
        ref, odo = rate_signals(t, {"yaw_rate": a}, h), rate_signals(t, {"yaw_rate": b}, h)
        try:  # the significance test off, to read p; refused for another reason: not significant
            p.append(align_signals(ref, odo, ClockSearch(max_false_alignment=1.0)).false_alignment_p)
        except JouError as err:
            assert "may be chance" not in str(err)
            p.append(1.0)
    p = np.array(p)
    for level in (0.01, 0.05, 0.1):
        assert np.sum(p <= level) <= 2 * level * len(p) + 2, (level, np.sum(p <= level))
    assert np.sum(p <= 1e-3) <= 1  # the default: one false alignment in a thousand searches
    assert np.sum(p <= 0.2) >= 0.5 * 0.2 * len(p)


def test_a_signal_that_moves_but_does_not_correlate_contradicts_the_alignment():
    # the heading of the robot's own run, positions that wander at random (another source): the yaw
    # rate's peak is real, the speed moves in both recordings but does not correlate there; the fixed
    # threshold refused this only because the yaw rate's weight of 2 left the mean just below 0.7 —
    # now it is refused for its reason
    own = record(_field_drive(), jitter_m=5e-4, jitter_rad=2e-3, ref_epoch_ns=T0 + int(LATENCY_S * 1e9))
    tr, R, to, O = _arrays(own)
    rng = np.random.default_rng(4)
    R = R.copy()
    R[:, :2] = np.cumsum(rng.normal(0.0, 0.004, (len(R), 2)), axis=0)
    for align in (estimate_clock, estimate_clock_offset):
        with pytest.raises(JouError, match=r"at offset [-+]\d\.\d+ s, where yaw_rate agrees .* speed2? moves in both "
                                           r"but does not correlate .* do not show one rigid motion") as ei:  # fmt: skip
            align(tr, R, to, O, where="run.bag: /gnss")
        assert "\n" not in str(ei.value) and ei.value.where == "run.bag: /gnss"


def test_jou_extract_aligns_the_noisy_gnss_bag(tmp_path):
    # the reported command: one bag of the GNSS run, clock_offset auto; it exited 1 with "below the
    # threshold 0.7", it now extracts legs and reports the offset it found
    rec, (_, R, _, _) = _gnss(0)
    mocap = rec.mocap.copy()
    mocap[["qx", "qy", "qz", "qw"]] = quaternion_from_yaw(R[:, 2])  # the noisy course as the pose's heading
    bag = rec.write(tmp_path / "field.bag", mocap=mocap)
    setup = pose_setup(body_in_base=[0.0, 0.0, 0.0], clock_offset="auto", clock_rate=1.0)
    (tmp_path / "gnss.yaml").write_text(yaml.safe_dump(setup))
    code, _, err = run(["extract", bag, "--setup", tmp_path / "gnss.yaml", "--out", tmp_path / "legs.csv"])
    assert code == 0, err
    assert "Traceback" not in err and "Warning" not in err, err
    line = next(x for x in err.splitlines() if ": clock offset " in x)
    found = float(line.split(": clock offset ")[1].split(" s")[0])
    sd = float(line.split("(±")[1].split(" ms")[0]) * 1e-3
    assert abs(found + LATENCY_S) < 3 * sd, line

