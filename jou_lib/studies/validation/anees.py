"""Consistency: the NEES of held-out errors, its χ² bounds, the §7 accumulator run over tracks, and
both models judged on simulated truths.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats as _sps

from ...models.accumulator import UncertaintyAccumulator
from ...errors import JouError
from ...core.geometry import p, se2, se2_inv
from ...models.physical import PhysicsParams, adjoint, fit_physical_model
from ...pipeline.pose_tracks import CheckpointTrack
from ...core.statistics import COV_KEYS, cov_to_vec, vec_to_cov
from .rates import _wilson
from .tracks import checkpoint_groups, quadratic_tracks, simulate_tracks, tracks_legs

__all__ = ["nees", "anees_bounds", "consistency", "fair_consistency", "accumulate_tracks", "consistency_table"]


# --- 4./5. consistency: NEES ---------------------------------------------------------------------


def nees(r: ArrayLike, S: ArrayLike) -> NDArray[np.float64]:
    """Normalised estimation error squared ``rᵀ Σ⁻¹ r`` of errors (n, 3) with covariances (n, 3, 3)."""
    r = np.asarray(r, dtype=float)
    S = np.asarray(S, dtype=float)
    return np.einsum("ni,ni->n", r, np.linalg.solve(S, r[..., None])[..., 0])


def anees_bounds(n: int, dim: int = 3, level: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds of the average NEES of n consistent errors: χ²(n·dim) quantiles / n."""
    a = (1 - level) / 2
    return float(_sps.chi2.ppf(a, n * dim) / n), float(_sps.chi2.ppf(1 - a, n * dim) / n)


def consistency(r: ArrayLike, S: ArrayLike, level: float = 0.95) -> dict:
    """Average NEES with its χ² bounds, and the fraction of errors inside their ``level`` region.

    Also per component (``nees_x``, ``nees_y``, ``nees_theta``: the mean of r_i²/Σ_ii, 1 when
    consistent, bounds ``nees1_lo``/``nees1_hi`` from χ²(n)/n): an average NEES near 3 can hide a
    covariance of the wrong shape, too large in one direction and too small in another. A covariance
    that is not positive definite gives the error an infinite NEES (outside every region); ``not_pd``
    counts them.
    """
    r = np.asarray(r, dtype=float)
    S = np.asarray(S, dtype=float)
    ok = np.linalg.eigvalsh(S)[:, 0] > 0  # a covariance that is not positive definite has no NEES: ∞
    e = np.full(len(r), math.inf)
    e[ok] = nees(r[ok], S[ok])
    n = len(e)
    lo, hi = anees_bounds(n, 3, level)
    lo1, hi1 = anees_bounds(n, 1, level)
    inside = e <= _sps.chi2.ppf(level, 3)
    clo, chi = _wilson(int(inside.sum()), n, 0.95)
    per = (r**2 / np.diagonal(S, axis1=1, axis2=2)).mean(axis=0)
    return {"n": n, "anees": float(e.mean()), "anees_lo": lo, "anees_hi": hi,
            "anees_ok": bool(lo <= e.mean() <= hi), "coverage": float(inside.mean()), "coverage_lo": clo,
            "coverage_hi": chi, "nees_x": float(per[0]), "nees_y": float(per[1]), "nees_theta": float(per[2]),
            "nees1_lo": lo1, "nees1_hi": hi1, "not_pd": int((~ok).sum())}  # fmt: skip


def accumulate_tracks(model, tracks: Sequence[CheckpointTrack], scaling: str = "linear") -> pd.DataFrame:
    """Run the §7 accumulator over each track from its start and compare it with the reference.

    The leg start plays the SLAM update (Σ = 0 there). At each checkpoint the residual is
    ``r = p(T_L⁻¹ T̂)`` with T̂ the accumulator's corrected pose and Σ its covariance; for a physical
    model, whose corrected pose is the robot's, the reference frame's motion is predicted as
    ``G⁻¹ T̂ G`` (G its lever arm on the track's side) and ``Σ_r = Ad(G⁻¹) Σ Ad(G⁻¹)ᵀ``.

    Returns
    -------
    DataFrame
        One row per (track, checkpoint): trajectory, side, vx, vtheta, loop, checkpoint (its index
        from 1; the last is the leg end), distance, r_x, r_y, r_theta, the six Σ entries ``s_*``,
        nees.
    """
    physics = getattr(model, "params", None)
    rows = []
    for tr in tracks:
        acc = UncertaintyAccumulator(model, scaling=scaling)
        poses = p(tr.T_odo)
        want = {int(i): c for c, i in enumerate(tr.index)}
        res = {}
        for i, pose in enumerate(poses):
            acc.advance(pose, tr.vx, tr.vtheta, tr.imu_ok)
            if i in want:
                res[want[i]] = (acc.pose, acc.cov.copy())
        for c in range(len(tr.index)):
            pose, S = res[c]
            T_hat = se2(*pose)
            if physics is not None:
                lv = physics.lever(tr.side)
                G = se2(lv[0], lv[1], 0.0)
                T_hat = se2_inv(G) @ T_hat @ G
                J = adjoint(se2_inv(G))
                S = J @ S @ J.T
            r = p(se2_inv(tr.T_ref[c]) @ T_hat)
            rows.append({"trajectory": tr.trajectory, "side": tr.side, "vx": tr.vx, "vtheta": tr.vtheta,
                         "loop": tr.loop, "checkpoint": c + 1, "distance": float(tr.distance[c]),
                         "r_x": r[0], "r_y": r[1], "r_theta": r[2],
                         **{f"s_{k[2:]}": v for k, v in zip(COV_KEYS, cov_to_vec(S))},
                         "nees": float(nees(r[None], S[None])[0]) if np.linalg.eigvalsh(S)[0] > 0 else math.inf})  # fmt: skip
    return pd.DataFrame(rows)


