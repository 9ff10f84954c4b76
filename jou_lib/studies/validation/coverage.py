"""How often the intervals contain a known truth over simulated experiments: the true group
statistics and coefficients of a truth, legs drawn from it, the coverage of the quadratic's and the
physical model's intervals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import stats as _sps

from ...models.accumulator import nearest_psd
from ...models.quadratic import COMPONENTS, SIDES, THESIS_D0_M, design_matrix, fit_quadratic, side_of
from ...models.physical import PhysicsParams, fit_physical_model, predict, side_of_group, simulate_leg_errors
from ...core.statistics import COV_KEYS, GroupStats, cov_to_vec, mean_and_covariance
from ._common import _E, _side_groups
from .intervals import (
    TERMS, bootstrap_intervals, coefficient_intervals, fitted_value_intervals, parametric_bootstrap_intervals,
)  # fmt: skip
from .rates import _wilson, clustered_rate

__all__ = ["model_groups", "draw_groups", "true_coefficients", "coverage_study", "physical_coverage"]


def _design_rows(design, n: int):
    """(trajectory, vx, vθ, n) of the groups to draw: the five simulated trajectories (forward vθ,
    backward −vθ) with n legs each, or the IMU-initialised groups of ``design`` with their own n."""
    from ...simulate.uncertainty import MODEL_TRAJECTORIES

    if design is None:
        return [(name, vx, v, n) for name, vt in MODEL_TRAJECTORIES for vx, v in ((0.5, vt), (-0.5, -vt))]
    return [(g.trajectory, g.vx, g.vtheta, g.n) for g in design if g.imu_ok]


def model_groups(truth, n: int, d0: float = THESIS_D0_M, design: Sequence[GroupStats] | None = None) -> list[GroupStats]:
    """The true group statistics of the five simulated trajectories (forward vθ, backward −vθ).

    ``truth``: a :class:`QuadraticModel` (mean and covariance at vθ per d0, the covariance made PSD
    as the simulator draws it) or :class:`PhysicsParams` (:func:`jou_lib.models.physical.predict`).
    ``design``: instead of the five trajectories with ``n`` legs each, the IMU-initialised groups
    of these statistics (their trajectory, vx, vθ and n), e.g. the thesis's published design.
    """
    out = []
    for name, vx, v, k in _design_rows(design, n):
        if isinstance(truth, PhysicsParams):
            mu, S = predict(truth, vx, v, d0, side_of_group(vx, v))
        else:
            mu, S = truth.side(vx).mean_cov(v)
            mu, S = np.asarray(mu) * d0 / truth.d0, nearest_psd(np.asarray(S)) * d0 / truth.d0
        out.append(GroupStats(name, vx, v, True, k, 0, d0, *mu, *cov_to_vec(S), source="truth"))
    return out


def draw_groups(truth, n: int, rng: np.random.Generator, d0: float = THESIS_D0_M,
                design: Sequence[GroupStats] | None = None) -> tuple[list[GroupStats], pd.DataFrame]:  # fmt: skip
    """Legs of the five trajectories drawn from a truth, without bags, and their group statistics.

    A :class:`QuadraticModel` truth: Gaussian legs, as the simulator draws them; a
    :class:`PhysicsParams` truth: :func:`jou_lib.models.physical.simulate_leg_errors` (the simulator's
    physics, without the Leica's noise). ``design``: as :func:`model_groups`.
    """
    groups, legs = _draw(truth, n, rng, d0, design)
    rows = [pd.DataFrame({"trajectory": traj, "vx": vx, "vtheta": vt, "imu_ok": ok, "e_x": E[:, 0], "e_y": E[:, 1], "e_theta": E[:, 2],
                          "distance": d0}) for (traj, vx, vt, ok), E in legs]  # fmt: skip
    return groups, pd.concat(rows, ignore_index=True)


def _draw(truth, n: int, rng: np.random.Generator, d0: float, design) -> tuple[list[GroupStats], list[tuple[tuple, NDArray]]]:
    """:func:`draw_groups` with each group's legs as ((trajectory, vx, vθ, imu_ok), errors (n, 3)): a
    coverage study's replicates need no table."""
    legs, groups = [], []
    truths = model_groups(truth, n, d0, design)
    if isinstance(truth, PhysicsParams):  # every group in one call, drawn as one call per group
        sizes = [g.n for g in truths]
        vx, vtheta = (np.repeat([getattr(g, c) for g in truths], sizes) for c in ("vx", "vtheta"))
        side = np.repeat([side_of_group(g.vx, g.vtheta) for g in truths], sizes)
        E_all, _ = simulate_leg_errors(truth, vx, vtheta, d0, side, rng, blocks=sizes)
        ends = np.cumsum(sizes)
    for i, g in enumerate(truths):
        n = g.n
        if isinstance(truth, PhysicsParams):
            E = E_all[ends[i] - n:ends[i]]
        else:
            L = np.linalg.cholesky(g.cov + 1e-18 * np.eye(3))
            E = g.mean + rng.standard_normal((n, 3)) @ L.T
        mu, S = mean_and_covariance(E)
        groups.append(replace(g, **dict(zip(_E, mu)), **dict(zip(COV_KEYS, cov_to_vec(S))), source="drawn"))
        legs.append(((g.trajectory, g.vx, g.vtheta, True), E))
    return groups, legs


def true_coefficients(truth, d0: float = THESIS_D0_M, design: Sequence[GroupStats] | None = None) -> dict:
    """The coefficients X (3 × 9) per side that a fit to infinitely many legs of the five simulated
    trajectories (or of ``design``'s groups) would give: the least-squares fit of the true group
    statistics (the truth itself for a quadratic truth; its projection on the parabolas at the
    design's vθ for a physical one)."""
    tg = model_groups(truth, 10, d0, design)
    out = {}
    for side in SIDES:
        used = _side_groups(tg, side)
        out[side], _ = fit_quadratic([g.vtheta for g in used], np.array([g.b_row for g in used]))
    return out


def _true_values(truth, design, d0) -> dict:
    """(side, component, vθ) → the truth's value per d0 at the design's groups."""
    out = {}
    for g in model_groups(truth, 10, d0, design):
        for comp, val in zip(COMPONENTS, g.b_row):
            out[(side_of(g.vx), comp, round(float(g.vtheta), 9))] = float(val)
    return out


def coverage_study(
    truth,
    n_legs: int = 40,
    reps: int = 200,
    seed: int = 0,
    n_boot: int = 300,
    level: float = 0.95,
    methods: Sequence[str] = ("sampling", "ols", "bootstrap"),
    design: Sequence[GroupStats] | None = None,
    target: str = "coefficients",
    return_hits: bool = False,
):
    """How often the intervals contain the truth, over ``reps`` simulated experiments.

    Each replicate draws legs per group from ``truth`` (:func:`draw_groups`: ``n_legs`` per group of
    the five simulated trajectories, or ``design``'s groups with their own n), fits, and checks every
    interval of every method:

    * ``target='coefficients'``: the 54 intervals (2 sides × 9 components × a, b, c) against the
      true coefficients — the least-squares fit of the true group statistics at the design's vθ
      (:func:`true_coefficients`): the truth itself for a quadratic truth, its projection on the
      parabolas otherwise, which is the estimator's own expectation (so this target cannot show a
      misfit of the parabola);
    * ``target='values'``: the intervals of the fitted values at the design's vθ
      (:func:`fitted_value_intervals`; bootstrap: percentiles of the refitted values) against the
      truth's own values there — for a truth that is not a parabola, what a user of the model needs.

    The intervals of one replicate share its draws, so the rate's interval clusters by replicate
    (:func:`clustered_rate`); the Wilson interval that treats all intervals as independent is given
    for comparison.

    Returns
    -------
    DataFrame (and, with ``return_hits``, {method: hits (reps, intervals)})
        Per method: replicates (the independent simulated experiments), intervals, covered, rate,
        rate_lo, rate_hi (clustered), design_effect, rate_lo_independent, rate_hi_independent, the
        rate per term (coefficients) and over the mean and the covariance components.
    """
    if target not in ("coefficients", "values"):
        raise ValueError(f"target must be 'coefficients' or 'values', got {target!r}")
    rng = np.random.default_rng(seed)
    d0 = THESIS_D0_M
    if target == "coefficients":
        X_true = true_coefficients(truth, d0, design)
        truth_vec = np.concatenate([X_true[s].T.reshape(-1) for s in SIDES])  # side, component, term order
    else:
        tv = _true_values(truth, design, d0)
    hits = {m: [] for m in methods}
    comp_of = None
    for r in range(reps):
        groups, legs = _draw(truth, n_legs, rng, d0, design)
        for m in methods:
            if target == "coefficients":
                if m == "bootstrap":
                    df = bootstrap_intervals(legs, n_boot=n_boot, seed=int(rng.integers(2**31)), level=level)
                elif m == "parametric":
                    df = parametric_bootstrap_intervals(groups, n_boot=n_boot, seed=int(rng.integers(2**31)), level=level)
                else:
                    df = coefficient_intervals(groups, m, level)
                t = truth_vec
            else:
                df = _value_intervals(groups, legs, m, level, n_boot, rng)
                t = np.array([tv[(row.side, row.component, round(row.vtheta, 9))] for row in df.itertuples()])
            comp_of = df["component"].to_numpy()
            term_of = df["term"].to_numpy() if "term" in df else None
            hits[m].append((df["lower"].to_numpy() <= t) & (t <= df["upper"].to_numpy()))
    rows = []
    is_mean = np.isin(comp_of, _E)
    for m in methods:
        H = np.array(hits[m])
        cl = clustered_rate(H, level)
        row = {"method": m, "replicates": cl["replicates"], "intervals": H.size, "covered": int(H.sum()), "rate": cl["rate"], "rate_lo": cl["lo"],
               "rate_hi": cl["hi"], "design_effect": cl["design_effect"], "rate_lo_independent": cl["lo_independent"],
               "rate_hi_independent": cl["hi_independent"]}  # fmt: skip
        if term_of is not None:
            row.update({f"rate_{t}": float(H[:, term_of == t].mean()) for t in TERMS})
        row.update({"rate_mean_components": float(H[:, is_mean].mean()), "rate_cov_components": float(H[:, ~is_mean].mean())})
        rows.append(row)
    out = pd.DataFrame(rows)
    return (out, {m: np.array(h) for m, h in hits.items()}) if return_hits else out


def _value_intervals(groups, legs, method, level, n_boot, rng) -> pd.DataFrame:
    """Intervals of the fitted values at the groups' vθ by one method (bootstrap: percentiles)."""
    if method in ("sampling", "ols"):
        return fitted_value_intervals(groups, method, level)
    if method != "bootstrap":
        raise ValueError(f"target 'values': method must be 'sampling', 'ols' or 'bootstrap', got {method!r}")
    est = fitted_value_intervals(groups, "sampling", level)
    _, draws = bootstrap_intervals(legs, n_boot=n_boot, seed=int(rng.integers(2**31)), level=level, return_draws=True)
    lo, hi = 50 * (1 - level), 50 * (1 + level)
    out = est.copy()
    for side in SIDES:
        sel = (out["side"] == side).to_numpy()
        v = out.loc[sel, "vtheta"].to_numpy()
        comp = out.loc[sel, "component"].to_numpy()
        D = np.einsum("kt,bti->bki", design_matrix(v), draws[side])  # (B, k, 9)
        idx = np.array([COMPONENTS.index(c) for c in comp])
        vals = D[:, np.arange(len(v)), idx]
        ql, qh = np.percentile(vals, [lo, hi], axis=0)
        out.loc[sel, "lower"], out.loc[sel, "upper"], out.loc[sel, "se"] = ql, qh, vals.std(axis=0, ddof=1)
    out["method"] = "bootstrap"
    return out


def physical_coverage(
    params: PhysicsParams, n_legs: int = 40, reps: int = 100, seed: int = 0, level: float = 0.95, lever: str = "mirrored",
    design: Sequence[GroupStats] | None = None, return_hits: bool = False,
):  # fmt: skip
    """Coverage of the physical model's parameter intervals (estimate ± z·se) over simulated experiments.

    Legs from :func:`jou_lib.models.physical.simulate_leg_errors` (the simulator's physics) for the five
    trajectories (or ``design``'s groups, :func:`draw_groups`); per parameter: the truth, the mean
    estimate, its spread, the mean stated standard error and the fraction of intervals containing the
    truth, with its Wilson interval (one interval per parameter and replicate: independent). With
    ``return_hits``: also the hits (reps, parameters), whose pooled rate is correlated within a
    replicate (:func:`clustered_rate`).
    """
    rng = np.random.default_rng(seed)
    truth = {"lever_x": params.lever_left[0], "lever_y": params.lever_left[1],
             "lever_left_x": params.lever_left[0], "lever_left_y": params.lever_left[1],
             "lever_right_x": params.lever_right[0], "lever_right_y": params.lever_right[1],
             "scale": params.scale, "drift": params.drift, "turn_bias": params.turn_bias,
             "q_long": params.q_long, "q_lat": params.q_lat, "q_theta": params.q_theta}  # fmt: skip
    z = _sps.norm.ppf(0.5 + level / 2)
    est, se = [], []
    for _ in range(reps):
        groups, _ = _draw(params, n_legs, rng, THESIS_D0_M, design)
        f = fit_physical_model(groups, lever=lever)
        est.append(f.estimate)
        se.append(f.stderr)
    E, S = pd.DataFrame(est), pd.DataFrame(se)
    rows, H = [], []
    for k in E.columns:
        t = truth[k]
        cov = ((E[k] - z * S[k] <= t) & (t <= E[k] + z * S[k])).to_numpy()
        H.append(cov)
        lo, hi = _wilson(int(cov.sum()), len(cov), level)
        rows.append({"parameter": k, "truth": t, "mean": E[k].mean(), "sd": E[k].std(ddof=1), "mean_se": S[k].mean(),
                     "rate": cov.mean(), "rate_lo": lo, "rate_hi": hi})  # fmt: skip
    out = pd.DataFrame(rows)
    return (out, np.array(H).T) if return_hits else out
