"""`jou simulate uncertainty --imu-outage KIND:AT_LEG`."""

from __future__ import annotations

import pandas as pd
import pytest

from jou_lib.cli import main
from jou_lib.core.statistics import GroupStats
from jou_lib.io.formats import write_stats


@pytest.fixture
def truth(tmp_path):
    c = (10e-6, -2e-6, -3e-6, 28e-6, 13e-6, 20e-6)
    path = tmp_path / "stats.csv"
    write_stats([GroupStats("straight", 0.5, 0.0, True, 20, 0, 3.0, 0.048, -0.009, -0.007, *c, source="t"),
                 GroupStats("straight", -0.5, 0.0, True, 20, 0, 3.0, -0.049, 0.006, -0.006, *c, source="t")], path)  # fmt: skip
    return path


def test_imu_outage_option(tmp_path, truth, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "uncertainty", "--out", str(out), "--truth", str(truth), "--loops", "2", "--imu-outage", "failure:1.5"]) == 0
    legs = pd.read_csv(out / "truth_legs.csv")
    assert legs.imu_fraction.tolist() == pytest.approx([1.0, 0.5, 0.0, 0.0])
    assert "fails 1.5 legs into the bag" in (out / "straight.baglist").read_text()


@pytest.mark.parametrize("value, what", [("failure", "KIND:AT_LEG"), ("reboot:1", "kind must be one of"), ("failure:-2", "at_leg")])
def test_imu_outage_option_errors(tmp_path, truth, capsys, value, what):
    out = tmp_path / "sim"
    assert main(["simulate", "uncertainty", "--out", str(out), "--truth", str(truth), "--loops", "1", "--imu-outage", value]) == 1
    err = capsys.readouterr().err
    assert err.startswith("jou: error: --imu-outage: ") and err.count("\n") == 1
    assert what in err and not out.exists()


def test_imu_outage_only_for_uncertainty(tmp_path, capsys):
    assert main(["simulate", "sensors", "--out", str(tmp_path / "s"), "--imu-outage", "failure:1"]) == 1
    assert "--imu-outage: applies to 'jou simulate uncertainty' only" in capsys.readouterr().err
