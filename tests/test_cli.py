"""The `jou` command line: outputs, and user errors as one line with exit status 1 and no output file."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from jou_lib.cli import main
from jou_lib.models.quadratic import fit_model
from jou_lib.io.formats import read_model
from jou_lib.studies.published import PUBLISHED_STATISTICS
from jou_lib.io.formats import read_stats


def test_fit_writes_the_model(tmp_path, capsys):
    out = tmp_path / "MODEL.yaml"
    assert main(["fit", str(PUBLISHED_STATISTICS), "--out", str(out)]) == 0
    m = read_model(out)
    want = fit_model(read_stats(PUBLISHED_STATISTICS))
    np.testing.assert_array_equal(m.forward.coefficients, want.forward.coefficients)
    np.testing.assert_array_equal(m.backward.residuals, want.backward.residuals)
    assert "8 IMU-initialised groups of 14" in capsys.readouterr().out


def _bad_stats(tmp_path, edit):
    path = tmp_path / "STATS.csv"
    path.write_text(edit(PUBLISHED_STATISTICS.read_text()))
    return path


@pytest.mark.parametrize(
    "make, expect",
    [
        (lambda d: d / "missing.csv", "missing.csv: no such file"),
        (lambda d: _bad_stats(d, lambda t: t.replace("-0.0086", "-0.00.86")), "STATS.csv: row 1: could not convert"),
        (lambda d: _bad_stats(d, lambda t: "\n".join(ln for ln in t.splitlines() if "vtheta_+0.2" not in ln and "vtheta_+0.1" not in ln)),
         "STATS.csv: forward (vx >= 0): 2 distinct vtheta"),
    ],
)  # fmt: skip
def test_user_errors_are_one_line_exit_1_and_write_nothing(tmp_path, capsys, make, expect):
    out = tmp_path / "MODEL.yaml"
    assert main(["fit", str(make(tmp_path)), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("jou: error: ") and expect in err
    assert not out.exists() and not list(tmp_path.glob(".MODEL.yaml*"))


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["fit"])
    assert e.value.code == 2


def test_python_m_jou_lib_runs_the_cli(tmp_path):
    out = tmp_path / "m.yaml"
    r = subprocess.run([sys.executable, "-m", "jou_lib", "fit", str(PUBLISHED_STATISTICS), "--out", str(out)],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0 and out.exists(), r.stderr
    r = subprocess.run([sys.executable, "-m", "jou_lib", "fit", "nope.csv", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 1 and r.stderr == "jou: error: nope.csv: no such file\n"


def test_simulate_extract_stats_fit_chain(tmp_path, capsys):
    sim = tmp_path / "sim"
    assert main(["simulate", "uncertainty", "--out", str(sim), "--loops", "5", "--seed", "11"]) == 0
    baglists = sorted(str(p) for p in sim.glob("*.baglist"))
    assert len(baglists) == 5
    assert main(["extract", *baglists, "--out", str(tmp_path / "legs.csv")]) == 0
    assert main(["stats", str(tmp_path / "legs.csv"), "--out", str(tmp_path / "stats.csv")]) == 0
    assert (tmp_path / "stats.removed.csv").exists()
    assert main(["fit", str(tmp_path / "stats.csv"), "--out", str(tmp_path / "model.yaml")]) == 0
    groups = read_stats(tmp_path / "stats.csv")
    assert len(groups) == 14 and all(g.n + g.n_outliers == 5 for g in groups)
    out = capsys.readouterr().out
    assert "70 legs" in out and "14 groups" in out


def test_extract_errors_name_the_baglist_line(tmp_path, capsys):
    bl = tmp_path / "bad.baglist"
    bl.write_text('LEFT "t"\nmissing.bag 3\n')
    out = tmp_path / "legs.csv"
    assert main(["extract", str(bl), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bl}:2:" in err
    assert not out.exists()


def test_simulate_rejects_options_of_another_experiment(tmp_path, capsys):
    assert main(["simulate", "sensors", "--out", str(tmp_path / "s"), "--loops", "3"]) == 1
    assert "--loops: applies to 'jou simulate uncertainty' only" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_vive_writes_the_error_table(tmp_path, capsys):
    assert main(["simulate", "vive-leica", "--out", str(tmp_path / "vl"), "--seed", "4"]) == 0
    assert main(["vive", str(tmp_path / "vl"), "--out", str(tmp_path / "out")]) == 0
    import pandas as pd

    errors = pd.read_csv(tmp_path / "out" / "vive_errors.csv")
    assert len(errors) == 24 and errors["error"].max() < 0.2


def test_simulate_physics_mode_from_a_file(tmp_path, capsys):
    from jou_lib.models.physical import PhysicsParams
    from jou_lib.io.formats import write_physical_model

    params = tmp_path / "physical.yaml"
    write_physical_model(PhysicsParams(), params)
    sim = tmp_path / "sim"
    assert main(["simulate", "uncertainty", "--out", str(sim), "--physics", str(params), "--loops", "2"]) == 0
    assert (sim / "truth_checkpoints.csv").exists()
    assert main(["simulate", "uncertainty", "--out", str(tmp_path / "x"), "--physics", str(params), "--truth", "t.csv"]) == 1
    assert "give either --truth or --physics" in capsys.readouterr().err


def test_export_writes_one_file_per_topic(tmp_path, capsys):
    import pyarrow.parquet as pq

    from jou_lib.io.bags import read_topic

    bag = __import__("pathlib").Path(__file__).resolve().parents[1] / "data" / "real" / "husky_robot_localization_test1.bag"
    assert main(["export", str(bag), "--out", str(tmp_path / "pq")]) == 0
    files = sorted(p.name for p in (tmp_path / "pq").iterdir())
    assert files == ["fix.parquet", "husky_velocity_controller_odom.parquet", "imu_data.parquet"]
    back = pq.read_table(tmp_path / "pq" / "imu_data.parquet").to_pandas()
    want = read_topic(bag, "/imu/data")
    assert back["stamp_ns"].dtype == "int64" and np.array_equal(back["wz"], want["wz"])
    assert main(["export", str(bag), "--out", str(tmp_path / "csv"), "--format", "csv", "--topics", "/fix"]) == 0
    assert [p.name for p in (tmp_path / "csv").iterdir()] == ["fix.csv"]
    assert main(["export", str(bag), "--out", str(tmp_path / "x"), "--topics", "/nope"]) == 1
    assert "/nope" in capsys.readouterr().err and not (tmp_path / "x").exists() or not list((tmp_path / "x").iterdir())
