"""jou_lib.plotting.realrobots on small synthetic inputs: every plot returns its Axes and draws the
values it is given, in the units its axis states."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from jou_lib.models.quadratic import design_matrix, fit_model  # noqa: E402
from jou_lib.plotting import realrobots as R  # noqa: E402
from jou_lib.core.statistics import GroupStats  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_clock_offsets_are_drawn_relative_to_the_used_one():
    off = pd.DataFrame({"trajectory": ["a", "b", "a", "b"], "odometry": ["filtered", "filtered", "raw", "raw"],
                        "offset_s": [0.100, -0.020, 0.103, -0.020], "precision_s": [0.002, 0.001, 0.003, 0.001],
                        "yaw_rate_s": [0.101, np.nan, 0.1, np.nan], "speed_s": [0.05, -0.02, 0.05, -0.02]})  # fmt: skip
    ax = R.plot_clock_offsets(off)
    lines = {ln.get_label(): ln.get_ydata() for ln in ax.get_lines()}
    np.testing.assert_allclose(lines["against the raw odometry"], [3.0, 0.0], atol=1e-9)  # ms
    np.testing.assert_allclose(lines["speed alone"], [-50.0, 0.0], atol=1e-9)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a\n+100 ms", "b\n-20 ms"]


def test_odometry_comparison_bars():
    tab = pd.DataFrame({"direction": ["forward", "forward", "all", "all"], "vx": [0.3, 0.3, "all", "all"],
                        "vtheta": [0.0, 0.0, "all", "all"], "odometry": ["raw", "fused"] * 2, "n": [4, 4, 4, 4],
                        "rms_e_x": [0.01, 0.009, 0.01, 0.009], "rms_e_y": [0.005] * 4, "rms_e_theta": [0.03, 0.004, 0.03, 0.004]})  # fmt: skip
    axes = R.plot_odometry_comparison(tab)
    widths = sorted(round(b.get_width(), 9) for b in axes[2].patches)
    assert widths == [4.0, 4.0, 30.0, 30.0]  # mrad
    assert [t.get_text() for t in axes[0].get_yticklabels()] == ["fwd vθ bin +0.00 (n=4)", "all legs (n=4)"]


def _groups():
    X = np.zeros((3, 9))
    X[:, 1] = [0.02, -0.01, 0.001]  # e_y = 0.02 vθ² − 0.01 vθ + 0.001
    X[2, 3:] = [1e-4, 0, 0, 4e-5, 0, 1e-5]
    return [GroupStats("p", 0.25, v, True, 9, 0, 0.5, *(design_matrix([v])[0] @ X), source="t") for v in (-0.5, 0.0, 0.5)]


def test_model_fits_draw_the_models_and_the_groups():
    groups = _groups()
    quad = fit_model(groups, sides=("forward",))
    axes = R.plot_model_fits(groups, {"quadratic": quad}, vtheta_range=(-0.5, 0.5))
    line = next(ln for ln in axes[0, 1].get_lines() if ln.get_label().startswith("quadratic"))
    v = line.get_xdata()
    np.testing.assert_allclose(line.get_ydata(), (0.02 * v**2 - 0.01 * v + 0.001) * 1e3, atol=1e-9)  # mm
    sd = next(ln for ln in axes[1, 0].get_lines() if ln.get_label() == "group standard deviation")
    np.testing.assert_allclose(sd.get_ydata(), [10.0, 10.0, 10.0])  # √1e-4 m = 10 mm


def test_heldout_rms_heading_law_and_leg_errors():
    pred = pd.DataFrame({"model": ["physical", "physical", "none", "none"], "checkpoint": [1, 2, 1, 2],
                         "distance": [0.5, 1.0, 0.5, 1.0], "rms_e_y": [0.004, 0.006, 0.005, 0.009]})  # fmt: skip
    ax = R.plot_heldout_rms(pred)
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), [5.0, 9.0])
    ax = R.plot_heading_law(np.array([0.001, -0.002]), np.array([0.001, -0.002]))
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), [1.0, -2.0])
    legs = pd.DataFrame({"e_x": [0.1, 1.0, 0.0], "e_y": [0.0, 0.2, -0.1]})
    ax = R.plot_leg_errors(legs, np.array([False, True, False]))
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), [1.0])


def test_clustered_anees_bars_are_the_cluster_robust_interval():
    tab = pd.DataFrame({"model": ["physical"] * 2 + ["quadratic"] * 2, "scaling": ["compounded"] * 2 + ["linear"] * 2,
                        "checkpoint": [1, 2] * 2, "distance": [0.5, 1.0] * 2, "anees": [4.0, 5.0, 3.0, 9.0],
                        "lo": [-1.0, 2.0, 1.0, 4.0], "hi": [9.0, 8.0, 5.0, 14.0], "anees_lo": 1.8, "anees_hi": 4.4,
                        "failed": [0, 0, 2, 2]})  # fmt: skip
    ax = R.plot_clustered_anees(tab, spread=0.0)
    labels = [t for t in ax.get_legend_handles_labels()[1]]
    assert any("no valid Σ on 2 legs" in t and t.startswith("quadratic") for t in labels)  # at most, per checkpoint
    phys = next(c for c in ax.containers if c.get_label().startswith("physical"))
    data_line, _, (bars,) = phys.lines
    np.testing.assert_allclose(data_line.get_ydata(), [4.0, 5.0])
    ys = [tuple(np.asarray(seg)[:, 1]) for seg in bars.get_segments()]
    assert ys == [(0.0, 9.0), (2.0, 8.0)]  # the cluster-robust intervals, lo clipped at 0
    assert ax.get_ylim()[0] == 0.0
    ax = R.plot_clustered_anees(tab, spread=0.0, log=True, floor=0.5)
    _, _, (bars,) = next(c for c in ax.containers if c.get_label().startswith("physical")).lines
    assert [tuple(np.asarray(seg)[:, 1]) for seg in bars.get_segments()] == [(0.5, 9.0), (2.0, 8.0)]
    assert ax.get_yscale() == "log"
