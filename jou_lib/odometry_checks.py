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
* :func:`step_counts`, :func:`legs_containing` — steps of a sample track and events (a reference
  glitch) inside each leg.

Pure computation on legs tables.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

__all__ = ["compare_odometries", "step_counts", "legs_containing", "HeadingLaw", "fit_heading_law"]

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
