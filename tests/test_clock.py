"""jou_lib.pipeline.clock: offsets recovered from synthetic motions with a known clock shift, and the errors."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from jou_lib.pipeline import clock
from jou_lib.pipeline.clock import ClockSearch, align_signals, estimate_clock_offset, pose_signals, rate_signals
from jou_lib.errors import JouError

NS = 1_000_000_000


def _motion(seed: int, T: float = 60.0, dt: float = 1e-3):
    """A smooth planar motion of a base, fine-grained: t (s), x, y, θ, and the body's x, y, θ.

    Forward speed and yaw rate are sums of sines with random phases; the body sits at
    (0.12, −0.05) m, yawed 0.4 rad, in the base frame.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, T, dt)
    ph = rng.uniform(0, 2 * np.pi, 4)
    v = 0.3 + 0.2 * np.sin(0.5 * t + ph[0]) + 0.1 * np.sin(1.3 * t + ph[1])
    w = 0.6 * np.sin(0.37 * t + ph[2]) + 0.4 * np.sin(1.1 * t + ph[3])
    th = np.cumsum(w) * dt
    x = np.cumsum(v * np.cos(th)) * dt
    y = np.cumsum(v * np.sin(th)) * dt
    bx, by, bth = 0.12, -0.05, 0.4
    body = np.c_[x + np.cos(th) * bx - np.sin(th) * by, y + np.sin(th) * bx + np.cos(th) * by, th + bth]
    return t, np.c_[x, y, th], body


def _sample(t, track, times):
    return np.c_[[np.interp(times, t, track[:, k]) for k in range(3)]].T


def _synthetic(seed: int, tau: float, noise: bool = True):
    """Odometry at ≈ 40.5 Hz (stamp jitter, 2 % distance and 5 % heading scale errors, noise) and a
    body reference at 100 Hz whose stamps are ``tau`` s early: ``t_odo = t_ref + tau``."""
    rng = np.random.default_rng(100 + seed)
    t, base, body = _motion(seed)
    to = np.arange(1.0, 59.0, 1 / 40.5)
    to = to + (rng.normal(0, 0.002, len(to)) if noise else 0.0)
    odo = _sample(t, base, to) * np.array([1.02, 1.02, 1.05])
    tr = np.arange(3.0, 57.0, 0.01)  # the reference's true times, on the odometry's clock
    ref = _sample(t, body, tr)
    if noise:
        odo = odo + rng.normal(0, [1e-3, 1e-3, 2e-3], odo.shape)
        ref = ref + rng.normal(0, [5e-4, 5e-4, 1e-3], ref.shape)
    odo_t = np.rint(to * NS).astype(np.int64)
    ref_t = np.rint((tr - tau) * NS).astype(np.int64)  # stamped on a clock tau behind
    return ref_t, ref, odo_t, odo, tr


@pytest.mark.parametrize("seed, tau", [(0, 0.3137), (1, -1.2468), (2, 2.0071)])
def test_known_shift_recovered_to_a_fraction_of_a_sample(seed, tau):
    # different rates (100 Hz vs 40.5 Hz), stamp jitter, noise, scale errors and a body 13 cm off
    # the rotation centre; the shift is not a whole number of samples of either signal
    ref_t, ref, odo_t, odo, _ = _synthetic(seed, tau)
    a = estimate_clock_offset(ref_t, ref, odo_t, odo)
    sample = 1 / 40.5
    assert abs(a.offset_s - tau) < 0.1 * sample  # 2.5 ms
    assert a.correlation > 0.95
    assert a.overlap_s > 45.0
    assert {s.name for s in a.signals} == {"yaw_rate", "speed"}
    yaw = next(s for s in a.signals if s.name == "yaw_rate")
    assert yaw.scale == pytest.approx(1.05, abs=0.01)  # the odometry turns 5 % too much
    assert abs(a.coarse_offset_ns * 1e-9 - tau) <= 1.5 * a.period_s  # coarse: within about a sample


