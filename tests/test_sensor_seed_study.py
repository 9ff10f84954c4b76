"""jou_lib.simulate.sensors.seed_study: the bags' analysis of notebook 01, over draws, without bags."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.core import ekf
from jou_lib.io.bags import read_topics
from jou_lib.simulate.sensors import RUNS, seed_study, simulate_sensors
from jou_lib.io.setup import default_setup

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml



def test_seed_study_is_the_analysis_of_the_written_bags(tmp_path):
    paths = simulate_sensors(tmp_path, seed=4)
    study = seed_study([4])
    assert len(study) == len(RUNS) * len(ekf.SOURCES) and set(study.run) == set(RUNS)
    for label in RUNS:
        t = read_topics(paths[f"bag_{label}"], [JACKAL.topics.odom_raw, JACKAL.topics.odom_filtered, JACKAL.topics.imu])
        tracks = ekf.sensor_tracks(t[JACKAL.topics.odom_raw], t[JACKAL.topics.imu], t[JACKAL.topics.odom_filtered])
        errors = ekf.track_errors(tracks, pd.read_csv(paths[f"truth_{label}"]))
        rows = study[study.run == label].set_index("source")
        # the true path is written at 9 significant digits: the errors agree to that
        np.testing.assert_allclose(rows.loc[errors.index, errors.columns].to_numpy(float), errors.to_numpy(), rtol=1e-6, atol=1e-6)
        assert rows.keeps_distance.tolist() == ekf.keeps_distance_and_heading(errors).keeps_distance.tolist()


def test_seed_study_gyro_bias_error_within_its_standard_error():
    study = seed_study([0, 1]).drop_duplicates(["seed", "run"])
    z = study.gyro_bias_error / study.gyro_bias_se
    assert len(z) == 4 and np.all(np.abs(z) < 4) and (study.gyro_bias_se > 0).all()
    assert study.gyro_bias_se.to_numpy() == pytest.approx(7e-5, rel=0.3)  # 2 mrad/s white noise, ≈ 10 s at 76 Hz
