"""The model's variable and sides (issue 18, items 8 and 10): a quadratic in the curvature κ = vθ/vx fitted
to groups at two speeds, a vθ fit refused there, one-sided models in MODEL.yaml, and the physical model
from the command line.

Oracles: group statistics drawn from a known law in κ (Gaussian legs, fixed seed), whose least-squares
coefficients have a closed-form sampling covariance (the OLS sandwich with the groups' known sampling
variances: σ²/n for a mean, (Σ_aa Σ_bb + Σ_ab²)/(n − 1) for a covariance entry); the exact
reparametrisation κ = vθ/vx at one speed (the thesis's published statistics); legs simulated by the
physical model's own path integration (:func:`jou_lib.models.physical.simulate_leg_errors`) with known
parameters, recovered by ``jou fit --model physical`` within their standard errors."""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml

from jou_lib.cli import main
from jou_lib.core.statistics import GroupStats, cov_to_vec, mean_and_covariance, vec_to_cov
from jou_lib.errors import JouError
from jou_lib.io.formats import read_any_model, read_model, read_stats, write_model, write_stats
from jou_lib.models.physical import PhysicalModel, PhysicsParams, simulate_leg_errors
from jou_lib.models.quadratic import COMPONENTS, contribution, curvature, design_matrix, fit_model
from jou_lib.studies.published import PUBLISHED_STATISTICS

D0 = 0.5  # m
N_LEGS = 30
SPEEDS = {0.05: (-2.0, -1.0, 0.0, 1.0, 2.0), 0.1: (-1.0, -0.5, 0.0, 0.5, 1.0)}  # m/s: curvatures (1/m)
#: The known law per d0 in κ: rows a, b, c of Y = a κ² + b κ + c; columns e_x, e_y, e_θ, then Σ's entries.
SIGMA0 = np.array([[1.0e-6, 0.2e-6, 0.1e-6], [0.2e-6, 2.0e-6, 0.5e-6], [0.1e-6, 0.5e-6, 4.0e-6]])
SIGMA1 = np.array([[0.0, 0.2e-6, 0.0], [0.2e-6, 0.0, 0.5e-6], [0.0, 0.5e-6, 0.0]])
SIGMA2 = np.diag([0.5e-6, 2.0e-6, 3.0e-6])
X_TRUE = np.column_stack([
    np.array([[-2e-3, 1e-4, 2e-3], [1e-4, -4e-3, 5e-4], [2e-4, -1e-2, 1e-3]]).T,
    np.stack([cov_to_vec(SIGMA2), cov_to_vec(SIGMA1), cov_to_vec(SIGMA0)]),
])  # fmt: skip


def _law(k: float) -> tuple[np.ndarray, np.ndarray]:
    y = design_matrix([k])[0] @ X_TRUE
    return y[:3], vec_to_cov(y[3:])


def _groups(seed: int = 11, sign: float = 1.0) -> list[GroupStats]:
    rng = np.random.default_rng(seed)
    out = []
    for v, ks in SPEEDS.items():
        for k in ks:
            mu, S = _law(k)
            assert np.linalg.eigvalsh(S)[0] > 0
            m, C = mean_and_covariance(rng.multivariate_normal(mu, S, size=N_LEGS))
            out.append(GroupStats(f"v{v}", sign * v, k * sign * v, True, N_LEGS, 0, D0, *m, *cov_to_vec(C), source="law"))
    return out


def _standard_errors(groups: list[GroupStats]) -> np.ndarray:
    """The coefficients' sampling SD (3, 9) from the truth: OLS sandwich P diag(var_g) Pᵀ."""
    k = curvature([g.vx for g in groups], [g.vtheta for g in groups])
    P = np.linalg.pinv(design_matrix(k))
    se = np.empty((3, 9))
    for g_i, comp in enumerate(COMPONENTS):
        var = []
        for kk in k:
            mu, S = _law(kk)
            if g_i < 3:
                var.append(S[g_i, g_i] / N_LEGS)
            else:
                a, b = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)][g_i - 3]
                var.append((S[a, a] * S[b, b] + S[a, b] ** 2) / (N_LEGS - 1))
        se[:, g_i] = np.sqrt(np.diag(P @ np.diag(var) @ P.T))
    return se


