"""A position reference's point (a GNSS antenna, a prism) in base_link, and the odometry's own shape
error, from the point's track against the odometry (``point_in_base: auto``).

A point ahead of the axle moves sideways when the robot turns, one beside it moves along: over a
stretch of path in which the robot turns, the point's track differs from base_link's by the lever
``R(θ) p``. But the odometry's track that base_link's is read from has a shape error of its own — it
counts distance ``1 + scale`` times, turns ``1 + gain`` times and drifts ``drift`` rad per metre —
which over a turning stretch also bends the point's track, and would be taken for a lever (2 % of
turning over a 4 m stretch moves the point by about 4 cm). So both are fitted together.

The model, over windows ``w`` of path (each with its own rotation ``φ_w`` and translation ``t_w`` of
the odometry's frame into the reference's, which the odometry's heading error moves slowly):
``r_i = R(φ_w) (q'_i + R(θ'_i) p) + t_w``, with ``q'_i, θ'_i`` the odometry re-integrated with its
shape error taken out (:func:`jou_lib.core.heading.reintegrate`) and ``r_i`` the reference's point at
the same instant. Each window's rotation and translation are the closed-form rigid fit for the rest
(projected out: variable projection, Golub & Pereyra 1973, *SIAM J. Numer. Anal.* 10(2), 413–432);
``p`` and the shape error are the least-squares solution of what is left
(:func:`scipy.optimize.least_squares`), the shape error with a broad Gaussian prior
(:data:`SHAPE_PRIOR_SD`), their covariance the reduced problem's ``σ² (JᵀJ)⁺`` with the residual
scatter σ. Straight runs fix neither ``p`` nor the turning gain; turns both ways fix both
components; a component whose 1σ exceeds the limit the legs allow (the caller's) is undetermined.

**The clock's share.** The reference's samples are put on the odometry's clock by a clock fitted on the
speed (:mod:`jou_lib.pipeline.clock`), whose error ``δ`` shifts every sample along the track by ``v δ``:
at a steady speed exactly what a lever ``−v δ`` along the heading does, so ``x`` errs by about ``−v δ``
(a 10 ms error at 0.35 m/s is 3.5 mm, as much as the noise's share). The clock is not fitted here; its
error is a *consider parameter* (Schmidt 1966; Tapley, Schutz & Born 2004, *Statistical Orbit
Determination*, §6.3): held at its estimate, its stated variance carried into the solution's,
``Cov = σ² (JᵀJ)⁺ + S Σ_c Sᵀ`` with ``S = −(JᵀJ)⁺ Jᵀ J_c`` the solution's sensitivity to the clock
(``J_c`` the residuals' derivative along each of the clock's error modes, by central differences of one
σ: an offset, and with a fitted rate the offset's growth along the run; a mode shared by several runs —
a session's rate — is one error). Without it the point's 1σ was about three times too small on
simulated RTK runs (benchmarks/coverage_positions.py).

**A vehicle that slips** (a car at speed: base_link's velocity points outward of the turn by a sideslip
angle ``c · a_y``, :mod:`jou_lib.pipeline.body_offset`) drifts sideways by ``−c v² Δθ`` in each step of
odometry that turns by ``Δθ`` at speed ``v``: in a window that turns at one speed this is the lever arm's
own signature (``x`` comes out ``−c v²`` off). With ``slip=True`` the drift is added to the re-integrated
odometry (``v`` each step's length over its duration) and ``c`` fitted with ``p`` and the shape error,
without a prior: it is told from ``x`` only by turns at different speeds, and where they are all driven
at one speed the two trade off and the covariance says so (``x``'s 1σ grows). A position reference has
no heading of its own; the windows' rotations rest on the odometry's shape, which the slip does not bend
on the straight parts (no lateral acceleration), where most of a window's extent lies.

Pure numpy/scipy on arrays; no I/O.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core.heading import reintegrate

__all__ = ["PointOffset", "solve_point_in_base"]


#: The prior 1σ of the odometry's shape error (distance scale, turning gain, drift rad/m): broad against
#: a wheel odometry's (a few % and mrad/m), it keeps a shape the windows hardly see (short windows,
#: little turning) at 0 instead of letting it wander (the penalty is ``σ x / prior`` beside the
#: residuals, a Gaussian prior at the scatter σ without a shape error).
SHAPE_PRIOR_SD = np.array([0.05, 0.05, 0.01])


class PointOffset(NamedTuple):
    """The point's estimate in base_link: ``x``, ``y`` (m), their 1σ ``sd_x``, ``sd_y`` (inf where
    the motion gives no information), the odometry's shape error ``shape`` = (scale, gain, drift rad/m)
    fitted with it and its 1σ ``shape_sd``, the residual scatter ``sigma_m`` (1σ per axis) and the
    number of windows ``windows`` that turn (carry information on the point); with ``slip=True`` the
    slip ``slip`` (rad of sideslip per m/s² of lateral acceleration, module docstring) and its 1σ."""

    x: float
    y: float
    sd_x: float
    sd_y: float
    sigma_m: float
    windows: int
    shape: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shape_sd: tuple[float, float, float] = (np.inf, np.inf, np.inf)
    slip: float = 0.0
    sd_slip: float = np.inf


def _rigid_residuals(a: NDArray[np.float64], ref_c: NDArray[np.float64], win: NDArray[np.int64], n_win: int) -> NDArray[np.float64]:
    """``r' − R(φ_w) a'`` (both centred per window) at each window's best rotation."""
    count = np.bincount(win, minlength=n_win)
    a = a - np.column_stack([np.bincount(win, a[:, k], n_win) / count for k in range(2)])[win]
    dot = np.bincount(win, a[:, 0] * ref_c[:, 0] + a[:, 1] * ref_c[:, 1], n_win)
    cross = np.bincount(win, a[:, 0] * ref_c[:, 1] - a[:, 1] * ref_c[:, 0], n_win)
    phi = np.arctan2(cross, dot)[win]
    cp, sp = np.cos(phi), np.sin(phi)
    return np.concatenate([ref_c[:, 0] - (cp * a[:, 0] - sp * a[:, 1]), ref_c[:, 1] - (sp * a[:, 0] + cp * a[:, 1])])


