"""jou_lib.pipeline.clock: offsets recovered from synthetic motions with a known clock shift, and the errors."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from jou_lib.pipeline import clock
from jou_lib.pipeline.clock import align_signals, estimate_clock_offset, pose_signals, rate_signals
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
    a = estimate_clock_offset(ref_t, ref, odo_t, odo, weights={"yaw_rate": 1.0, "speed": 0.0})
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
    with pytest.raises(JouError, match="does not agree.*below the threshold 0.7") as ei:
        estimate_clock_offset(ref_t, ref, odo_t, odo, where="ref")
    _one_line(ei.value, "ref")


def test_offset_outside_the_search_range_is_reported_not_guessed():
    ref_t, ref, odo_t, odo, _ = _synthetic(2, 4.0)
    with pytest.raises(JouError, match="edge of the search range"):
        estimate_clock_offset(ref_t, ref, odo_t, odo, max_offset_s=2.0, where="ref")
    # widened, it is found
    a = estimate_clock_offset(ref_t, ref, odo_t, odo, max_offset_s=6.0)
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


def test_module_examples():
    assert doctest.testmod(clock, raise_on_error=False).failed == 0
