"""Notebook 03 on one's own experiment: no truth (TRUTH_LEGS = None), a small simulated experiment
standing in for one's bags. Every truth comparison must skip, saying so; the rest must run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

papermill = pytest.importorskip("papermill")

from jou_lib.simulate import simulate_uncertainty  # noqa: E402

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "03_error_statistics.ipynb"


def _outputs(nb: dict) -> list[str]:
    texts = []
    for cell in nb["cells"]:
        for o in cell.get("outputs", []):
            if o.get("output_type") == "error":
                texts.append("ERROR " + o.get("ename", ""))
            texts.append("".join(o.get("text", "")) + "".join(o.get("data", {}).get("text/markdown", "")))
    return texts


def test_notebook03_without_truth(tmp_path):
    sim = simulate_uncertainty(tmp_path / "mine", seed=3, loops=5)  # 5 loops per segment: groups of 5 legs
    (tmp_path / "mine" / "truth_legs.csv").unlink()  # one's own bags have no per-leg record
    out = tmp_path / "03.ipynb"
    papermill.execute_notebook(
        str(NOTEBOOK), str(out), cwd=str(NOTEBOOK.parent), kernel_name="python3", progress_bar=False,
        parameters={"BAGLISTS": str(sim.out_dir), "TRUTH_LEGS": None, "FIGURES": str(tmp_path / "figures"),
                    "POWER_REPLICATES": 100, "OUTAGE_LOOPS": 8, "OUTAGE_AT": [8.5]},
    )  # fmt: skip
    nb = json.loads(out.read_text(encoding="utf-8"))
    texts = _outputs(nb)
    assert not [t for t in texts if t.startswith("ERROR")]
    skips = [t for t in texts if t.startswith("skipped, no truth given (TRUTH_LEGS = None)")]
    assert len(skips) == 6  # the per-leg record (2 cells), the published table, the drawn, the z figure, the tests
    last = [c for c in nb["cells"] if c["cell_type"] == "code"][-1]  # its stdout, however the kernel split it
    summary = "".join("".join(o.get("text", "")) for o in last.get("outputs", []) if o.get("output_type") == "stream")
    assert summary.startswith("simulated data (seed 3): 70 legs, 14 groups") and "no truth given" in summary
    assert "consistency checks" not in summary and "outlier rule, alpha 0.01, 100 simulated" in summary
    assert "IMU outages" in summary and summary.count(" n  5 ") == 14  # µ, Σ of every group
    assert "finding 03.pipeline" not in summary and "finding 03.outlier_rule" in summary  # no truth: no pipeline finding
    figures = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert figures == sorted(f"03_{n}.png" for n in ("leg_paths", "imu_signature", "outlier_power", "errors_vs_loop",
                                                     "final_poses", "error_ellipses", "normality"))  # no sampling_error