def _slipped(q: NDArray[np.float64], ts: NDArray[np.float64], slip: float) -> NDArray[np.float64]:
    """The track ``q`` with base_link's sideways drift ``−slip · v² Δθ`` added step by step (module
    docstring; ``v`` each step's length over its duration, at the step's mid heading)."""
    step = np.diff(q, axis=0)
    v2 = (np.hypot(step[:, 0], step[:, 1]) / np.maximum(np.diff(ts), 1e-9)) ** 2
    lat = -slip * v2 * step[:, 2]
    mid = q[:-1, 2] + 0.5 * step[:, 2]
    out = q.copy()
    out[:, 0] += np.concatenate([[0.0], np.cumsum(-lat * np.sin(mid))])
    out[:, 1] += np.concatenate([[0.0], np.cumsum(lat * np.cos(mid))])
    return out


def _clock_share(info: NDArray[np.float64], jac: NDArray[np.float64], shifted, data: list) -> NDArray[np.float64]:
    """The clock's share of the solution's covariance, ``S Sᵀ`` over its unit error modes (module
    docstring): ``S = −(JᵀJ)⁺ Jᵀ J_c``, ``J_c`` by central differences of one σ of each mode
    (``shifted(name, ±1)``: the residuals with the stamps moved by ± that mode); the prior's rows do not
    depend on the clock."""
    names = sorted({k for d in data for k in d[6]})
    out = np.zeros_like(info)
    for k in names:
        jc = np.zeros(len(jac))
        jc[: len(jac) - info.shape[0]] = 0.5 * (shifted(k, 1.0) - shifted(k, -1.0))
        sens = -info @ (jac.T @ jc)
        out += np.outer(sens, sens)
    return out


