"""End to end: simulate experiment 3 from a truth MODEL.yaml → extract_legs → group_statistics →
fit_model gives the truth back within sampling error, and the IMU state found on every leg is
the simulated one.

The truth is drawn in the test (seeded), not tuned to anything. To be plausible it contains
what every real measurement of the thesis's method contains: the lever-arm effect of taking
reflector 3 as the robot's position (§4.6.1; the published e_y reaches 0.18 m at vθ = 0.2), plus
a random odometry error. Its covariance is Σ(vθ) = L(vθ) L(vθ)ᵀ with L(vθ) = L0 + vθ L1: exactly
quadratic in vθ and positive semi-definite everywhere, as the model (4.59)–(4.62) requires.

Tolerances are statistical, from the truth itself: a group mean within 4 standard errors
sqrt(Σ_ii / n); a covariance entry within 4 · sqrt((Σ_ij² + Σ_ii Σ_jj) / (n − 1)) (the Wishart
variance of S_ij); a fitted coefficient within 4 of its standard errors, propagated exactly
through the linear least squares X = A⁺ B (4.58).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jou_lib.core.geometry import p, se2, se2_inv
from jou_lib.pipeline.extract import extract_legs
from jou_lib.pipeline.groups import group_statistics
from jou_lib.io.baglist import parse_baglist
from jou_lib.models.quadratic import COMPONENTS, QuadraticModel, SideFit, design_matrix, fit_model, fit_quadratic
from jou_lib.io.formats import write_model
from jou_lib.core.statistics import cov_to_vec
from jou_lib.io.setup import SIDES, default_setup, triplet_indices

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml
REFLECTORS_R = np.vstack([JACKAL.reference.triplet(s) for s in SIDES])  # reflectors 1-6


simulate = pytest.importorskip("jou_lib.simulate.uncertainty")

LOOPS = 16
IMU_FAULTS = 4  # the last loops of every trajectory: IMU not initialised
VTHETAS = (0.0, 0.1, -0.1, 0.2, -0.2)


def _arc(kappa: float, sigma: float) -> np.ndarray:
    th = kappa * sigma
    if abs(kappa) < 1e-12:
        return se2(sigma, 0.0, 0.0)
    return se2(np.sin(th) / kappa, (1 - np.cos(th)) / kappa, th)


def lever_arm_error(vx: float, vtheta: float) -> np.ndarray:
    """e = p(T_L⁻¹ A) of an error-free odometry (T_O = A, the base's arc) when the reference is
    the triplet frame (reflector 3, heading 2 → 1): T_L = X⁻¹ A X, X the triplet frame in R."""
    forward_vtheta = vtheta if vx > 0 else -vtheta
    side = "LEFT" if forward_vtheta >= 0 else "RIGHT"  # the Leica on the side the robot turns to
    r3 = REFLECTORS_R[triplet_indices(side)[2]]
    X = se2(r3[0], r3[1], 0.0)
    kappa = (vtheta + simulate.STEERING_BIAS_RAD_S) / vx
    A = _arc(kappa, np.sign(vx) * JACKAL.d0)
    T_L = se2_inv(X) @ A @ X
    return p(se2_inv(T_L) @ A)


def truth_model(rng: np.random.Generator) -> QuadraticModel:
    sd = np.array([3e-3, 5e-3, 4e-3])  # m, m, rad per 3 m: the thesis's order of magnitude
    sides = {}
    for sign in (1.0, -1.0):
        v = np.array([sign * vt for vt in VTHETAS])  # the commanded vθ of this side's groups
        lever = np.array([lever_arm_error(sign * 0.5, vt) for vt in v])
        X_mean, _ = fit_quadratic(v, lever)  # (3, 3): rows a, b, c
        X_mean = X_mean + rng.normal(0.0, 1.0, (3, 3)) * [[0.3, 0.3, 0.1], [0.05, 0.05, 0.02], [0.02, 0.01, 0.005]]
        L0 = np.tril(rng.normal(0.0, 0.4, (3, 3)) * sd[:, None], -1) + np.diag(sd * rng.uniform(0.7, 1.3, 3))
        L1 = rng.normal(0.0, 2.0, (3, 3)) * sd[:, None]
        X_cov = np.stack([cov_to_vec(L1 @ L1.T), cov_to_vec(L0 @ L1.T + L1 @ L0.T), cov_to_vec(L0 @ L0.T)])
        sides["forward" if sign > 0 else "backward"] = SideFit(np.hstack([X_mean, X_cov]), np.zeros(9))
    return QuadraticModel(d0=JACKAL.d0, **sides)


def _sampling_var(mean_cov: tuple[np.ndarray, np.ndarray], n: int) -> np.ndarray:
    """Variance of the 9 estimated components [µ̂, S (m1 … m6)] of one group of n legs."""
    _, S = mean_cov
    i, j = np.triu_indices(3)
    return np.concatenate([np.diag(S) / n, (S[i, j] ** 2 + S[i, i] * S[j, j]) / (n - 1)])


def test_simulate_extract_stats_fit_roundtrip(tmp_path):
    rng = np.random.default_rng(20240607)
    truth = truth_model(rng)
    truth_file = tmp_path / "truth_model.yaml"
    write_model(truth, truth_file, comment="random truth drawn by tests/test_roundtrip.py")
    sim = simulate.simulate_uncertainty(tmp_path / "sim", seed=7, truth=truth_file, loops=LOOPS, imu_faults=IMU_FAULTS)

    legs = extract_legs(sim.baglists)
    assert legs.attrs["skipped"] == []
    # the baglists name the side the simulator placed the Leica on, as the lever arm assumes
    for bl in map(parse_baglist, sim.baglists):
        fwd = legs[(legs.baglist == bl.path.name) & (legs.vx > 0)]["vtheta"].iloc[0]
        assert bl.side == ("LEFT" if fwd >= 0 else "RIGHT")

    # every simulated leg found, with its IMU state, loop and commands
    tl = pd.read_csv(sim.truth_legs)
    m = legs.merge(tl, left_on=["bag", "t_start_ns"], right_on=["bag", "leica_start_ns"], suffixes=("", "_truth"))
    assert len(m) == len(legs) == len(tl) == 5 * 2 * LOOPS
    assert (m["t_end_ns"] == m["leica_end_ns"]).all()
    assert (m["imu_ok"] == m["imu_ok_truth"]).all()
    assert (m["loop"] == m["loop_truth"]).all() and (m["direction"] == m["direction_truth"]).all()
    assert np.allclose(m["vx"], m["vx_truth"]) and np.allclose(m["vtheta"], m["vtheta_truth"])
    # and its error, up to the Leica's noise (≈ 16 µm per coordinate, ≈ 1e-4 rad in heading)
    for c in ("e_x", "e_y", "e_theta"):
        assert np.abs(m[c] - m[f"{c}_truth"]).max() < 2e-3

    groups, removals = group_statistics(legs)
    ok = [g for g in groups if g.imu_ok]
    assert len(ok) == 10 and len(groups) == 20
    assert {g.d0 for g in groups} == {JACKAL.d0}
    assert all(g.n + g.n_outliers == LOOPS - IMU_FAULTS for g in ok)
    assert (removals["reason"] == "outlier").sum() <= 1  # Gaussian legs: ≈ 1 % of groups lose one

    # each group against the truth distribution of its (vx, vθ)
    for g in ok:
        mu, S = truth.side(g.vx).mean_cov(g.vtheta)
        tol = 4 * np.sqrt(_sampling_var((mu, S), g.n))
        dev = np.abs(g.b_row - np.concatenate([mu, cov_to_vec(S)]))
        assert np.all(dev <= tol), (g.trajectory, g.vx, g.vtheta, dev / tol)

    # the fitted model against the truth coefficients
    fit = fit_model(groups)
    assert fit.d0 == truth.d0
    for side in ("forward", "backward"):
        rows = [g for g in ok if (g.vx >= 0) == (side == "forward")]
        v = np.array([g.vtheta for g in rows])
        var = np.array([_sampling_var(truth.side(g.vx).mean_cov(g.vtheta), g.n) for g in rows])  # (N, 9)
        P = np.linalg.pinv(design_matrix(v))  # X̂ = A⁺ B
        se = np.sqrt(P**2 @ var)  # (3, 9)
        X_fit = getattr(fit, side).coefficients
        X_true = getattr(truth, side).coefficients
        z = np.abs(X_fit - X_true) / se
        assert np.all(z <= 4), (side, {k: z[:, i].round(2).tolist() for i, k in enumerate(COMPONENTS)})
