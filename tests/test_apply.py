"""``jou apply`` (jou_lib.pipeline.apply): corrected poses and covariances between 15 cm updates over a bag,
the IMU gate, every covariance PSD, and the command line."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.pipeline.apply import POSES_COLUMNS, apply_model
from jou_lib.io.formats import read_any_model
from jou_lib.cli import main
from jou_lib.models.quadratic import QuadraticModel, fit_model
from jou_lib.io.formats import read_model, write_model
from jou_lib.models.physical import PhysicalModel, PhysicsParams
from jou_lib.io.formats import write_physical_model
from jou_lib.studies.published import PUBLISHED_MODEL, PUBLISHED_STATISTICS
from jou_lib.simulate import simulate_uncertainty
from jou_lib.core.statistics import vec_to_cov
from jou_lib.io.formats import read_stats


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("apply")
    model = d / "refit.yaml"
    write_model(fit_model(read_stats(PUBLISHED_STATISTICS)), model)
    res = simulate_uncertainty(d / "sim", seed=2, truth=model, loops=2, imu_faults=1)
    return d, model, res


def _covs(df):
    return vec_to_cov(df[["c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta"]].to_numpy())


@pytest.mark.parametrize("scaling", ["linear", "compounded"])
@pytest.mark.parametrize("which", ["published", "physical"])
def test_every_covariance_is_psd_and_resets_every_15_cm(sim, scaling, which):
    d, _, res = sim
    model = read_model(PUBLISHED_MODEL) if which == "published" else PhysicalModel(PhysicsParams())
    bag = next(b for b in res.bags if b.name.startswith("vtheta_+0.2"))  # IMU ok, the published Σ is not PSD at 0.2
    df = apply_model(model, bag, d / f"poses_{which}_{scaling}.csv", scaling=scaling)
    assert list(df.columns) == list(POSES_COLUMNS) and df.attrs["imu_ok"] is True
    S = _covs(df)
    w = np.linalg.eigvalsh(S)
    assert w[:, 0].min() >= -1e-12 * w[:, -1].max()
    if which == "published" and scaling == "linear":
        assert df.attrs["n_projected"] > 0  # the published forward covariance is not PSD at vθ = 0.2
    # an update every 15 cm driven: Σ restarts from 0 after it
    upd = np.flatnonzero(df["update"].to_numpy())
    assert len(upd) > 30 and (df["since_update"].to_numpy()[upd] >= 0.15).all()
    assert (df["since_update"].to_numpy()[upd] < 0.15 + 0.02).all()  # 50 Hz at ≤ 0.5 m/s: ≤ 1 cm past
    nxt = upd[:-1] + 1
    assert np.all(np.trace(S[nxt], axis1=1, axis2=2) < np.trace(S[upd[:-1]], axis1=1, axis2=2))
    written = pd.read_csv(d / f"poses_{which}_{scaling}.csv")
    np.testing.assert_allclose(written[["x", "y", "theta"]].to_numpy(), df[["x", "y", "theta"]].to_numpy(), rtol=0, atol=0)


def test_imu_gate(sim):
    d, model, res = sim
    bad = [b for b in res.bags if b.name.endswith("_2.bag")][0]  # the last loop of each trajectory: IMU fault
    df = apply_model(model, bad)
    assert df.attrs["imu_ok"] is False and not df["applied"].any()
    np.testing.assert_allclose(_covs(df), 0.0)
    # the pose passes through: the corrected pose is the EKF's
    np.testing.assert_allclose(df[["x", "y"]].to_numpy(), df[["ekf_x", "ekf_y"]].to_numpy(), atol=1e-9)


def test_read_any_model(tmp_path):
    write_physical_model(PhysicsParams(), tmp_path / "p.yaml")
    assert isinstance(read_any_model(tmp_path / "p.yaml"), PhysicalModel)
    assert isinstance(read_any_model(PUBLISHED_MODEL), QuadraticModel)


def test_cli_apply_and_user_errors(sim, capsys):
    d, model, res = sim
    out = d / "cli.csv"
    assert main(["apply", str(model), str(res.bags[0]), "--out", str(out), "--scaling", "compounded"]) == 0
    assert "updates every 0.15 m" in capsys.readouterr().out and out.exists()
    for args, expect in (
        ([str(d / "nope.yaml"), str(res.bags[0])], "nope.yaml: no such file"),
        ([str(model), str(d / "nope.bag")], "nope.bag: no such file"),
        ([str(model), str(res.bags[0]), "--update-distance", "0"], "update distance"),
    ):
        target = d / "err.csv"
        assert main(["apply", *args, "--out", str(target)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("jou: error: ") and expect in err, err
        assert not target.exists()