def solve_point_in_base(
    runs: list[tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]],
    point: tuple[float, float] | None = None,
    *,
    slip: bool = False,
    clock_modes: list[dict[str, NDArray[np.float64]]] | None = None,
) -> PointOffset:
    """The point and the odometry's shape error (module docstring), shared by every run given.

    Parameters
    ----------
    runs : list of (odo_t_ns, odo_pose, ref_t_ns, ref_xy, window)
        Per run (a bag): the odometry (base_link's [x, y, θ], θ continuous) and its stamps; the
        reference's point and its stamps on the odometry's clock (within the odometry's span); each
        reference sample's window (0, 1, …), a window of fewer than 3 samples ignored.
    point : (x, y), optional
        The point when known (the setup's): only the shape error is fitted.
    slip : bool
        Fit base_link's sideslip per lateral acceleration too (a car-like robot; module docstring).
    clock_modes : list of dict, optional
        Per run, the clock's independent error modes: name → the 1σ shift (s) of each reference
        stamp (same length as ``ref_t_ns``); a name in several runs is one error shared by them.
        Their variance is carried into the precisions (the clock's share, module docstring).
    """
    from scipy.optimize import least_squares

    data, first = [], 0
    for r, (odo_t, odo_pose, ref_t, ref_xy, window) in enumerate(runs):
        modes = {} if clock_modes is None else clock_modes[r]
        window = np.asarray(window, np.int64)
        if not len(window):
            continue
        keep = np.bincount(window)[window] >= 3
        if not keep.any():
            continue
        _, win = np.unique(window[keep], return_inverse=True)
        xy = np.asarray(ref_xy, float)[keep]
        n_win = int(win.max()) + 1
        ref_c = xy - np.column_stack([np.bincount(win, xy[:, k], n_win) / np.bincount(win) for k in range(2)])[win]
        ts = (np.asarray(odo_t) - odo_t[0]) * 1e-9
        tr = (np.asarray(ref_t)[keep] - odo_t[0]) * 1e-9
        data.append((ts, np.asarray(odo_pose, float), tr, ref_c, win, n_win, {k: np.asarray(v, float)[keep] for k, v in modes.items()}))
        first += n_win
    if not data:
        return PointOffset(0.0, 0.0, np.inf, np.inf, np.nan, 0)
    fixed = point is not None
    n_p = (0 if fixed else 2) + (1 if slip else 0)  # the parameters before the shape error: p, then the slip

    def residuals(x: NDArray[np.float64], shift: tuple[str, float] | None = None) -> NDArray[np.float64]:
        p = np.asarray(point, float) if fixed else x[:2]
        out = []
        for ts, pose, tr, ref_c, win, n_win, modes in data:
            if shift is not None and shift[0] in modes:  # the reference's stamps moved along a clock error mode
                tr = tr + shift[1] * modes[shift[0]]
            q = reintegrate(pose, *x[-3:])
            if slip:
                q = _slipped(q, ts, x[n_p - 1])
            qi = np.column_stack([np.interp(tr, ts, q[:, k]) for k in range(3)])
            c, s = np.cos(qi[:, 2]), np.sin(qi[:, 2])
            a = np.column_stack([qi[:, 0] + c * p[0] - s * p[1], qi[:, 1] + s * p[0] + c * p[1]])
            out.append(_rigid_residuals(a, ref_c, win, n_win))
        return np.concatenate(out)

    m = sum(len(d[2]) for d in data)
    scales = np.array(([] if fixed else [0.1, 0.1]) + ([0.001] if slip else []) + [0.01, 0.01, 0.001])
    # the scatter without a shape error, for the prior's weight: σ per axis
    x0 = np.zeros(3 + n_p)
    sigma0 = float(np.sqrt(np.mean(residuals(x0) ** 2)))
    if n_p:
        sigma0 = float(np.sqrt(np.mean(least_squares(lambda q: residuals(np.concatenate([q, np.zeros(3)])), np.zeros(n_p),
                                                     method="lm", x_scale=scales[:n_p] if slip else 0.1).fun ** 2)))  # fmt: skip
    prior = np.concatenate([np.full(len(x0) - 3, np.inf), SHAPE_PRIOR_SD])

    def penalised(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate([residuals(x), sigma0 * x / prior])

    fit = least_squares(penalised, x0, method="lm", x_scale=scales)
    dof = 2 * m - 3 * first - len(x0)
    sigma = float(np.sqrt(np.sum(fit.fun[: 2 * m] ** 2) / max(dof, 1)))
    info = np.linalg.pinv(fit.jac.T @ fit.jac)
    cov = info * sigma**2 + _clock_share(info, fit.jac, lambda k, h: residuals(fit.x, (k, h)), data)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    sd = np.where(np.linalg.norm(fit.jac[: 2 * m], axis=0) > 1e-9, sd, np.inf)  # a parameter the data do not touch
    turning = 0
    for ts, pose, tr, _, win, n_win, _ in data:
        theta = np.interp(tr, ts, pose[:, 2])
        turning += int(sum(np.ptp(theta[win == w]) > 0.05 for w in range(n_win)))
    shape, shape_sd = tuple(float(v) for v in fit.x[-3:]), tuple(float(v) for v in sd[-3:])
    c, sd_c = (float(fit.x[n_p - 1]), float(sd[n_p - 1])) if slip else (0.0, np.inf)
    if fixed:
        return PointOffset(float(point[0]), float(point[1]), 0.0, 0.0, sigma, turning, shape, shape_sd, c, sd_c)
    return PointOffset(float(fit.x[0]), float(fit.x[1]), float(sd[0]), float(sd[1]), sigma, turning, shape, shape_sd, c, sd_c)