def test_sign_convention_adding_the_offset_puts_the_reference_on_the_odometry_clock():
    tau = 0.8123
    ref_t, ref, odo_t, odo, tr_true = _synthetic(3, tau)
    a = estimate_clock_offset(ref_t, ref, odo_t, odo)
    assert a.offset_ns > 0  # the reference's stamps were early: the offset is added to them
    shifted = ref_t + a.offset_ns
    # the shifted stamps are the true times of the reference samples on the odometry's clock
    assert np.max(np.abs(shifted * 1e-9 - tr_true)) < 2e-3
    # and after the shift the two motions coincide: no offset is left
    again = estimate_clock_offset(shifted, ref, odo_t, odo)
    assert abs(again.offset_s) < 2e-3


def test_noise_free_motion_is_recovered_to_well_under_a_millisecond():
    tau = 0.0417
    ref_t, ref, odo_t, odo, _ = _synthetic(4, tau, noise=False)
    # yaw rate alone: the body's speed differs from the base's on turns, its yaw rate does not
    a = estimate_clock_offset(ref_t, ref, odo_t, odo, ClockSearch(weights={"yaw_rate": 1.0, "speed": 0.0}))
    assert abs(a.offset_s - tau) < 2e-4


def test_precision_is_not_optimistic_over_repeated_draws():
    # 12 noisy draws of the same motion and shift: the spread of the errors must not exceed the
    # stated 1-sigma precision by more than 3x (the jackknife may be conservative, not optimistic)
    tau = 0.5
    errors, precisions = [], []
    for seed in range(12):
        rng = np.random.default_rng(seed)
        t, base, body = _motion(7)
        to = np.arange(1.0, 59.0, 1 / 40.5) + rng.normal(0, 0.002, 2349)
        tr = np.arange(3.0, 57.0, 0.01)
        odo = _sample(t, base, to) + rng.normal(0, [3e-3, 3e-3, 6e-3], (len(to), 3))
        ref = _sample(t, body, tr) + rng.normal(0, [1e-3, 1e-3, 2e-3], (len(tr), 3))
        a = estimate_clock_offset(np.rint((tr - tau) * NS).astype(np.int64), ref, np.rint(to * NS).astype(np.int64), odo)
        errors.append(a.offset_s - tau)
        precisions.append(a.precision_s)
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert rms < 3.0 * float(np.median(precisions))
    assert rms < 0.1 / 40.5


def test_rates_on_another_clock_with_a_prior():
    # a gyro on a clock that counts from boot (an FPGA clock) against an odometry on Unix time
    tau = 1.234567  # beyond the prior
    epoch = 1_521_299_000 * NS
    t, base, _ = _motion(5)
    to = np.arange(1.0, 59.0, 1 / 40.5)
    odo = _sample(t, base, to)
    tg_true = np.arange(2.0, 58.0, 0.02)
    gyro = np.interp(tg_true, t[1:], np.diff(base[:, 2]) / np.diff(t))
    boot = 263.0  # the gyro clock reads 263 s at the odometry clock's epoch + tau
    g_t = np.rint((tg_true - tau + boot) * NS).astype(np.int64)
    o_t = epoch + np.rint(to * NS).astype(np.int64)
    prior = int(o_t[0] - g_t[0])  # "both logs started together"
    h = 1 / 40.5
    a = align_signals(rate_signals(g_t, {"yaw_rate": gyro}, h), pose_signals(o_t, odo, h), initial_offset_ns=prior)
    true_offset = epoch + round((tau - boot) * NS)
    assert abs(a.offset_ns - true_offset) < 1_000_000  # 1 ms
    assert a.initial_offset_ns == prior
    assert "after a prior" in a.summary()


def test_summary_is_one_line_with_the_numbers():
    ref_t, ref, odo_t, odo, _ = _synthetic(0, 0.3137)
    a = estimate_clock_offset(ref_t, ref, odo_t, odo, where="vicon")
    s = a.summary()
    assert "\n" not in s and s.startswith("vicon: clock offset +0.31")
    assert "correlation" in s and "yaw_rate" in s


def _one_line(err: JouError, where: str) -> None:
    assert err.where == where
    assert "\n" not in str(err)