def test_curvature_fit_recovers_the_known_law_at_two_speeds():
    groups = _groups()
    model = fit_model(groups, variable="curvature")
    assert model.variable == "curvature" and model.sides == ("forward",)
    z = (model.forward.coefficients - X_TRUE) / _standard_errors(groups)
    assert np.abs(z).max() < 4.0, np.round(z, 1)  # 27 coefficients, each within 4 of its sampling SD
    # evaluated at a message's κ = vθ/vx: the same per-metre contribution at both speeds for one κ
    slow = contribution(model, 0.05, 0.05 * 0.7, 1.0)
    fast = contribution(model, 0.1, 0.1 * 0.7, 1.0)
    np.testing.assert_allclose(slow, fast, rtol=1e-12)
    np.testing.assert_allclose(slow, design_matrix([0.7])[0] @ model.forward.coefficients / D0, rtol=1e-12)
    assert model.fitted_range(0.1) == (-2.0, 2.0)


def test_a_vtheta_fit_refuses_several_speeds_and_pooling_them_is_wrong():
    groups = _groups()
    with pytest.raises(JouError, match=r"forward \(vx >= 0\): the groups hold 2 speeds \(vx 0\.05, 0\.1 m/s\).*--variable curvature"):
        fit_model(groups)
    pooled = fit_model(groups, pool_speeds=True)
    curv = fit_model(groups, variable="curvature")
    j = COMPONENTS.index("e_theta")
    # the pooled parabola in vθ cannot follow two speeds' lines: its residual is far beyond the noise
    expected = sum(_law(g.vtheta / g.vx)[1][2, 2] / N_LEGS for g in groups)  # E[RSS] ≤ Σ var (N − 3 of N terms)
    assert curv.forward.residuals[j] < 3 * expected < pooled.forward.residuals[j] / 10
    # one speed per side is fine in vθ
    one = [g for g in groups if g.vx == 0.1]
    assert fit_model(one).forward is not None


