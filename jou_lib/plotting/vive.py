"""Figures of the Vive against the Leica (notebook 02, thesis §6.3, Fig. 6.16).

Inputs are the tables of :func:`jou_lib.pipeline.vive.vive_errors` (one row per stop) and
:func:`jou_lib.pipeline.vive.vive_triplets` (one row per stop and reflector), and an
:class:`jou_lib.pipeline.vive.ErrorTrend`. Positions are drawn in m, errors in mm.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from .core import axes_or_new

__all__ = ["LEICA_COLOUR", "VIVE_COLOUR", "plot_vive_error_field", "plot_error_vs_distance", "plot_vive_triplets"]

#: The thesis's colours in Fig. 6.16: Leica centroids orange, Vive (guidance) centroids blue.
LEICA_COLOUR = "#ff7f0e"
VIVE_COLOUR = "#1f77b4"


def plot_vive_error_field(errors: pd.DataFrame, scale: float = 25.0, ax=None, key_mm: float = 50.0):
    """Centroids of the measured (Leica) and estimated (Vive) triplets and the error vectors (6.2).

    As thesis Fig. 6.16: Leica centroids c as orange diamonds, Vive centroids ĉ as blue points,
    the error vectors ``scale · (ĉ − c)`` as black arrows from c (xy plane of L). The calibration
    stop is ringed; an arrow key of ``key_mm`` (true length) is drawn. Returns the Axes.
    """
    ax = axes_or_new(ax, (4.6, 4.0))
    c = errors[["c_x", "c_y"]].to_numpy()
    ch = errors[["chat_x", "chat_y"]].to_numpy()
    v = (ch - c) * scale
    q = ax.quiver(c[:, 0], c[:, 1], v[:, 0], v[:, 1], angles="xy", scale_units="xy", scale=1.0, width=0.004,
                  color="black", zorder=3, label=rf"error vector $\times{scale:g}$ (6.2)")  # fmt: skip
    ax.plot(c[:, 0], c[:, 1], "D", color=LEICA_COLOUR, ms=5, zorder=4, label="Leica centroid $c$")
    ax.plot(ch[:, 0], ch[:, 1], ".", color=VIVE_COLOUR, ms=6, zorder=5, label=r"Vive centroid $\hat c$")
    k = int(errors.attrs.get("calibration_stop", 0))
    ax.plot(c[k, 0], c[k, 1], "o", mfc="none", mec="black", ms=12, mew=1.0, zorder=6, label="calibration stop (4.42)")
    ax.quiverkey(q, 0.2, 0.06, key_mm * 1e-3 * scale, rf"{key_mm:g} mm (drawn $\times{scale:g}$)", labelpos="E",
                 coordinates="axes", fontproperties={"size": 7})  # fmt: skip
    tips = c + v
    ax.plot(tips[:, 0], tips[:, 1], linestyle="none", marker="none")  # the arrows inside the data limits
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(r"$x_L$ (m)")
    ax.set_ylabel(r"$y_L$ (m)")
    ax.legend(frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=7)
    return ax


def plot_error_vs_distance(
    errors: pd.DataFrame, trend=None, ax=None, published_max_m: float | None = 0.090, column: str = "error"
):
    """The Vive's centroid error (mm) against the distance from the calibration pose (m).

    With ``trend`` (:class:`jou_lib.pipeline.vive.ErrorTrend`) the fitted line and its confidence band;
    ``published_max_m`` draws the thesis's largest error (≈ 90 mm) for comparison. Returns the Axes.
    """
    ax = axes_or_new(ax, (3.6, 3.9))
    k = int(errors.attrs.get("calibration_stop", 0))
    cal = errors["stop"].to_numpy() == k
    d = errors["distance"].to_numpy()
    e = errors[column].to_numpy() * 1e3
    ax.plot(d[~cal], e[~cal], "o", color=VIVE_COLOUR, ms=4, zorder=4, label="stops")
    ax.plot(d[cal], e[cal], "o", mfc="white", mec=VIVE_COLOUR, ms=5, zorder=4, label="calibration stop (0 by construction)")
    if trend is not None:
        x = np.linspace(0.0, float(d.max()) * 1.03, 200)
        lo, hi = trend.band(x)
        ax.fill_between(x, lo * 1e3, hi * 1e3, color="0.6", alpha=0.35, lw=0,
                        label=f"{trend.confidence:.0%} confidence band of the line")  # fmt: skip
        lo_s, hi_s = trend.slope_ci
        ax.plot(x, trend.predict(x) * 1e3, color="black", lw=1.0,
                label=rf"fit: {trend.slope * 1e3:.1f} mm/m [{lo_s * 1e3:.1f}, {hi_s * 1e3:.1f}]"
                      rf" $+$ {trend.intercept * 1e3:.1f} mm")  # fmt: skip
    if published_max_m is not None:
        ax.axhline(published_max_m * 1e3, color="#d62728", ls=":", lw=1.0, label=f"thesis: largest ≈ {published_max_m * 1e3:.0f} mm")
    ax.set_xlabel("distance from the calibration pose (m)")
    ax.set_ylabel(r"centroid error $\|\hat c - c\|$ (mm)")
    ax.set_xlim(left=-0.08)
    ax.set_ylim(bottom=-3.0)
    ax.legend(frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=1, fontsize=7)
    return ax


def plot_vive_triplets(
    triplets: pd.DataFrame,
    layout: Mapping[int, tuple[int, int]] | None = None,
    errors: pd.DataFrame | None = None,
    title: str | None = None,
):
    """Measured and estimated triplet at every stop, seen from above in the triplet's own frame.

    One panel per stop, arranged by ``layout`` (stop → (row, column) of the panel; default: 8 per
    row in stop order); each shows the Leica's triplet (orange diamonds) and the Vive's estimate
    (blue points) in mm, ``along`` (the robot's x, rear to front) horizontal and ``cross`` (its left)
    vertical, the measured centroid at the origin, the same axes in every panel. With ``errors`` each panel is
    labelled with its centroid error. Returns the Figure.
    """
    import matplotlib.pyplot as plt

    stops = sorted(triplets["stop"].unique())
    if layout is None:
        layout = {s: (i // 8, i % 8) for i, s in enumerate(stops)}
    nr = max(r for r, _ in layout.values()) + 1
    nc = max(c for _, c in layout.values()) + 1
    fig, axes = plt.subplots(nr, nc, figsize=(7.2, 0.35 + 1.05 * nr), sharex=True, sharey=True, squeeze=False)
    used = set()
    lim_a = 1e3 * max(triplets["along"].abs().max(), triplets["along_hat"].abs().max()) * 1.15
    lim_c = 1e3 * max(triplets["cross"].abs().max(), triplets["cross_hat"].abs().max()) * 1.25
    for s in stops:
        r, col = layout[s]
        used.add((r, col))
        ax = axes[r, col]
        g = triplets[triplets["stop"] == s].sort_values("reflector")
        for suffix, colour, mk, lab in (("", LEICA_COLOUR, "D", "Leica (measured)"), ("_hat", VIVE_COLOUR, "o", "Vive (estimated)")):
            a = g[f"along{suffix}"].to_numpy() * 1e3
            c = g[f"cross{suffix}"].to_numpy() * 1e3
            ax.plot(np.r_[a, a[:1]], np.r_[c, c[:1]], "-", color=colour, lw=0.8)
            ax.plot(a, c, mk, color=colour, ms=2.8 if mk == "D" else 2.5, label=lab)
        if errors is not None:
            e = float(errors.loc[errors["stop"] == s, "error"].iloc[0]) * 1e3
            ax.set_title(f"stop {s}: {e:.0f} mm", fontsize=6.5, pad=2)
        else:
            ax.set_title(f"stop {s}", fontsize=6.5, pad=2)
        ax.tick_params(labelsize=6)
        ax.grid(True, alpha=0.3)
    for r in range(nr):
        for col in range(nc):
            if (r, col) not in used:
                axes[r, col].set_visible(False)
    axes[0, 0].set_xlim(-lim_a, lim_a)
    axes[0, 0].set_ylim(-lim_c, lim_c)
    for r in range(nr):
        for col in range(nc):
            if (r, col) in used and (r + 1, col) not in used:
                axes[r, col].set_xlabel("along (mm)", fontsize=6.5, labelpad=1)
            if (r, col) in used and col == min(c for rr, c in used if rr == r):
                axes[r, col].set_ylabel("across (mm)", fontsize=6.5, labelpad=1)
    h, lab = axes[layout[stops[0]]].get_legend_handles_labels()
    fig.legend(h, lab, loc="outside lower center", ncol=2, frameon=False, fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    return fig