def test_no_motion_is_an_error():
    t = np.arange(0, 30 * NS, 20_000_000)
    still = np.zeros((len(t), 3)) + np.random.default_rng(0).normal(0, 1e-4, (len(t), 3))
    with pytest.raises(JouError, match="no motion") as ei:
        estimate_clock_offset(t, still, t, still, where="mocap.csv")
    _one_line(ei.value, "mocap.csv")


def test_too_little_overlap_is_an_error():
    ref_t, ref, odo_t, odo, _ = _synthetic(0, 0.3)
    keep = slice(0, 800)  # 8 s of reference
    with pytest.raises(JouError, match="overlap at most .* at least 10 s") as ei:
        estimate_clock_offset(ref_t[keep], ref[keep], odo_t, odo, where="ref")
    _one_line(ei.value, "ref")


def test_unrelated_motions_do_not_agree():
    ref_t, ref, odo_t, _, _ = _synthetic(0, 0.0)
    # another motion: speed and yaw rate smoothed white noise (no shift of the first makes it)
    rng = np.random.default_rng(11)
    n = len(odo_t)
    k = np.ones(40) / 40
    v = 0.3 + np.convolve(rng.normal(0, 0.5, n), k, mode="same")
    w = np.convolve(rng.normal(0, 2.0, n), k, mode="same")
    dt = 1 / 40.5
    th = np.cumsum(w) * dt
    odo = np.c_[np.cumsum(v * np.cos(th)) * dt, np.cumsum(v * np.sin(th)) * dt, th]
    # refused by the peak's significance: no shift of one makes the other, so the best peak is chance
    with pytest.raises(JouError, match="does not agree.*may be chance.*at most 0.001 is accepted") as ei:
        estimate_clock_offset(ref_t, ref, odo_t, odo, where="ref")
    _one_line(ei.value, "ref")


def test_offset_outside_the_search_range_is_reported_not_guessed():
    ref_t, ref, odo_t, odo, _ = _synthetic(2, 4.0)
    with pytest.raises(JouError, match="edge of the search range"):
        estimate_clock_offset(ref_t, ref, odo_t, odo, ClockSearch(max_offset_s=2.0), where="ref")
    # widened, it is found
    a = estimate_clock_offset(ref_t, ref, odo_t, odo, ClockSearch(max_offset_s=6.0))
    assert abs(a.offset_s - 4.0) < 3e-3


def test_malformed_input_is_an_error():
    t = np.arange(0, 10 * NS, 20_000_000)
    pose = np.zeros((len(t), 3))
    with pytest.raises(JouError, match="integer nanoseconds"):
        estimate_clock_offset(t * 1.0, pose, t, pose)
    with pytest.raises(JouError, match="strictly increasing"):
        estimate_clock_offset(t[::-1].copy(), pose, t, pose)
    bad = pose.copy()
    bad[3, 2] = np.nan
    with pytest.raises(JouError, match="non-finite"):
        estimate_clock_offset(t, bad, t, pose)
    with pytest.raises(JouError, match=r"shape \(n, 3\)"):
        estimate_clock_offset(t, pose[:, :2], t, pose)


def test_a_gap_in_the_reference_is_not_bridged():
    # a 3 s tracking gap: the grid samples inside it are invalid, the estimate still holds
    tau = 0.2
    ref_t, ref, odo_t, odo, _ = _synthetic(0, tau)
    keep = np.ones(len(ref_t), dtype=bool)
    keep[2000:2300] = False
    a = estimate_clock_offset(ref_t[keep], ref[keep], odo_t, odo)
    assert abs(a.offset_s - tau) < 2.5e-3
    g = pose_signals(ref_t[keep], ref[keep], 0.02)
    assert not g.valid.all() and g.valid.sum() > 0.9 * g.n


@pytest.mark.parametrize("module", ["signals", "search", "align", "model"])
def test_module_examples(module):
    # the examples live in the package's modules: a package's testmod sees its __init__ only
    res = doctest.testmod(getattr(clock, module), raise_on_error=False)
    assert res.failed == 0 and res.attempted > 0


