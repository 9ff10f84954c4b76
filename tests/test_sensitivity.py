"""jou_lib.studies.sensitivity with known answers: a perfect odometry on a base whose yaw rate grows
linearly (θ = a t²/2) shows, with the reference's clock offset shifted by δ, the heading error
a·δ·(t₁ − t₀) on every leg exactly (and none at δ = 0); legs of a perfect odometry seen through
per-trial turned frames have the straight-leg mean e_y = δ·d per trial, and none in their own frames."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.core.geometry import se2, se2_inv
from jou_lib.pipeline.pose_tracks import CheckpointTrack, body_frame_change
from jou_lib.studies.sensitivity import clock_offset_sensitivity, frame_decomposition

from test_pose_tracks import _setup, _write

A_YAW = 0.01  # rad/s²: ω = a t


def _spiral(t):
    """v = 0.25 m/s, θ = a t²/2 (integrated finely)."""
    fine = np.arange(0.0, t.max() + 0.02, 0.0005)
    th = A_YAW * fine**2 / 2
    x = np.concatenate([[0.0], np.cumsum(0.25 * np.cos(th[:-1]) * 0.0005)])
    y = np.concatenate([[0.0], np.cumsum(0.25 * np.sin(th[:-1]) * 0.0005)])
    return np.column_stack([np.interp(t, fine, x), np.interp(t, fine, y), A_YAW * t**2 / 2])


def test_a_shifted_clock_gives_the_heading_error_of_the_yaw_rate_change(tmp_path):
    bag = _write(tmp_path / "spiral.bag", 20.0, _spiral, _spiral, _spiral, ref_lag_s=0.2)
    setup = _setup(clock_offset="auto", length=1.0)
    out = clock_offset_sensitivity([("spiral", bag, setup)], {"spiral": 0.2}, [-0.03, 0.01])
    assert list(out["shift_s"].unique()) == [-0.03, 0.0, 0.01] and set(out["trajectory"]) == {"spiral", "all"}
    from jou_lib.pipeline.extract import extract_legs
    from dataclasses import replace

    for shift in (-0.03, 0.0, 0.01):
        legs = extract_legs(bag, setup=replace(setup, reference=replace(setup.reference, clock_offset=0.2 + shift)))
        dur = (legs["t_end_ns"] - legs["t_start_ns"]).to_numpy() * 1e-9
        np.testing.assert_allclose(legs["e_theta"], A_YAW * shift * dur, atol=2e-6)  # θ(t+δ) − θ(t), differenced
        row = out[(out.shift_s == shift) & (out.trajectory == "all")].iloc[0]
        assert row["n"] == len(legs) >= 3
        assert row["rms_e_theta"] == pytest.approx(np.sqrt(np.mean((A_YAW * shift * dur) ** 2)), abs=2e-6)
        assert row["raw_rms_e_theta"] == pytest.approx(row["rms_e_theta"], abs=1e-9)  # the raw is the same perfect odometry
    with pytest.raises(ValueError, match="no clock offset"):
        clock_offset_sensitivity([("spiral", bag, setup)], {}, [0.01])


def _perfect_straight(trial, delta, d=0.5, n=4, vx=0.3):
    """n straight legs of d metres of a perfect odometry, the reference seen through a base frame
    turned by δ (T_L = R(−δ) A R(δ))."""
    out = []
    s = np.linspace(0.0, d, 11)
    T_odo = se2(np.sign(vx) * s, np.zeros_like(s), np.zeros_like(s))
    R = se2(0.0, 0.0, delta)
    for k in range(n):
        T_ref = se2_inv(R) @ T_odo[[-1]] @ R
        out.append(CheckpointTrack(trial, "LEFT", vx, 0.0, True, T_odo, np.array([10]), T_ref, np.array([d]), f"{trial}.bag", k))
    return out


def test_frame_decomposition_removes_each_trials_frame():
    deltas = {"a": 0.02, "b": -0.01, "c": 0.005}
    tracks = [t for k, dl in deltas.items() for t in _perfect_straight(k, dl)]
    tracks += _perfect_straight("a", 0.02, vx=-0.3)  # backward legs of trial a: e_y = −δ·d
    legs = pd.DataFrame({"trajectory": [t.trajectory for t in tracks], "direction": [t.direction for t in tracks],
                         "vx": [t.vx for t in tracks], "vtheta": 0.0})  # fmt: skip
    # the trial's own body yaw is δ larger than the stated one: D = se2(stated)·se2(own)⁻¹ undoes the turn
    frames = {k: body_frame_change((0.0, 0.0, 0.0), (0.0, 0.0, dl)) for k, dl in deltas.items()}
    groups, per_trial = frame_decomposition(legs, tracks, frames)
    pt = per_trial.set_index(["direction", "trajectory"])
    for k, dl in deltas.items():
        assert pt.loc[("forward", k), "mean_e_y"] == pytest.approx(np.sin(dl) * 0.5, rel=1e-9)
        assert pt.loc[("forward", k), "own_mean_e_y"] == pytest.approx(0.0, abs=1e-15)
    assert pt.loc[("backward", "a"), "mean_e_y"] == pytest.approx(-np.sin(0.02) * 0.5, rel=1e-9)
    g = groups.set_index("direction")
    assert g.loc["forward", "n"] == 12 and g.loc["forward", "trials"] == 3 and g.loc["backward", "trials"] == 1
    assert g.loc["forward", "mean_e_y"] == pytest.approx(np.mean([np.sin(dl) * 0.5 for dl in deltas.values()]), rel=1e-9)
    assert g.loc["forward", "sd_e_y"] > 0.005 and g.loc["forward", "own_sd_e_y"] == pytest.approx(0.0, abs=1e-15)
    assert np.isnan(g.loc["backward", "own_se_e_y"])  # one trial: no between-trial error
    with pytest.raises(ValueError):
        frame_decomposition(legs.iloc[:3], tracks, frames)