def consistency_table(models: dict, tracks: Sequence[CheckpointTrack], scalings: Sequence[str] = ("linear", "compounded"),
                      level: float = 0.95, return_residuals: bool = False):  # fmt: skip
    """Consistency of each (model, scaling) on held-out tracks, per checkpoint distance.

    Returns one row per (model, scaling, checkpoint): the median distance, n, the average NEES with
    its χ² bounds and whether it lies inside them, and the fraction of legs inside the ``level``
    region with its Wilson interval. With ``return_residuals``: ``(table, residuals)``, the
    per-checkpoint rows of :func:`accumulate_tracks` with the model and scaling.
    """
    rows, parts = [], []
    for name, model in models.items():
        for sc in scalings:
            res = accumulate_tracks(model, tracks, sc)
            res.insert(0, "scaling", sc)
            res.insert(0, "model", name)
            parts.append(res)
            for c, sub in res.groupby("checkpoint"):
                r = sub[["r_x", "r_y", "r_theta"]].to_numpy()
                S = vec_to_cov(sub[[f"s_{k[2:]}" for k in COV_KEYS]].to_numpy())
                rows.append({"model": name, "scaling": sc, "checkpoint": int(c), "distance": float(sub["distance"].median()),
                             **consistency(r, S, level)})  # fmt: skip
    df = pd.DataFrame(rows)
    return (df, pd.concat(parts, ignore_index=True)) if return_residuals else df


def fair_consistency(truth, seed: int, loops: int = 30, train_loops: int = 20, n_steps: int = 300,
                     checkpoints: Sequence[float] = (1.0, 2.0), tracks: Sequence[CheckpointTrack] | None = None) -> dict:  # fmt: skip
    """Both models fitted to the first ``train_loops`` loops of a simulated truth and judged on the rest.

    ``truth``: :class:`PhysicsParams` (tracks from :func:`simulate_tracks`) or a quadratic model
    (:func:`quadratic_tracks`); or pass ``tracks`` (e.g. from bags, :func:`extract_tracks`). The
    quadratic model is fitted to the training legs' group statistics (4.58), the physical model to
    them and to the covariances at the intermediate checkpoints (readout free), as in notebook 05; both
    are run in the §7 accumulator over every held-out leg with both scalings
    (:func:`consistency_table`).

    Returns
    -------
    dict
        ``table`` (:func:`consistency_table` with a ``seed`` column), ``quadratic``, ``physical``
        (the fits), ``groups`` (training statistics), ``train``, ``test`` (tracks).
    """
    from ...pipeline.groups import group_statistics
    from ...models.quadratic import fit_model

    rng = np.random.default_rng(seed)
    if tracks is None:
        make = simulate_tracks if isinstance(truth, PhysicsParams) else quadratic_tracks
        tracks = make(truth, loops, rng, checkpoints=checkpoints, n_steps=n_steps)
    train = [t for t in tracks if t.loop <= train_loops]
    test = [t for t in tracks if t.loop > train_loops]
    if not train or not test:
        raise JouError("fair_consistency", f"loops 1 … {train_loops} fit and the rest are held out: one of the two is empty")
    groups, _ = group_statistics(tracks_legs(train), outlier_alpha=None)
    quad = fit_model(groups)
    phys = fit_physical_model(groups, readout=True, cov_groups=checkpoint_groups(train))
    table = consistency_table({"quadratic": quad, "physical": phys}, test)
    table.insert(0, "seed", int(seed))
    return {"table": table, "quadratic": quad, "physical": phys, "groups": groups, "train": train, "test": test}
