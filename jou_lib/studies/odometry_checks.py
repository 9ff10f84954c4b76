"""Checks of odometries against a reference, leg by leg: the raw against the fused odometry, and the
known error law of an odometry derived from its own ground truth.

* :func:`compare_odometries` — the thesis's experiment-1 question (§6.2: do the encoders keep
  distance and the IMU heading?) asked against a ground truth: per velocity group, the mean, spread
  and RMS of the leg errors of the raw odometry (``raw_e_*``) and of the fused one (``e_*``) on the
  **same legs** (no outlier removal, which would pick different legs for each).
* :func:`fit_heading_law` — a derived odometry whose heading increments are ``g·Δθ_ref − c`` per
  step (the CMU Plaza2 file, ``data/README.md``) has the leg heading error
  ``e_θ = (g − 1)·Δθ_ref − c·n`` (n steps in the leg) exactly: a least-squares fit of the two
  constants to the legs recovers them, an end-to-end check of the legs pipeline with a known answer.
* :func:`frame_yaw_error` — the leg error a perfect odometry shows when the reference's base frame
  is turned by δ from the robot's (a ``body_in_base`` yaw off by δ): ``e = p(T_L⁻¹ R(δ) T_L R(−δ))``,
  for a straight leg of length d a lateral ``e_y = δ·d`` forward and ``−δ·d`` backward.
* :func:`step_counts`, :func:`legs_containing` — steps of a sample track and events (a reference
  glitch) inside each leg; :func:`reference_checks` — both, the heading law and the outlier rule,
  per recording.

Pure computation on legs tables.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..core.geometry import p, se2, se2_inv

__all__ = [
    "compare_odometries", "frame_yaw_error", "step_counts", "legs_containing", "HeadingLaw", "fit_heading_law",
    "reference_checks",
]

_E = ("e_x", "e_y", "e_theta")


def compare_odometries(legs: pd.DataFrame, keys: Sequence[str] = ("direction", "vx", "vtheta")) -> pd.DataFrame:
    """Leg errors of the raw and the fused odometry per group, on the same legs.

    Parameters
    ----------
    legs : DataFrame
        A legs table with ``e_*`` and ``raw_e_*`` (LEGS.csv).
    keys : sequence of str
        The group columns (default: the velocity bin).

    Returns
    -------
    DataFrame
        One row per (group, odometry) with ``odometry`` 'raw' or 'fused', ``n`` and per component
        ``mean_*``, ``sd_*`` (ddof 1) and ``rms_*`` (√ of the mean square: bias and spread together),
        SI units; then one row per odometry over all legs (group columns ``'all'``).
    """
    keys = list(keys)
    missing = [c for c in keys + list(_E) + [f"raw_{c}" for c in _E] if c not in legs.columns]
    if missing:
        raise KeyError(f"legs lack the column(s) {', '.join(missing)}")
    rows = []
    parts = [(k if isinstance(k, tuple) else (k,), sub) for k, sub in legs.groupby(keys, sort=True)]
    parts.append((tuple("all" for _ in keys), legs))
    for key, sub in parts:
        for name, prefix in (("raw", "raw_"), ("fused", "")):
            E = sub[[f"{prefix}{c}" for c in _E]].to_numpy(float)
            row = dict(zip(keys, key)) | {"odometry": name, "n": len(E)}
            for j, c in enumerate(_E):
                row[f"mean_{c}"] = float(E[:, j].mean())
                row[f"sd_{c}"] = float(E[:, j].std(ddof=1)) if len(E) > 1 else np.nan
                row[f"rms_{c}"] = float(np.sqrt(np.mean(E[:, j] ** 2)))
            rows.append(row)
    return pd.DataFrame(rows)


def frame_yaw_error(ref_pose: ArrayLike, delta: ArrayLike) -> NDArray[np.float64]:
    """Leg errors (n, 3) of a perfect odometry when the reference's base frame is turned by δ (rad).

    The reference gives base_link as ``T_body · body_in_base⁻¹``; a stated yaw off by δ = (true −
    stated) makes it ``T_base · R(δ)``, so the reference motion of a true motion A is
    ``T_L = R(−δ) A R(δ)``, and a perfect odometry (``T_O = A = R(δ) T_L R(−δ)``) shows
    ``e = p(T_L⁻¹ R(δ) T_L R(−δ))`` (4.54) — for a translation t: ``e_xy = (R(δ) − I) t``, ``e_θ = 0``.

    Parameters
    ----------
    ref_pose : array (n, 3)
        The legs' reference motions ``p(T_L)`` (``ref_x, ref_y, ref_theta`` of LEGS.csv).
    delta : float or array (n,)
        The yaw error per leg (rad).
    """
    P = np.atleast_2d(np.asarray(ref_pose, dtype=float))
    d = np.broadcast_to(np.asarray(delta, dtype=float), (len(P),))
    T_L = se2(P[:, 0], P[:, 1], P[:, 2])
    R = se2(np.zeros(len(P)), np.zeros(len(P)), d)
    return p(se2_inv(T_L) @ R @ T_L @ se2_inv(R))


def step_counts(legs: pd.DataFrame, t_ns: ArrayLike) -> NDArray[np.int64]:
    """Steps of a sample track (sorted stamps ``t_ns``, int ns) inside each leg: the samples after
    ``t_start_ns`` up to and including ``t_end_ns``."""
    t = np.asarray(t_ns, dtype=np.int64)
    return (np.searchsorted(t, legs["t_end_ns"].to_numpy(np.int64), side="right")
            - np.searchsorted(t, legs["t_start_ns"].to_numpy(np.int64), side="right"))  # fmt: skip


def legs_containing(legs: pd.DataFrame, event_ns: ArrayLike) -> NDArray[np.int64]:
    """How many of the events (times, int ns on the legs' clock) fall inside each leg,
    ``t_start_ns < t ≤ t_end_ns``."""
    ev = np.sort(np.asarray(event_ns, dtype=np.int64))
    return (np.searchsorted(ev, legs["t_end_ns"].to_numpy(np.int64), side="right")
            - np.searchsorted(ev, legs["t_start_ns"].to_numpy(np.int64), side="right"))  # fmt: skip


@dataclass(frozen=True)
class HeadingLaw:
    """The result of :func:`fit_heading_law`: the fitted ``gain_minus_1`` (g − 1) and ``per_step``
    (c, rad) with their standard errors, the RMS and largest residual of the fit (rad), the legs
    ``n``, and the RMS and largest residual of a stated law (NaN when none was given)."""

    gain_minus_1: float
    per_step: float
    se_gain_minus_1: float
    se_per_step: float
    rms_fit: float
    max_fit: float
    n: int
    rms_law: float = math.nan
    max_law: float = math.nan


def fit_heading_law(e_theta: ArrayLike, dtheta_ref: ArrayLike, steps: ArrayLike, gain: float | None = None,
                    per_step: float | None = None) -> HeadingLaw:  # fmt: skip
    """Fit ``e_θ = (g − 1)·Δθ_ref − c·n`` to legs by least squares (no intercept).

    The law of an odometry whose heading increment per step is ``g·Δθ_ref,step − c``: over a leg of
    n steps its heading changes by ``g·Δθ_ref − c·n``, and its error e_θ (4.54) is that minus Δθ_ref.

    Parameters
    ----------
    e_theta : array (k,)
        The legs' heading errors (rad).
    dtheta_ref : array (k,)
        The reference's heading change over each leg (rad; ``ref_theta`` of LEGS.csv while
        |Δθ| < π).
    steps : array (k,)
        Steps in each leg (:func:`step_counts`).
    gain, per_step : float, optional
        A stated law (g, c) to check against.

    Returns
    -------
    HeadingLaw
    """
    y = np.asarray(e_theta, dtype=float)
    A = np.column_stack([np.asarray(dtheta_ref, dtype=float), -np.asarray(steps, dtype=float)])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    dof = max(len(y) - 2, 1)
    cov = np.linalg.pinv(A.T @ A) * float(res @ res) / dof
    law = {}
    if gain is not None and per_step is not None:
        r = y - A @ np.array([gain - 1.0, per_step])
        law = {"rms_law": float(np.sqrt(np.mean(r**2))), "max_law": float(np.abs(r).max())}
    return HeadingLaw(float(coef[0]), float(coef[1]), float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1])),
                      float(np.sqrt(np.mean(res**2))), float(np.abs(res).max()), len(y), **law)  # fmt: skip


def reference_checks(legs: pd.DataFrame, references: Mapping, laws: Mapping[str, tuple[float, float]] | None = None,
                     outlier_alpha: float | None = 0.01) -> tuple[pd.DataFrame, pd.DataFrame]:  # fmt: skip
    """Known-answer checks of the legs of pose-referenced recordings, per bag.

    Parameters
    ----------
    legs : DataFrame
        A legs table (``bag`` naming each leg's recording).
    references : mapping
        Bag name → its :class:`jou_lib.pipeline.track.ReferenceTrack` (the samples on the odometry's clock).
    laws : mapping, optional
        Bag name → a stated heading law (g, c) of :func:`fit_heading_law` to check in that bag
        (e.g. (1, 0): the odometry's heading is the reference's).
    outlier_alpha : float or None
        The outlier rule of :func:`jou_lib.pipeline.groups.group_statistics`, applied per recording.

    Returns
    -------
    table : DataFrame
        One row per bag: ``legs``, ``max_abs_e_theta`` (rad), ``glitches`` (position jumps of the
        reference, :func:`jou_lib.importers.plaza.find_glitches`), ``glitch_legs`` (legs holding one),
        ``glitch_legs_removed`` (of them removed by the outlier rule; none when no group has the
        legs for the test) and the fields of the heading
        law's fit (:class:`HeadingLaw`).
    legs : DataFrame
        A copy of ``legs`` with ``steps`` (reference samples in the leg), ``glitches`` (in the leg)
        and ``outlier`` (removed by the outlier rule).
    """
    from dataclasses import asdict

    from ..errors import JouError
    from ..pipeline.groups import group_statistics, outlier_mask
    from ..importers.plaza import find_glitches

    out = legs.copy()
    try:
        _, removals = group_statistics(out, outlier_alpha=outlier_alpha)
    except JouError:  # no group large enough for the test: no leg is removed
        removals = None
    out["outlier"] = outlier_mask(out, removals)
    out["steps"] = 0
    out["glitches"] = 0
    rows = []
    for bag, ref in references.items():
        sel = (out["bag"] == bag).to_numpy()
        sub = out[sel]
        if not sel.any():
            continue
        yaw = np.arctan2(ref.T[:, 1, 0], ref.T[:, 0, 0])
        ok = np.all(np.isfinite(ref.T[:, :2, 2]), axis=1)
        t, xy = ref.t_ns[ok], ref.T[ok, :2, 2]
        events = t[[g.index for g in find_glitches(t * 1e-9, xy, yaw[ok])]]
        steps = step_counts(sub, ref.t_ns)
        glitches = legs_containing(sub, events)
        out.loc[sel, "steps"] = steps
        out.loc[sel, "glitches"] = glitches
        fit = fit_heading_law(sub["e_theta"], sub["ref_theta"], steps, *(laws or {}).get(bag, (None, None)))
        rows.append({"bag": bag, "legs": int(sel.sum()), "max_abs_e_theta": float(sub["e_theta"].abs().max()),
                     "glitches": len(events), "glitch_legs": int((glitches > 0).sum()),
                     "glitch_legs_removed": int(((glitches > 0) & out.loc[sel, "outlier"].to_numpy()).sum()),
                     **asdict(fit)})  # fmt: skip
    return pd.DataFrame(rows), out
