"""Figures of ``jou annotate``'s effect (:mod:`jou_lib.studies.annotate_study`): the average NEES of held-out
legs with the covariance of each source, against the distance since the update."""

from __future__ import annotations

import pandas as pd

from .core import axes_or_new

__all__ = ["SOURCE_STYLE", "plot_source_anees"]

#: (source, field) → (colour, line style, label).
SOURCE_STYLE = {
    ("original", "pose"): ("#7f7f7f", "--", "bag's original (zeros → 1e-6), pose"),
    ("original", "twist"): ("#7f7f7f", ":", "bag's original, twist integrated"),
    ("diff_drive_controller", "pose"): ("#d62728", "--", "diff_drive_controller diagonal, pose"),
    ("diff_drive_controller", "twist"): ("#d62728", ":", "diff_drive_controller diagonal, twist integrated"),
    ("annotated", "pose"): ("#1f77b4", "--", "annotated, pose (§7)"),
    ("annotated", "twist"): ("#1f77b4", ":", "annotated, twist integrated"),
    ("annotated", "pose + mean"): ("#2ca02c", "-", "annotated, pose + mean (--include-mean)"),
}


def plot_source_anees(table: pd.DataFrame, residual: str = "as annotated", ax=None, column: str = "anees",
                      bounds: tuple[str, str] = ("anees_lo", "anees_hi"), expected: float = 3.0):  # fmt: skip
    """Average NEES per checkpoint distance of each (source, field) for one kind of residual, with the
    χ² bounds shaded; log scale."""
    ax = axes_or_new(ax, (3.6, 2.8))
    sub = table[table["residual"] == residual]
    for key in dict.fromkeys(zip(sub["source"], sub["field"])):
        rows = sub[(sub["source"] == key[0]) & (sub["field"] == key[1])].sort_values("distance")
        colour, ls, label = SOURCE_STYLE.get(key, ("k", "-", " ".join(key)))
        ax.plot(rows["distance"], rows[column], marker="o", ms=3.5, color=colour, ls=ls, label=label)
    b = sub.drop_duplicates("checkpoint").sort_values("distance")
    ax.fill_between(b["distance"], b[bounds[0]], b[bounds[1]], color="0.85", zorder=0, label=r"95 % $\chi^2$ bounds")
    ax.axhline(expected, color="k", lw=0.6, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("distance driven since the update (m)")
    ax.set_ylabel("average NEES (3 DoF)")
    return ax
