"""Tests of jou_lib.plotting.uncertainty on small synthetic legs: every plot runs, returns its Axes or
Figure, draws what it says (ellipse radii, shading, outlier marks, units), and never calls show()."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from jou_lib import plotting  # noqa: E402
from jou_lib.pipeline.legs import LegTrack  # noqa: E402
from jou_lib.io.formats import LEG_COLUMNS
from jou_lib.pipeline.groups import group_statistics, outlier_mask
from jou_lib.studies.normality import ellipse_radius, mahalanobis_sq  # noqa: E402
from jou_lib.plotting.uncertainty import _ellipse_xy, _imu_runs  # noqa: E402

NS = 1_000_000_000


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _synthetic(n_loops=30, seed=0):
    """Legs of one trajectory (IMU ok for the first 2/3 of the loops) with one gross outlier, and
    their tracks: straight-ish 3 m legs, the filtered θ equal to the raw one when the IMU is off."""
    rng = np.random.default_rng(seed)
    rows, tracks = [], []
    t = 0
    for loop in range(1, n_loops + 1):
        ok = loop <= 2 * n_loops // 3
        for k, (direction, vx) in enumerate((("forward", 0.5), ("backward", -0.5))):
            leg = 2 * loop - 1 + k
            e = rng.normal([0.05 * np.sign(vx), -0.01 if ok else -0.07, 0.0], [0.003, 0.005, 0.004])
            if loop == 5 and direction == "forward":
                e[1] += 0.08  # an outlier far off in e_y
            raw_e = e + [0.0, 0.02, 0.01]
            ref = np.array([3.0 * np.sign(vx), 0.0, 0.0])
            s = np.linspace(0, 1, 50)
            raw = np.column_stack([s * (ref[0] + raw_e[0]), s**2 * raw_e[1], s * raw_e[2]])
            filt = raw.copy() if not ok else np.column_stack([s * (ref[0] + e[0]), s**2 * e[1], s * e[2]])
            times = t + np.round(s * 8 * NS).astype(np.int64)
            rows.append({
                "trajectory": "traj", "side": "LEFT", "baglist": "traj.baglist", "bag": "a.bag" if ok else "b.bag",
                "leg": leg, "loop": loop, "direction": direction, "t_start_ns": t, "t_end_ns": t + 8 * NS,
                "vx": vx, "vtheta": 0.1 * np.sign(vx), "imu_ok": ok, "distance": 3.0, "d0": 3.0,
                "filt_x": filt[-1, 0], "filt_y": filt[-1, 1], "filt_theta": filt[-1, 2],
                "raw_x": raw[-1, 0], "raw_y": raw[-1, 1], "raw_theta": raw[-1, 2],
                "vive_x": np.nan, "vive_y": np.nan, "vive_theta": np.nan,
                "ref_x": ref[0], "ref_y": ref[1], "ref_theta": ref[2],
                "e_x": e[0], "e_y": e[1], "e_theta": e[2],
                "raw_e_x": raw_e[0], "raw_e_y": raw_e[1], "raw_e_theta": raw_e[2],
            })  # fmt: skip
            tracks.append(LegTrack(rows[-1]["bag"], leg, t, times, raw, times.copy(), filt))
            t += 8 * NS
    legs = pd.DataFrame(rows, columns=list(LEG_COLUMNS))
    groups, removals = group_statistics(legs, outlier_alpha=0.01)
    return legs, tracks, groups, removals


@pytest.fixture(scope="module")
def data():
    return _synthetic()


def test_outlier_is_removed_and_masked(data):
    legs, _, groups, removals = data
    mask = outlier_mask(legs, removals)
    assert mask.sum() == 1 and legs.loc[mask, "loop"].item() == 5
    assert len(groups) == 4


def test_imu_runs():
    runs = _imu_runs(np.array([3, 1, 2, 4, 5]), np.array([True, True, True, False, True]))
    assert runs == [(0.5, 3.5, True), (3.5, 4.5, False), (4.5, 5.5, True)]


def test_errors_vs_loop_shades_the_imu_intervals_and_circles_outliers(data):
    legs, _, _, removals = data
    ax = plotting.plot_errors_vs_loop(legs, "traj", "e_y", removals=removals)
    assert ax.get_ylabel() == "$e_y$ (mm)" and ax.get_xlabel() == "loop number"
    spans = [p for p in ax.patches]  # axvspan: one per interval without the IMU
    assert len(spans) == 1
    x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
    assert (x0, x1) == (20.5, 30.5)
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert "removed outlier" in labels
    # values in mm, one line per direction and IMU interval
    fwd = [ln for ln in ax.get_lines() if ln.get_label() == "forward"][0]
    np.testing.assert_allclose(fwd.get_ydata(), legs.query("direction == 'forward' and imu_ok")["e_y"] * 1e3)


def test_grids_return_figures_with_one_column_per_trajectory(data):
    legs, tracks, groups, removals = data
    fig = plotting.plot_errors_vs_loop_grid(legs, removals, title="t")
    assert len(fig.axes) == 3 and fig.axes[0].get_title().startswith(r"traj, $v_\theta$ = +0.1")
    fig = plotting.plot_leg_paths_grid(legs, tracks)
    assert len(fig.axes) == 1
    fig = plotting.plot_final_poses_grid(legs, removals, ["traj"])
    assert len(fig.axes) == 2
    fig = plotting.plot_error_pairs_grid(legs, groups[:2], removals)
    assert len(fig.axes) == 6


def test_leg_paths_draw_every_leg_in_metres(data):
    legs, tracks, _, _ = data
    ax = plotting.plot_leg_paths(legs, tracks, "traj")
    assert len(ax.get_lines()) == 2 * len(legs) + 2  # raw + filtered per leg, references, origin
    assert "(m)" in ax.get_xlabel()
    with pytest.raises(ValueError, match="tracks"):
        plotting.plot_leg_paths(legs, tracks[:-1], "traj")


def test_theta_time_and_the_imu_signature(data):
    legs, tracks, _, _ = data
    ax = plotting.plot_theta_time(legs, tracks, "b.bag", difference=True)
    assert all(np.all(ln.get_ydata() == 0) for ln in ax.get_lines())
    assert any("bit for bit" in t.get_text() for t in ax.texts)
    ax = plotting.plot_theta_time(legs, tracks, "a.bag", n_loops=2)
    assert len(ax.get_lines()) == 2 * 4  # 2 loops, 2 legs each, raw + filtered
    assert ax.get_lines()[0].get_xdata()[0] == 0.0 and "mrad" in ax.get_ylabel()
    ax = plotting.plot_theta_time(legs, tracks, "a.bag", difference=True)
    assert not any("bit for bit" in t.get_text() for t in ax.texts)
    fig = plotting.plot_imu_signature(legs, tracks, ["a.bag", "b.bag"])
    assert len(fig.axes) == 4 and "not initialised" in fig.axes[1].get_title()
    with pytest.raises(ValueError, match="no legs"):
        plotting.plot_theta_time(legs, tracks, "c.bag")


def test_ellipse_points_lie_at_the_stated_mahalanobis_radius():
    mean, cov = np.array([1.0, -2.0]), np.array([[4.0, 1.5], [1.5, 2.0]])
    xy = _ellipse_xy(mean, cov, 2.486)
    np.testing.assert_allclose(mahalanobis_sq(xy, mean, cov), 2.486**2, rtol=1e-10)


@pytest.mark.parametrize("convention", ["mass", "radius"])
def test_error_pair_ellipses_follow_the_convention(data, convention):
    legs, _, groups, _ = data
    g = groups[0]
    E = legs.query("imu_ok and direction == 'forward'")[["e_x", "e_y", "e_theta"]].to_numpy()
    ax = plotting.plot_error_pair(E, g.mean, g.cov, 0, 2, convention=convention)
    lines = [ln for ln in ax.get_lines() if "σ" in ln.get_label()]
    assert [ln.get_label().split()[0] for ln in lines] == ["1σ", "2σ", "3σ"]
    C = g.cov[np.ix_([0, 2], [0, 2])] * 1e6  # drawn in mm and mrad
    for ln, r in zip(lines, ellipse_radius([1, 2, 3], convention=convention), strict=True):
        xy = np.column_stack([ln.get_xdata(), ln.get_ydata()])
        np.testing.assert_allclose(mahalanobis_sq(xy, g.mean[[0, 2]] * 1e3, C), r**2, rtol=1e-8)
    assert ax.get_xlabel() == "$e_x$ (mm)" and ax.get_ylabel() == r"$e_\theta$ (mrad)"
    if convention == "mass":
        assert lines[0].get_label() == "1σ (68.3 %)"
    else:
        assert lines[0].get_label() == "1σ (39.3 %)"


def test_normality_and_sampling_panels():
    table = pd.DataFrame({"label": ["a", "b"], "skewness_p": [0.5, 1e-4], "kurtosis_p": [0.2, 0.9],
                          "z_e_x": [0.1, -2.5], "z_e_y": [np.nan, 1.0]})  # fmt: skip
    ax = plotting.plot_normality_p_values(table)
    assert ax.get_xscale() == "log"
    pos = {t.get_text(): t.get_position()[1] for t in ax.get_yticklabels()}
    assert pos["a"] > pos["b"]  # the table's first row on top
    ax = plotting.plot_sampling_z(table, ["z_e_x", "z_e_y"], ["x", "y"])
    texts = [t.get_text() for t in ax.texts]
    assert texts == ["+0.1", "-2.5", "+1.0"]
    assert [t.get_fontweight() for t in ax.texts][1] == "bold"
    rng = np.random.default_rng(1)
    ax = plotting.plot_mahalanobis_qq([("g", rng.chisquare(3, 30), True), ("h", rng.chisquare(3, 20), False)])
    assert len(ax.get_lines()) == 3


def test_no_show(monkeypatch, data):
    legs, tracks, groups, removals = data
    monkeypatch.setattr(plt, "show", lambda *a, **k: pytest.fail("plt.show() called"))
    plotting.plot_final_poses(legs, "traj", "backward", removals=removals)
    plotting.plot_imu_signature(legs, tracks, ["a.bag"])
