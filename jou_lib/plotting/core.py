"""The report's figure conventions: one style applied explicitly, one function saving each figure.

Plot functions (in this package's modules) take ``ax=None`` (a new figure is made when it is
None) and return the Axes; none calls ``plt.show()``. pyplot is imported lazily, inside the
functions, and only in this package. :func:`save_figure` writes PDF and PNG with fixed
metadata, so the files are byte-stable.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

__all__ = ["STYLE", "SIDE_COLOURS", "style", "use_style", "save_figure", "axes_or_new", "legend_entries"]

#: The report's matplotlib style (rcParams), applied by :func:`use_style` or :func:`style`.
STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 200,
    "savefig.bbox": "tight",
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.4,
    "lines.markersize": 5,
    "figure.constrained_layout.use": True,
    "svg.hashsalt": "jou",
    "pdf.fonttype": 42,
}

#: Colours of the two directions of travel.
SIDE_COLOURS = {"forward": "#1f77b4", "backward": "#d62728"}


def use_style() -> None:
    """Apply :data:`STYLE` to matplotlib's rcParams (call once at the top of a notebook)."""
    import matplotlib as mpl

    mpl.rcParams.update(STYLE)


@contextlib.contextmanager
def style() -> Iterator[None]:
    """Context manager applying :data:`STYLE` temporarily."""
    import matplotlib as mpl

    with mpl.rc_context(STYLE):
        yield


def save_figure(fig, name: str, folder: str | os.PathLike = "figures") -> tuple[Path, Path]:
    """Save a figure once as ``<folder>/<name>.pdf`` and ``.png`` with fixed metadata.

    The PNG carries no ``Software`` entry and the PDF no creator, producer or creation date,
    so the same figure gives the same bytes on every run. ``name`` should start with the
    notebook's number (``04_…``).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pdf, png = folder / f"{name}.pdf", folder / f"{name}.png"
    fig.savefig(pdf, metadata={"Creator": None, "Producer": None, "CreationDate": None})
    fig.savefig(png, metadata={"Software": None})
    return pdf, png


def axes_or_new(ax, figsize: tuple[float, float] = (3.4, 2.6)):
    """The given Axes, or the Axes of a new figure when ``ax`` is None."""
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=figsize)
    return ax




def legend_entries(axes) -> tuple[list, list[str]]:
    """Handles and labels of several Axes for one figure legend: each label once, first seen first."""
    handles: dict[str, object] = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    return list(handles.values()), list(handles)