# --- estimate_clock: the motion of calibration runs, far clocks, clock rates (issue 18, items 1-3) ---
# Oracle: tests/synth_robot.py drives a plan whose truth is known (the reference's clock model: its
# offset at the first stamp and its rate), with 0.5 mm / 2 mrad of mocap jitter at 100 Hz and a
# wheel odometry with 1 % distance and 2 % heading errors at 50 Hz.

from synth_robot import T0 as SYN_T0, Drive, calibration_run, record, straight_run  # noqa: E402

from jou_lib.core.geometry import yaw_from_quaternion  # noqa: E402
from jou_lib.pipeline.clock import MIN_MOTION, estimate_clock  # noqa: E402


def _arrays(rec):
    m, o = rec.mocap, rec.odom
    ym = yaw_from_quaternion(*(m[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
    yo = yaw_from_quaternion(*(o[c].to_numpy() for c in ("qx", "qy", "qz", "qw")))
    return m["stamp_ns"].to_numpy(), np.c_[m["x"], m["y"], ym], o["stamp_ns"].to_numpy(), np.c_[o["x"], o["y"], yo]


def _slow_circles(**kw):
    # 0.03 m/s, circles of 0.5 m both ways: yaw rate 0.06 rad/s — the spreads of both signals fall
    # below the absolute MIN_MOTION thresholds
    v, w = 0.03, 0.06
    drive = Drive(((0.0, 0.0, 3.0), (v, 0.0, 8.0), (0.0, 0.0, 1.5), (v, w, 15.0), (0.0, 0.0, 1.5), (v, -w, 15.0), (0.0, 0.0, 3.0)))
    return record(drive, jitter_m=5e-4, jitter_rad=2e-3, mocap_span=(1.0, 46.0), **kw)


def test_a_slow_calibration_run_aligns_on_its_own_motion():
    rec = _slow_circles(ref_epoch_ns=SYN_T0 - 2_300_000_000)
    args = _arrays(rec)
    with pytest.raises(JouError, match="no motion to align the clocks on"):  # the absolute thresholds refuse it
        estimate_clock_offset(*args)
    g = pose_signals(args[2], args[3], 0.02)
    assert np.std(g.values["yaw_rate"]) < MIN_MOTION["yaw_rate"]
    m = estimate_clock(*args)
    err = (m.offset_ns - rec.offset_at_anchor_ns) * 1e-9
    # at 3 cm/s a sample of 20 ms is 0.6 mm of motion: the clock error it leaves at a leg's end is small
    assert abs(err) < 3 * m.offset_precision_s and m.leg_end_error[0] < 2e-3
    assert "rate 1 (the clocks tick alike)" in m.summary() and "a leg's end within" in m.summary()


def test_a_robot_standing_still_is_refused_saying_to_give_seconds():
    rec = record(Drive(((0.0, 0.0, 40.0),)), jitter_m=5e-4, jitter_rad=2e-3)
    with pytest.raises(JouError, match="no motion to align the clocks on.*give the clock offset in seconds") as ei:
        estimate_clock(*_arrays(rec), where="run.bag: /mocap")
    _one_line(ei.value, "run.bag: /mocap")


def test_a_clock_far_away_widened_search_and_no_shared_epoch():
    # 7.7 s apart on a shared epoch: outside the default ±5 s, found with a wider search
    rec = record(calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3, ref_epoch_ns=SYN_T0 + 7_700_000_000)
    with pytest.raises(JouError, match=r"edge of the search range.*\(reference.clock_search\)"):
        estimate_clock(*_arrays(rec))
    m = estimate_clock(*_arrays(rec), search_s=10.0)
    assert m.prior_from == "shared epoch"
    assert abs(m.offset_ns - rec.offset_at_anchor_ns) * 1e-9 < 3 * m.offset_precision_s
    # mocap stamps from 0, robot stamps at Unix time: the coarse offset from the motions' onsets
    rec = record(calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3, ref_epoch_ns=0, mocap_span=(0.0, 60.0))
    m = estimate_clock(*_arrays(rec))
    assert m.prior_from == "motion onset" and abs(m.prior_ns - rec.offset_at_anchor_ns) < 0.5e9
    assert abs(m.offset_ns - rec.offset_at_anchor_ns) * 1e-9 < 3 * m.offset_precision_s
    assert "from the motion onset" in m.summary()


@pytest.fixture(scope="module")
def drifting():
    # an offset of several seconds and a 2 % rate: the reference's clock counts 1.02 s per odometry second
    return record(calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3, rate=1.02,
                  ref_epoch_ns=SYN_T0 - 3_500_000_000, mocap_span=(1.0, 70.0), seed=5)  # fmt: skip


def test_a_clock_rate_is_fitted_within_its_precision(drifting):
    m = estimate_clock(*_arrays(drifting), rate=None)
    assert m.rate_fitted and len(m.parts) >= 3
    assert abs(m.rate - drifting.rate) < 3 * m.rate_precision and m.rate_precision < 2e-4  # within ±200 ppm
    assert abs(m.offset_ns - drifting.offset_at_anchor_ns) * 1e-9 < 3 * m.offset_precision_s
    assert m.offset_precision_s < 0.5 * m.alignment.period_s
    assert "ppm, fitted on" in m.summary()
    # the model maps every reference stamp: its worst error over the run is a fraction of a sample
    t = drifting.mocap["stamp_ns"].to_numpy()
    assert np.max(np.abs(m.to_odometry(t) - drifting.to_odometry_clock(t))) < 0.5 * 20e6


def test_a_drift_beyond_a_given_rate_is_refused_naming_the_rate(drifting):
    with pytest.raises(JouError, match=r"the clocks drift: .* ppm: the reference's clock rate is 1\.0\d+, not 1; "
                                       r"set reference.clock_rate: auto") as ei:  # fmt: skip
        estimate_clock(*_arrays(drifting), where="ref")
    _one_line(ei.value, "ref")
    rate = float(str(ei.value).split("clock rate is ")[1].split(",")[0])
    assert abs(rate - 1.02) < 1e-3
    m = estimate_clock(*_arrays(drifting), rate=1.02)  # the rate given: the parts agree
    assert abs(m.drift_ppm) < DRIFT_TOL_PPM and abs(m.offset_ns - drifting.offset_at_anchor_ns) * 1e-9 < 3 * m.offset_precision_s


DRIFT_TOL_PPM = 4 * 200.0


def test_the_rate_precision_is_not_optimistic_over_draws():
    z = []
    for seed in range(4):
        rec = record(calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3, rate=1.024,
                     ref_epoch_ns=SYN_T0 - 3_500_000_000, mocap_span=(1.0, 70.0), seed=20 + seed)  # fmt: skip
        m = estimate_clock(*_arrays(rec), rate=None)
        z.append((m.rate - rec.rate) / m.rate_precision)
        z.append((m.offset_ns - rec.offset_at_anchor_ns) * 1e-9 / m.offset_precision_s)
    assert float(np.sqrt(np.mean(np.square(z)))) < 2.0  # standardised errors: about 1 if honest


def test_no_half_sample_bias_on_a_noisy_reference():
    # a true offset of whole samples: Pearson's r on the spline of a noisy reference peaks half a sample
    # away (the interpolated noise has less variance there); the compensated correlation does not
    errs = []
    for seed in range(3):
        rec = record(calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3, ref_epoch_ns=SYN_T0 - 3_500_000_000,
                     mocap_span=(1.0, 70.0), seed=seed)  # fmt: skip
        m = estimate_clock(*_arrays(rec), search=ClockSearch(weights={"yaw_rate": 1.0, "speed2": 0.0}))
        errs.append((m.offset_ns - rec.offset_at_anchor_ns) * 1e-9)
    assert max(abs(e) for e in errs) < 0.25 * 0.02


def test_a_rate_needs_two_parts_with_motion():
    # one start and nothing after it that the two share: no rate can be fitted
    rec = record(straight_run(0.1, 3.0, still_s=3.0, back=False), jitter_m=5e-4, jitter_rad=2e-3,
                 mocap_span=(0.0, 20.0), odom_span=(0.0, 20.0))  # fmt: skip
    with pytest.raises(JouError, match="clock_rate auto: fewer than two parts .* give reference.clock_rate"):
        estimate_clock(*_arrays(rec), rate=None)
