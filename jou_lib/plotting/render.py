"""A report's figures as PNG data URIs: each laid out once and drawn once by Agg, several side by side.

:func:`figure_png` renders one matplotlib ``Figure`` (no pyplot) as a ``data:image/png;base64,…`` URI
with the bytes ``savefig(format='png', bbox_inches='tight')`` writes, without its extra pass: the
layout engine runs once at the PNG's resolution, the tight box is measured on that layout and the
figure is drawn once into it. :func:`figure_uris` draws a page's figures, each by a function of one
object (a study's result), in worker processes when ``jobs`` > 1 (forked: they inherit the object,
nothing of it is pickled; the batch runner of :mod:`jou_lib.pipeline.batch`, so a signal or a killed
worker ends them all with one line) — the same bytes as in this process.
"""

from __future__ import annotations

import base64
import io
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["DPI", "figure_png", "figure_uris"]

#: The reports' PNG resolution (dots per inch).
DPI = 100


def figure_png(fig, dpi: float = DPI) -> str:
    """A figure as a ``data:image/png;base64,…`` URI (no metadata: the same bytes every run).

    With ``savefig.bbox: tight`` (the report's style) the layout engine (constrained) is run once at
    ``dpi``, the tight bounding box (padded by ``savefig.pad_inches``) measured on that layout, and the
    figure drawn once into it; ``savefig(bbox_inches='tight')`` alone lays the figure out in a draw
    without rendering before it measures the box, then draws it again."""
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from .core import lay_out_once

    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    bbox = lay_out_once(fig, canvas.get_renderer()) if mpl.rcParams["savefig.bbox"] == "tight" else None
    buf = io.BytesIO()
    canvas.print_figure(buf, format="png", dpi=dpi, bbox_inches=bbox, metadata={"Software": None})
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def figure_uris(draw: Callable[[str], object], names: Sequence[str], jobs: int | None = 1, *,
                style: Callable | None = None) -> dict[str, str]:  # fmt: skip
    """Each figure ``draw(name)`` (a new ``Figure``) as a PNG data URI (:func:`figure_png`): name → URI.

    ``jobs``: worker processes (None: every CPU; 1: this process, in turn; this process too where processes
    are not forked); the figures are handed out in the order given (the costliest first balances the workers). ``style``: a context manager
    factory applied around each figure's drawing and rendering (the report's rcParams)."""
    import contextlib

    from ..errors import JouError
    from ..pipeline.batch import bag_results, default_jobs

    import multiprocessing

    names = list(names)
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    if multiprocessing.get_start_method() != "fork":  # the workers must inherit `draw` (a closure is not pickled)
        jobs = 1

    def one(name: str) -> str:
        with style() if style is not None else contextlib.nullcontext():
            return figure_png(draw(name))

    out = {}
    try:
        with bag_results(one, [(n,) for n in names], [Path(n) for n in names], jobs=min(jobs, len(names)) or 1) as results:
            for name, uri in zip(names, results):
                if isinstance(uri, JouError):
                    raise uri
                out[name] = uri
    except JouError as err:
        if err.where in names and "worker process" in err.what:  # the batch runner's line, its bags these figures
            raise JouError(f"the report's figure {err.where}", err.what.replace("this bag", "this figure").replace(
                "reading it", "drawing it")) from None  # fmt: skip
        raise
    return out
