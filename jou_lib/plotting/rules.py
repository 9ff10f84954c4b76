"""Figures of the checks of the stated rules (notebook 03, :mod:`jou_lib.studies.rule_checks`).

Single-panel functions: ``ax=None`` (a new figure) and the Axes returned.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .core import axes_or_new

__all__ = ["plot_outlier_power", "plot_false_alarms"]


def _size_colours(sizes) -> dict[int, object]:
    import matplotlib as mpl

    sizes = sorted({int(n) for n in sizes})
    cmap = mpl.colormaps["viridis"]
    return {n: cmap(i / max(len(sizes) - 1, 1) * 0.9) for i, n in enumerate(sizes)}


def plot_outlier_power(study: pd.DataFrame, closed_form: pd.DataFrame | None = None, ax=None):
    """Power of the outlier rule against the displacement of the injected leg.

    ``study``: :func:`jou_lib.studies.rule_checks.outlier_power_study` (rows with k > 0 are drawn: the
    Monte-Carlo power with its confidence interval, one marker per group, coloured by group size
    n, spread a little along x). ``closed_form``: optional ``n, k, power`` rows drawn as lines (the
    single test's power, :func:`jou_lib.studies.rule_checks.single_test_power`).
    """
    ax = axes_or_new(ax, figsize=(3.8, 3.0))
    rows = study[study["k"] > 0]
    colours = _size_colours(study["n"])
    if closed_form is not None:
        for n, g in closed_form.groupby("n"):
            if int(n) in colours:
                ax.plot(g["k"], g["power"], "-", lw=0.8, color=colours[int(n)], alpha=0.8)
    order = {gi: i for i, gi in enumerate(dict.fromkeys(rows["group"]))}
    width = 0.25
    for n, g in rows.groupby("n"):
        x = g["k_mahalanobis"].to_numpy() + width * (g["group"].map(order).to_numpy() / max(len(order) - 1, 1) - 0.5)
        y = g["power"].to_numpy()
        err = np.vstack([y - g["power_lo"].to_numpy(), g["power_hi"].to_numpy() - y])
        ax.errorbar(x, y, yerr=err, fmt="o", ms=3, lw=0.8, capsize=0, color=colours[int(n)], label=f"n = {int(n)}")
    ax.set_xlabel("displacement of the injected leg (Mahalanobis units)")
    ax.set_ylabel("power (injected leg removed)")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(frameon=False, fontsize=6.5, loc="upper left", ncols=2)
    return ax


def plot_false_alarms(study: pd.DataFrame, alpha: float, ax=None):
    """False-alarm rate of the outlier rule (a group lost a leg other than the injected one, or any
    leg without an injected one) against the group size, with confidence intervals and the level
    ``alpha`` (the Bonferroni bound of the rate without an outlier)."""
    ax = axes_or_new(ax, figsize=(3.4, 3.0))
    markers = {0.0: "o"}
    ks = sorted(study["k"].unique())
    for j, k in enumerate(ks):
        g = study[study["k"] == k]
        x = g["n"].to_numpy() + 0.9 * (j - (len(ks) - 1) / 2)
        y = g["false_alarm"].to_numpy()
        err = np.vstack([y - g["false_alarm_lo"].to_numpy(), g["false_alarm_hi"].to_numpy() - y])
        label = "no outlier" if k == 0 else f"outlier at {k:g}"
        ax.errorbar(x, y, yerr=err, fmt=markers.get(k, "s"), ms=3, lw=0.7, capsize=0, label=label,
                    mfc="none" if k else None)  # fmt: skip
    ax.axhline(alpha, color="0.3", ls="--", lw=0.8, label=f"α = {alpha:g}")
    ax.set_xlabel("legs in the group, n")
    ax.set_ylabel("false-alarm rate (a clean leg removed)")
    ax.set_ylim(bottom=0)
    ax.legend(frameon=False, fontsize=6.5, loc="upper right")
    return ax
