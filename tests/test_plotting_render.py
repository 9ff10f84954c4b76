"""jou_lib.plotting.render: a figure laid out and drawn once gives savefig's tight PNG bytes; worker
processes give the bytes of this process."""

from __future__ import annotations

import base64
import io

import numpy as np
import pytest

from jou_lib.errors import JouError
from jou_lib.plotting.core import style
from jou_lib.plotting.render import DPI, figure_png, figure_uris


def _figure(kind: str):
    """A constrained-layout figure like the report's: panels with rotated tick labels, a legend outside,
    a marker past the axes' top (the tight box reaches beyond the canvas there)."""
    from matplotlib.figure import Figure

    rng = np.random.default_rng(len(kind))
    fig = Figure(figsize=(6.0, 2.4), layout="constrained")
    axes = fig.subplots(1, 3, squeeze=False)[0]
    for k, ax in enumerate(axes):
        ax.plot(rng.normal(size=40).cumsum(), rng.normal(size=40).cumsum(), "o", ms=3, label=f"series {k}")
        ax.set_xticks(range(-4, 5, 2))
        ax.set_xticklabels([f"{kind} unit {i}" for i in range(-4, 5, 2)], rotation=60, ha="right", fontsize=6)
        ax.set_title(f"{kind} panel {k}")
    axes[-1].set_yscale("log")
    axes[-1].plot([1.0], [1e4], "x", clip_on=False)
    fig.legend(loc="outside lower center", ncol=3, frameon=False)
    return fig


def _savefig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def _bytes(uri: str) -> bytes:
    head, data = uri.split(",", 1)
    assert head == "data:image/png;base64"
    return base64.b64decode(data)


@pytest.mark.parametrize("kind", ["map", "folds"])
def test_same_bytes_as_savefig_tight(kind):
    """The oracle is matplotlib's own savefig with the report's style (bbox 'tight', constrained layout)."""
    with style():
        want = _savefig_png(_figure(kind))
        got = _bytes(figure_png(_figure(kind)))
    assert got == want


def test_drawn_once():
    """savefig lays the figure out in a draw without rendering, then draws it; figure_png draws it once."""
    from matplotlib.figure import Figure

    calls = []
    original = Figure.draw

    def counting(self, renderer):
        calls.append(self)
        return original(self, renderer)

    with style():
        fig = _figure("count")
        Figure.draw = counting
        try:
            figure_png(fig)
            once = len(calls)
            calls.clear()
            _savefig_png(_figure("count"))
        finally:
            Figure.draw = original
    assert once == 1
    assert len(calls) == 2  # the reference: what figure_png saves


def test_workers_give_the_bytes_of_this_process():
    names = ["a", "b", "c"]
    one = figure_uris(_figure, names, jobs=1, style=style)
    two = figure_uris(_figure, names, jobs=2, style=style)
    assert list(two) == names
    assert one == two
    with style():
        assert _bytes(one["b"]) == _savefig_png(_figure("b"))


def test_a_figure_that_fails_is_its_error():
    def draw(name):
        if name == "bad":
            raise JouError("bad", "cannot draw this")
        return _figure(name)

    for jobs in (1, 2):
        with pytest.raises(JouError, match="cannot draw this"):
            figure_uris(draw, ["good", "bad"], jobs=jobs, style=style)


def test_a_killed_worker_is_one_error_naming_its_figure():
    import os
    import signal

    parent = os.getpid()

    def draw(name):
        if name == "b" and os.getpid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)
        return _figure(name)

    with pytest.raises(JouError) as err:
        figure_uris(draw, ["a", "b", "c"], jobs=2, style=style)
    assert str(err.value) == "the report's figure b: the worker process drawing it died (killed by SIGKILL); nothing written"


@pytest.mark.parametrize("kind", ["map", "folds"])
def test_save_figure_writes_savefigs_png_and_keeps_the_canvas(kind, tmp_path):
    """jou_lib.plotting.core.save_figure lays the figure out once: its PNG is savefig's tight PNG
    bytes (the oracle), the PDF is drawn in that layout, and the figure keeps its canvas and dpi."""
    from matplotlib.backends.backend_pdf import FigureCanvasPdf

    from jou_lib.plotting.core import save_figure

    with style():
        want = io.BytesIO()
        _figure(kind).savefig(want, format="png", metadata={"Software": None})
        fig = _figure(kind)
        canvas, dpi = FigureCanvasPdf(fig), fig.dpi
        pdf, png = save_figure(fig, "t", tmp_path)
    assert png.read_bytes() == want.getvalue()
    assert pdf.read_bytes().startswith(b"%PDF") and fig.canvas is canvas and fig.dpi == dpi
    assert fig.get_layout_engine() is None  # laid out: later draws (a notebook's inline image) keep it