def test_at_one_speed_curvature_is_a_reparametrisation_of_the_thesis_fit():
    groups = read_stats(PUBLISHED_STATISTICS)
    vt, kp = fit_model(groups), fit_model(groups, variable="curvature")
    for side, vx in (("forward", 0.5), ("backward", -0.5)):
        X, K = getattr(vt, side).coefficients, getattr(kp, side).coefficients
        # κ = vθ/vx: a_κ = a vx², b_κ = b vx, c_κ = c
        np.testing.assert_allclose(K, X * np.array([[vx**2], [vx], [1.0]]), rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(contribution(kp, vx, [0.1, -0.2], 1.0), contribution(vt, vx, [0.1, -0.2], 1.0), rtol=1e-9, atol=1e-15)


def test_curvature_needs_a_motion():
    groups = _groups() + [GroupStats("spot", 0.0, 0.5, True, 10, 0, D0, 0, 0, 0, 1e-6, 0, 0, 1e-6, 0, 1e-6)]
    with pytest.raises(JouError, match="vx = 0"):
        fit_model(groups, variable="curvature")


def test_one_sided_and_curvature_model_files(tmp_path):
    model = fit_model(_groups(), variable="curvature")
    write_model(model, tmp_path / "m.yaml")
    text = (tmp_path / "m.yaml").read_text()
    doc = yaml.safe_load(text)
    assert doc["variable"] == "curvature" and doc["sides"] == ["forward"] and "backward" not in doc
    assert "no backward side" in text and "kappa = vtheta/vx" in text
    assert len(doc["forward"]["vx"]) == len(doc["forward"]["vtheta"]) == 10
    back = read_model(tmp_path / "m.yaml")
    assert back.variable == "curvature" and back.backward is None and back.sides == ("forward",)
    np.testing.assert_array_equal(back.forward.coefficients, model.forward.coefficients)
    assert back.fitted_range(0.05) == model.fitted_range(0.05) == (-2.0, 2.0)
    assert isinstance(read_any_model(tmp_path / "m.yaml"), type(model))
    # the thesis's kind of file keeps its keys: no variable, sides or vx
    thesis = yaml.safe_load(_write(tmp_path / "t.yaml", fit_model(read_stats(PUBLISHED_STATISTICS))))
    assert list(thesis) == ["d0", "forward", "backward"] and "vx" not in thesis["forward"]
    # a vθ model at another speed records it: the speed commands are mapped to
    slow = fit_model([g for g in _groups() if g.vx == 0.1])
    again = read_model(_path(tmp_path / "s.yaml", slow))
    assert again.speed(0.1) == pytest.approx(0.1) and again.variable == "vtheta"


def _write(path, model):
    write_model(model, path)
    return path.read_text()


def _path(path, model):
    write_model(model, path)
    return path


@pytest.mark.parametrize(
    "edit, expect",
    [
        (lambda d: d.pop("sides"), "backward: missing"),  # a lost section is not a one-sided model
        (lambda d: d.update(sides=["forward", "backward"]), "backward: missing"),
        (lambda d: d.update(backward=d["forward"]), "backward: given, but 'sides' lists only forward"),
        (lambda d: d.update(sides=["sideways"]), "sides: expected a list"),
        (lambda d: d.update(sides=[]), "sides: expected a list"),
        (lambda d: d.update(variable="speed"), "variable: expected vtheta or curvature"),
        (lambda d: d["forward"].update(vx=[0.1]), "forward.vx: 1 values for 10 vtheta"),
        (lambda d: d["forward"].update(vx=[-0.1] * 10), "forward.vx: -0.1 m/s on the forward side"),
        (lambda d: d["forward"].update(vx=[0.0] * 10), "forward.vx: 0 m/s on the forward side; expected > 0"),
    ],
)
def test_model_file_errors(tmp_path, edit, expect):
    write_model(fit_model(_groups(), variable="curvature"), tmp_path / "m.yaml")
    doc = yaml.safe_load((tmp_path / "m.yaml").read_text())
    edit(doc)
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(JouError, match=re.escape(expect)):
        read_model(tmp_path / "m.yaml")


def test_cli_fit_variable_and_one_side(tmp_path, capsys):
    stats = tmp_path / "STATS.csv"
    write_stats(_groups(), stats)
    assert main(["fit", str(stats), "--out", str(tmp_path / "v.yaml")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "2 speeds (vx 0.05, 0.1 m/s)" in err and "--variable curvature" in err
    assert not (tmp_path / "v.yaml").exists()
    assert main(["fit", str(stats), "--out", str(tmp_path / "k.yaml"), "--variable", "curvature"]) == 0
    out, err = capsys.readouterr()
    assert "quadratic in curvature, forward" in out and "the model has the forward side only" in err
    assert read_model(tmp_path / "k.yaml").variable == "curvature"
    # a side with 1-2 distinct values is still refused, as is a file where no side can be fitted
    write_stats([g for g in _groups() if g.vx == 0.1 and g.vtheta >= 0], stats)
    assert main(["fit", str(stats), "--out", str(tmp_path / "x.yaml")]) == 0  # 3 distinct vθ forward
    write_stats([g for g in _groups() if g.vx == 0.1 and g.vtheta > 0], stats)
    assert main(["fit", str(stats), "--out", str(tmp_path / "x.yaml")]) == 1
    assert "forward (vx >= 0): 2 distinct vtheta" in capsys.readouterr().err
    write_stats(_groups(sign=-1.0)[:2] + [g for g in _groups() if g.vx == 0.1], stats)
    assert main(["fit", str(stats), "--out", str(tmp_path / "x.yaml")]) == 1
    assert "backward (vx < 0): 2 distinct vtheta" in capsys.readouterr().err
    assert main(["fit", str(stats), "--out", str(tmp_path / "x.yaml"), "--lever", "common"]) == 1
    assert "--lever: applies to --model physical only" in capsys.readouterr().err


# --- the physical model from the command line ----------------------------------------------------

TRUTH = PhysicsParams(lever_left=(0.04, -0.02), lever_right=(0.04, -0.02), scale=0.02, drift=0.004, turn_bias=0.005,
                      q_long=4e-6, q_lat=1e-6, q_theta=4e-5)  # fmt: skip
POSE_SETUP = {"name": "mocap", "topics": {"odom_filtered": "/odom"}, "reference": {"kind": "pose", "topic": "/mocap"},
              "legs": {"split": "distance", "length": D0},
              "groups": {"by": "measured", "vx_edges": [0.02, 0.075, 0.15], "vtheta_edges": [-1, 1]}}  # fmt: skip


def _physical_groups(seed: int = 3, n: int = 40) -> list[GroupStats]:
    """Legs of the physical model at two speeds, forward only (a robot that never reverses)."""
    rng = np.random.default_rng(seed)
    out = []
    for v, ks in SPEEDS.items():
        for k in ks[1:-1] if v == 0.05 else ks:
            e, _ = simulate_leg_errors(TRUTH, np.full(n, v), np.full(n, k * v), D0, "LEFT", rng, n_steps=100)
            m, C = mean_and_covariance(e)
            out.append(GroupStats(f"v{v}", v, k * v, True, n, 0, D0, *m, *cov_to_vec(C), source="physics"))
    return out


def test_cli_fit_physical_recovers_known_parameters(tmp_path, capsys):
    stats, setup = tmp_path / "STATS.csv", tmp_path / "mocap.yaml"
    write_stats(_physical_groups(), stats)
    setup.write_text(yaml.safe_dump(POSE_SETUP))
    out = tmp_path / "P.yaml"
    assert main(["fit", "--model", "physical", str(stats), "--out", str(out), "--setup", str(setup)]) == 0
    text, err = capsys.readouterr()
    assert "lever common" in text and "forward only" in err
    doc = yaml.safe_load(out.read_text())
    assert doc["kind"] == "physical" and doc["sides"] == ["forward"] and doc["fit"]["lever"] == "common"
    assert doc["lever_left"] == doc["lever_right"]  # one reference frame for every group
    truth = {"lever_x": TRUTH.lever_left[0], "lever_y": TRUTH.lever_left[1], "scale": TRUTH.scale, "drift": TRUTH.drift,
             "turn_bias": TRUTH.turn_bias, "q_long": TRUTH.q_long, "q_lat": TRUTH.q_lat, "q_theta": TRUTH.q_theta}  # fmt: skip
    est = {"lever_x": doc["lever_left"][0], "lever_y": doc["lever_left"][1]} | {k: doc[k] for k in list(truth)[2:]}
    for k, v in truth.items():
        se = doc["stderr"][k]
        assert se > 0 and abs(est[k] - v) < 4 * se, (k, est[k], v, se)
    model = read_any_model(out)
    assert isinstance(model, PhysicalModel) and model.sides == ("forward",) and model.d0 == D0
    # the thesis's setup (triplets): mirrored lever arms by default
    assert main(["fit", "--model", "physical", str(stats), "--out", str(tmp_path / "M.yaml")]) == 0
    assert yaml.safe_load((tmp_path / "M.yaml").read_text())["fit"]["lever"] == "mirrored"
    capsys.readouterr()
    assert main(["fit", "--model", "physical", str(stats), "--out", str(tmp_path / "x.yaml"), "--variable", "curvature"]) == 1
    assert "--variable: applies to the quadratic model only" in capsys.readouterr().err
    write_stats(_physical_groups()[:2], stats)
    assert main(["fit", "--model", "physical", str(stats), "--out", str(tmp_path / "x.yaml")]) == 1
    assert "at least 3 needed" in capsys.readouterr().err and not (tmp_path / "x.yaml").exists()


def test_simulate_refuses_a_one_sided_truth(tmp_path, capsys):
    """The simulator drives the thesis's trajectories both ways: a forward-only truth is a one-line refusal."""
    write_model(fit_model(_groups(), variable="curvature"), tmp_path / "one.yaml")
    assert main(["simulate", "uncertainty", "--truth", str(tmp_path / "one.yaml"), "--out", str(tmp_path / "sim")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the model has the forward side only" in err and not (tmp_path / "sim").exists()
