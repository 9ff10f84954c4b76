"""Saving a report figure: ``jou_lib.plotting.save_figure`` (laid out once, at the PNG's resolution, then
the PDF and the PNG drawn in that layout) against what it did before — ``savefig`` of the PDF and of the
PNG with the style's ``bbox: tight``, each of which lays the figure out twice — and, after either, the
inline PNG a notebook shows (``bbox_inches='tight'`` at the figure's dpi, as matplotlib-inline draws it);
in one process, on grids of panels like notebook 03's (constrained layout, a legend outside, a title).

Prints a table: the median of ``--rounds`` saves per grid, before and after, the ratio, and whether the
PNGs are the same bytes. Not a test: nothing asserts a time.

Usage: ``.venv/bin/python benchmarks/bench_figures.py [--grids 1x3 2x5 3x5] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _figure(rows: int, cols: int):
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(rows * 10 + cols)
    fig, axes = plt.subplots(rows, cols, figsize=(7.2, 1.9 * rows + 0.8), squeeze=False)
    for k, ax in enumerate(axes.flat):
        for j in range(3):
            ax.plot(rng.normal(size=60).cumsum(), ".", ms=2, label=f"series {j}")
        ax.set_title(f"panel {k}, v$_\\theta$ = {0.1 * k:+.1f} rad/s", fontsize=7)
        ax.set_xlabel("loop")
        ax.set_ylabel("Δe$_y$ (mm)")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=3, frameon=False)
    fig.suptitle("Leg errors against the loop number — simulated data (a benchmark figure)")
    return fig


def _before(fig, folder: Path) -> bytes:
    fig.savefig(folder / "b.pdf", metadata={"Creator": None, "Producer": None, "CreationDate": None})
    fig.savefig(folder / "b.png", metadata={"Software": None})
    return (folder / "b.png").read_bytes()


def _after(fig, folder: Path) -> bytes:
    from jou_lib.plotting import save_figure

    _, png = save_figure(fig, "a", folder)
    return png.read_bytes()


def _inline(fig) -> None:
    fig.savefig(io.BytesIO(), format="png", bbox_inches="tight")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", nargs="+", default=["1x3", "2x5", "3x5"])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    from jou_lib.plotting import use_style

    use_style()
    print("| panels | before: PDF + PNG + inline, median s | after: save_figure + inline, median s | ratio | PNG same bytes |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for grid in args.grids:
            rows, cols = (int(v) for v in grid.split("x"))
            t_before, t_after, same = [], [], []
            for _ in range(args.rounds):
                for how, times in ((_before, t_before), (_after, t_after)):
                    fig = _figure(rows, cols)
                    t0 = time.perf_counter()
                    png = how(fig, folder)
                    _inline(fig)
                    times.append(time.perf_counter() - t0)
                    plt.close(fig)
                    same.append(png)
            ok = len(set(same)) == 1
            mb, ma = statistics.median(t_before), statistics.median(t_after)
            print(f"| {rows} × {cols} | {mb:.2f} | {ma:.2f} | {mb / ma:.2f} | {'yes' if ok else 'no'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
