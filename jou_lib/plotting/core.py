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

__all__ = ["STYLE", "SIDE_COLOURS", "style", "use_style", "lay_out_once", "save_figure", "axes_or_new", "legend_entries"]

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
    """Apply :data:`STYLE` to matplotlib's rcParams (call once at the top of a notebook). In a notebook
    the inline images are written, like :func:`save_figure`'s PNGs, without the ``Software`` entry
    (matplotlib's version), so that a committed notebook's images do not change with it."""
    import sys

    import matplotlib as mpl

    mpl.rcParams.update(STYLE)
    if "IPython" in sys.modules and sys.modules["IPython"].get_ipython() is not None:
        from matplotlib_inline.backend_inline import set_matplotlib_formats

        set_matplotlib_formats("png", bbox_inches="tight", metadata={"Software": None})


@contextlib.contextmanager
def style() -> Iterator[None]:
    """Context manager applying :data:`STYLE` temporarily."""
    import matplotlib as mpl

    with mpl.rc_context(STYLE):
        yield


def lay_out_once(fig, renderer):
    """Run the figure's layout engine (constrained) once with ``renderer`` and remove it, so that the
    draws that follow keep these positions; return the tight box that ``savefig(bbox_inches='tight')``
    measures (padded by ``savefig.pad_inches``), or None when the style does not ask for it.

    ``savefig`` with ``bbox_inches='tight'`` lays the figure out and draws it once to measure the box,
    then lays it out and draws it again: a figure saved as PDF and PNG and shown inline was laid out
    six times."""
    import matplotlib as mpl

    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        with mpl.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
            fig.set_layout_engine(None)  # laid out: no engine, so later draws keep these positions
    if mpl.rcParams["savefig.bbox"] != "tight":
        return None
    pad = mpl.rcParams["savefig.pad_inches"]
    return fig.get_tightbbox(renderer).padded(0.1 if pad == "layout" else pad)


def save_figure(fig, name: str, folder: str | os.PathLike = "figures") -> tuple[Path, Path]:
    """Save a figure once as ``<folder>/<name>.pdf`` and ``.png`` with fixed metadata.

    The PNG carries no ``Software`` entry and the PDF no creator, producer or creation date,
    so the same figure gives the same bytes on every run. ``name`` should start with the
    notebook's number (``04_…``). The figure is laid out once, at the PNG's resolution
    (:func:`lay_out_once`: the PNG is the bytes ``savefig`` writes), and the PDF (and a notebook's
    inline image after them) is drawn in that layout.
    """
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pdf, png = folder / f"{name}.pdf", folder / f"{name}.png"
    own_canvas, own_dpi = fig.canvas, fig.dpi
    dpi = mpl.rcParams["savefig.dpi"]
    fig.set_dpi(own_dpi if dpi == "figure" else dpi)
    bbox = lay_out_once(fig, FigureCanvasAgg(fig).get_renderer())
    fig.set_canvas(own_canvas)  # the figure keeps its canvas (pyplot's, a notebook's) and its dpi
    fig.set_dpi(own_dpi)
    # savefig puts the figure's engine back as it found it, and "no engine" is read from the style's rcParams
    with mpl.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
        fig.savefig(pdf, bbox_inches=bbox, metadata={"Creator": None, "Producer": None, "CreationDate": None})
        fig.savefig(png, bbox_inches=bbox, metadata={"Software": None})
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
