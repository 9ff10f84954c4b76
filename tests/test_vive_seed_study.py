"""jou_lib.simulate.vive_leica.seed_study: notebook 02's analysis over draws, without bags."""

from __future__ import annotations

import numpy as np
import pytest

from jou_lib.pipeline import vive
from jou_lib.simulate.vive_leica import ViveLeicaConfig, seed_study, simulate_vive_leica


def test_seed_study_is_the_analysis_of_the_written_data(tmp_path):
    simulate_vive_leica(tmp_path, seed=6)
    e = vive.vive_errors(tmp_path)  # the folder: bag, reflectors_T.csv, vive_leica.yaml
    tr = vive.error_trend(e)
    (row,) = seed_study([6]).to_dict("records")
    assert row["stops"] == len(e) == 24
    assert row["largest_error"] == pytest.approx(e["error"].max(), rel=1e-9)
    assert row["slope"] == pytest.approx(tr.slope, rel=1e-9) and row["slope_lo"] == pytest.approx(tr.slope_ci[0], rel=1e-9)
    assert row["at_leg"] == pytest.approx(float(tr.predict(3.0)), rel=1e-9)


def test_seed_study_sizes_follow_the_scaling():
    """Every draw's field is scaled to far_error_m at the far corner: the largest error is near it."""
    study = seed_study(range(4))
    far = ViveLeicaConfig().far_error_m
    assert np.all(np.abs(study.largest_error - far) < 0.15 * far)
    assert study.slope.nunique() == 4 and (study.slope_lo < study.slope).all() and (study.slope < study.slope_hi).all()
