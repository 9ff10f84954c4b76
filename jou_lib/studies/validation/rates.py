"""A rate's interval: Wilson's score interval, and the rate over replicates of correlated trials
with the replicates as the independent units.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats as _sps

__all__ = ["clustered_rate"]


def _wilson(k: float, n: float, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (k, n may be effective, non-integer counts); exactly 0
    (1) at k = 0 (k = n), where the formula's c − h (c + h) is 0 (1) but computes to round-off (3.5e-18)."""
    z = _sps.norm.ppf(0.5 + level / 2)
    ph = k / n
    c = (ph + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(max(ph * (1 - ph), 0.0) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (0.0 if k == 0 else c - h), (1.0 if k == n else c + h)


def clustered_rate(hits: ArrayLike, level: float = 0.95) -> dict:
    """A rate over replicates of correlated trials, with an interval that treats the replicates
    (rows), not the trials, as the independent units.

    ``hits``: (R, m) booleans — R independent replicates (e.g. simulated experiments) of m trials
    each (e.g. the 54 intervals of one fit), which may be correlated within a replicate. The rate is
    p̂ = mean; its variance is estimated from the R per-replicate rates c_r,
    ``Var p̂ = Var(c_r)/R`` (ddof = 1; the cluster-robust variance for clusters of equal size), and
    the **design effect** ``deff = Var p̂ / (p̂(1 − p̂)/(R m))`` (1 + (m − 1)ρ for an intra-replicate
    correlation ρ). The interval is Wilson's with the effective number of trials
    ``n_eff = R m / deff`` (Kish's effective sample size; Korn & Graubard 1998), deff floored at 1
    (never more precise than independent trials) and set to m (n_eff = R) when p̂ is 0 or 1.

    Returns
    -------
    dict
        rate, lo, hi (the clustered interval), se, design_effect, n_eff, replicates, trials,
        lo_independent, hi_independent (Wilson over all R m trials as if independent).
    """
    H = np.asarray(hits, dtype=float)
    if H.ndim != 2 or H.shape[0] < 2 or H.shape[1] < 1:
        raise ValueError(f"hits must have shape (replicates >= 2, trials >= 1), got {H.shape}")
    R, m = H.shape
    ph = float(H.mean())
    c = H.mean(axis=1)
    var = float(c.var(ddof=1)) / R
    var_ind = ph * (1 - ph) / (R * m)
    deff = float(m) if var_ind == 0 else max(var / var_ind, 1.0)
    n_eff = R * m / deff
    lo, hi = _wilson(ph * n_eff, n_eff, level)
    lo_i, hi_i = _wilson(ph * R * m, R * m, level)
    return {"rate": ph, "lo": lo, "hi": hi, "se": math.sqrt(var), "design_effect": deff, "n_eff": n_eff,
            "replicates": R, "trials": m, "lo_independent": lo_i, "hi_independent": hi_i}  # fmt: skip
