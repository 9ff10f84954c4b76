"""Determinism: the same inputs and seed give byte-identical CSV/YAML outputs and figures."""

from __future__ import annotations

import filecmp

import matplotlib

matplotlib.use("Agg")  # this test process only: no display here

from jou_lib import plotting  # noqa: E402
from jou_lib.cli import main  # noqa: E402
from jou_lib.models.quadratic import fit_model  # noqa: E402
from jou_lib.studies.published import PUBLISHED_STATISTICS  # noqa: E402
from jou_lib.io.formats import read_stats


def _chain(root, seed):
    sim = root / "sim"
    assert main(["simulate", "uncertainty", "--out", str(sim), "--loops", "5", "--seed", str(seed)]) == 0
    assert main(["extract", *sorted(str(p) for p in sim.glob("*.baglist")), "--out", str(root / "legs.csv")]) == 0
    assert main(["stats", str(root / "legs.csv"), "--out", str(root / "stats.csv")]) == 0
    assert main(["fit", str(root / "stats.csv"), "--out", str(root / "model.yaml")]) == 0
    return [root / n for n in ("legs.csv", "stats.csv", "stats.removed.csv", "model.yaml", "sim/truth_legs.csv")]


def test_same_seed_same_bytes(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for fa, fb in zip(_chain(a, 7), _chain(b, 7), strict=True):
        assert filecmp.cmp(fa, fb, shallow=False), fa.name
    bags_a = sorted((a / "sim").glob("*.bag"))
    assert bags_a and all(filecmp.cmp(f, b / "sim" / f.name, shallow=False) for f in bags_a)
    # and another seed really is another draw
    c = tmp_path / "c"
    assert main(["simulate", "uncertainty", "--out", str(c), "--loops", "5", "--seed", "8"]) == 0
    assert not filecmp.cmp(c / "truth_legs.csv", a / "sim" / "truth_legs.csv", shallow=False)


def test_figures_are_byte_stable(tmp_path):
    groups = read_stats(PUBLISHED_STATISTICS)
    model = fit_model(groups)
    for folder in ("one", "two"):
        with plotting.style():
            fig = plotting.plot_model_components(groups, model, title="determinism")
            plotting.save_figure(fig, "t_components", tmp_path / folder)
    for ext in ("pdf", "png"):
        assert filecmp.cmp(tmp_path / "one" / f"t_components.{ext}", tmp_path / "two" / f"t_components.{ext}", shallow=False)
