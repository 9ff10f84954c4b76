"""Lines through the offsets of parts of a run: the clock's drift and rate (:mod:`jou_lib.pipeline.clock.model`).

:func:`_line` fits ``offset = c + κ (t_ref − anchor)`` through one run's parts (weighted by their own
precisions, or alike with the precision from their scatter, :func:`_line_equal`); :func:`common_rate`
fits one slope through several runs' parts (a session's one rate). The parts are
:class:`~jou_lib.pipeline.clock.model.PartOffset`, the runs' clocks
:class:`~jou_lib.pipeline.clock.model.ClockModel` (not imported: the model imports this). Pure numpy/scipy.
"""

from __future__ import annotations

import math
import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtri, stdtrit

__all__ = ["EQUAL_MIN_PARTS", "common_rate"]

#: :func:`_line` with ``weights="equal"`` needs at least this many parts (two degrees of freedom of the
#: scatter about the line); with fewer it weighs them by their own precisions.
EQUAL_MIN_PARTS = 4
#: The least-squares line's standard errors from the scatter alone are Student-t with K − 2 degrees of
#: freedom: they are multiplied by ``t(0.975, K − 2) / z(0.975)`` so that ±1.96 of them is the 95 % interval.
_Z975 = float(ndtri(0.975))


def _line(parts: list, anchor_ns: int, floor_s: float, weights: str = "precision"
          ) -> tuple[float, float, float, float, list] | None:  # fmt: skip
    """Weighted least squares ``offset = c + κ (t_ref − anchor)`` over the parts: (c ns, κ, sd_c s,
    sd_κ, the parts used). The standard errors are scaled up by the reduced χ² when the parts scatter
    more than their precision. A part whose residual exceeds 5 of its standard errors and
    ``floor_s`` is left out (the worst first, while three or more remain): a motion that repeats
    itself (forward and back along one line) can align one part on the wrong repetition.

    ``weights="equal"`` (:func:`_line_equal`): ordinary least squares, its standard errors from the
    parts' scatter about the line alone, for parts whose own precisions are not to be trusted."""
    kept = [q for q in parts if q.precision_s > 0 and math.isfinite(q.precision_s)]
    if weights == "equal" and len(kept) >= EQUAL_MIN_PARTS:
        return _line_equal(kept, anchor_ns, floor_s)
    while len(kept) >= 2:
        t = np.array([(q.ref_time_ns - anchor_ns) * 1e-9 for q in kept])
        if np.ptp(t) <= 0:
            return None
        y = np.array([q.offset_ns * 1e-9 for q in kept])
        sd = np.array([q.precision_s for q in kept])
        w = 1.0 / sd**2
        X = np.column_stack([np.ones_like(t), t])
        cov = np.linalg.inv(X.T @ (w[:, None] * X))
        beta = cov @ (X.T @ (w * y))
        res = y - X @ beta
        if len(kept) > 2:
            z = np.abs(res) / sd
            worst = int(np.argmax(z))
            if z[worst] > 5.0 and abs(res[worst]) > floor_s:
                kept.pop(worst)
                continue
            cov = cov * max(1.0, float(np.sum(w * res**2)) / (len(kept) - 2))
        return float(beta[0]) * 1e9, float(beta[1]), math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1]), kept
    return None


def _line_equal(kept: list, anchor_ns: int, floor_s: float
                ) -> tuple[float, float, float, float, list] | None:  # fmt: skip
    """:func:`_line` by ordinary least squares, its covariance ``s² (XᵀX)⁻¹`` from the residual scatter
    ``s² = RSS / (K − 2)`` and widened by the Student-t coverage factor ``t(0.975, K − 2) / z(0.975)``
    (the GUM's for a standard uncertainty of K − 2 degrees of freedom, JCGM 100:2008, Annex G), so that
    its ±1.96σ is the exact 95 % interval of a line through K points of one unknown scatter. For parts
    whose own precisions do not hold: a part aligned on a few seconds of a heavily smoothed signal (a
    10 Hz GNSS track smoothed over 1–2 s) has a HAC precision whose score sums to nearly 0 over the
    Bartlett bandwidth at the optimum, 2.5 times too small on simulated RTK and unevenly so, and weights
    that wrong fit worse than none (benchmarks/coverage_positions.py). A part is left out (the worst
    first) when it lies more than 5 standard errors from the line through the others (its externally
    studentized residual) and further than ``floor_s`` (:func:`_common_slope`)."""
    t = np.array([(q.ref_time_ns - anchor_ns) * 1e-9 for q in kept])
    if np.ptp(t) <= 0:
        return None
    y = np.array([q.offset_ns * 1e-9 for q in kept])
    fit = _common_slope(t, y, np.zeros(len(t), np.int64), floor_s)
    if fit is None:
        return None
    c, slope, sd_c, sd_slope, keep = fit
    return float(c[0]) * 1e9, slope, float(sd_c[0]), sd_slope, [q for q, k in zip(kept, keep) if k]


def _common_slope(t: NDArray[np.float64], y: NDArray[np.float64], group: NDArray[np.int64], floor_s: float
                  ) -> tuple[NDArray[np.float64], float, NDArray[np.float64], float, NDArray[np.bool_]] | None:  # fmt: skip
    """Ordinary least squares ``y = c_g + κ t`` (an intercept per group, one slope): the intercepts, κ,
    their 1σ from the residual scatter widened by ``t(0.975, ν) / z(0.975)`` (ν = N − groups − 1 degrees
    of freedom, :func:`_line_equal`), and which points were kept. A point more than 5 standard errors from
    the fit through the others (externally studentized residual) and further than ``floor_s`` is left out,
    the worst first, while two degrees of freedom would remain; a group left with one point drops out. None
    with fewer than two degrees of freedom or no spread in ``t``."""
    keep = np.ones(len(t), bool)
    while True:
        ids, counts = np.unique(group[keep], return_counts=True)
        keep &= np.isin(group, ids[counts >= 2])
        ids = ids[counts >= 2]
        idx = np.flatnonzero(keep)
        n, p = len(idx), len(ids) + 1
        if n - p < 2 or np.ptp(t[idx]) <= 0:
            return None
        X = np.column_stack([(group[idx][:, None] == ids[None, :]).astype(float), t[idx]])
        yk = y[idx]
        if n - p - 1 >= 2:
            z = np.zeros(n)
            for i in range(n):
                others = np.arange(n) != i
                XtX = np.linalg.pinv(X[others].T @ X[others])
                b = XtX @ (X[others].T @ yk[others])
                d = yk[i] - float(X[i] @ b)
                if abs(d) > floor_s:
                    s2 = float(np.sum((yk[others] - X[others] @ b) ** 2)) / (n - 1 - p)
                    z[i] = abs(d) / math.sqrt(max(s2 * (1.0 + float(X[i] @ XtX @ X[i])), 1e-30))
            worst = int(np.argmax(z))
            if z[worst] > 5.0:
                keep[idx[worst]] = False
                continue
        cov = np.linalg.inv(X.T @ X)
        beta = cov @ (X.T @ yk)
        s2 = float(np.sum((yk - X @ beta) ** 2)) / (n - p)
        cov = cov * s2 * (float(stdtrit(n - p, 0.975)) / _Z975) ** 2
        sd = np.sqrt(np.diag(cov))
        c = np.full(int(group.max()) + 1 if len(group) else 0, math.nan)
        sd_c = c.copy()
        c[ids], sd_c[ids] = beta[:-1], sd[:-1]
        return c, float(beta[-1]), sd_c, float(sd[-1]), keep


def common_rate(models: list, floor_s: float = 0.0) -> tuple[float, float, int] | None:
    """One clock rate for several recordings whose reference clocks tick alike (a session's receiver),
    from every recording's parts together: their offsets against the reference's own stamps, a line per
    recording with one slope (:func:`_common_slope`, each part weighed alike): (rate, its 1σ, the parts
    used), or None with too few. Each model's parts were aligned on its stamps corrected by its own rate
    (:attr:`ClockModel.parts`); they are put back on the reference's stamps first. Pooling the
    recordings' own rates by their precisions would weigh each by a variance estimated from a few
    parts' scatter, which understates the pooled mean's (Meier 1953, *Biometrics* 9, 59–73); one fit
    through all the parts has the degrees of freedom of them all."""
    t, y, g = [], [], []
    for k, m in enumerate(models):
        kappa = 1.0 / m.rate - 1.0
        for q in m.parts:
            t_raw = m.anchor_ns + (q.ref_time_ns - m.anchor_ns) / (1.0 + kappa)  # the part's time on the reference's stamps
            t.append((t_raw - m.anchor_ns) * 1e-9)
            y.append((q.ref_time_ns + q.offset_ns - t_raw) * 1e-9)
            g.append(k)
    if len(t) < 4:
        return None
    fit = _common_slope(np.array(t), np.array(y), np.array(g, np.int64), floor_s)
    if fit is None:
        return None
    _, kappa, _, sd_kappa, keep = fit
    return 1.0 / (1.0 + kappa), sd_kappa / (1.0 + kappa) ** 2, int(keep.sum())


