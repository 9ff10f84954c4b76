"""The systematic error of a differential drive's wheel odometry: effective wheel radii and track
width from legs measured against a reference (what ``jou calibrate`` corrects before it models the
noise).

A differential drive's odometry integrates, per sample, the wheels' travel ``d_R``, ``d_L`` (m):
``Δs = (d_R + d_L)/2`` and ``Δθ = (d_R − d_L)/b`` with its nominal wheel radii and track width
``b``. If the effective right and left radii are ``c_R`` and ``c_L`` times the nominal ones and the
effective track width ``c_b`` times ``b`` (the multipliers of ROS's diff_drive_controller:
``right_wheel_radius_multiplier``, ``left_wheel_radius_multiplier``, ``wheel_separation_multiplier``),
the true increments follow from the reported ones exactly (``d_R = Δs + bΔθ/2``, ``d_L = Δs − bΔθ/2``):

    Δs_true = σ Δs + κ c_b b² / 4 · Δθ      (K1)
    Δθ_true = κ Δs + ψ Δθ                   (K2)

with the scale ``σ = (c_R + c_L)/2``, the heading drift per metre ``κ = (c_R − c_L)/(c_b b)`` (rad/m:
unequal wheels turn a straight run) and the heading scale ``ψ = σ / c_b`` (a wrong track width turns
every turn by the same factor), ``c_b = σ/ψ``. (σ, κ, ψ) need no track width; the (K1) coupling
term, of order κ b² ≈ 1e-4 m/rad, is used when ``b`` is known and neglected otherwise. From (σ, κ, ψ) and b:
``c_b = σ/ψ``, ``c_R = σ + κ c_b b/2``, ``c_L = σ − κ c_b b/2`` (:meth:`WheelCorrection.multipliers`).

The fit (:func:`fit_wheel_correction`) re-integrates each leg's odometry with (K1)–(K2) (midpoint
rule, as diff_drive_controller integrates) and minimises the legs' end-pose errors
``e = p(T_ref⁻¹ T_odo')`` (eq. 4.54) by feasible generalised least squares: the errors of a leg of
``d`` metres weighted by ``(Q d)⁻¹``, ``Q`` the per-metre covariance of the residuals, estimated
from them (two passes). Its standard errors are **cluster-robust** (the sandwich with the score
summed per cluster — a bag or a session —, ``G/(G − 1)`` small-sample factor): legs of one
recording share its clock offset, body offset and floor, so they are not independent, and the
number of clusters ``G``, not of legs, is the sample size of the uncertainty. A parameter the
motion cannot determine (the heading scale without turning, the drift without driving) is fixed at
its nominal value and said so, never guessed. Pure math: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.geometry import p, se2, se2_inv
from ..errors import JouError

__all__ = [
    "WheelCorrection",
    "FittedCorrection",
    "WheelCalibration",
    "odometry_increments",
    "integrate_increments",
    "corrected_track",
    "leg_errors",
    "WheelLegs",
    "fit_wheel_correction",
    "PARAMETERS",
]

#: The fitted parameters, in this order: scale σ, heading drift κ (rad/m), heading scale ψ.
PARAMETERS = ("scale", "heading_per_m", "heading_scale")


@dataclass(frozen=True)
class WheelCorrection:
    """(σ, κ, ψ) of (K1)–(K2); ``track_width`` (m, nominal) only for the (K1) coupling term."""

    scale: float = 1.0
    heading_per_m: float = 0.0
    heading_scale: float = 1.0
    track_width: float | None = None

    def apply(self, ds: ArrayLike, dtheta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The true increments (K1)–(K2) of reported ones (m, rad)."""
        ds, dtheta = np.asarray(ds, float), np.asarray(dtheta, float)
        b = self.track_width or 0.0
        ds_true = self.scale * ds + self.heading_per_m * (self.scale / self.heading_scale) * b * b / 4 * dtheta
        return ds_true, self.heading_per_m * ds + self.heading_scale * dtheta

    def multipliers(self, track_width: float) -> dict[str, float]:
        """The diff_drive_controller multipliers for a nominal track width ``b`` (m)."""
        if not (math.isfinite(track_width) and track_width > 0):
            raise JouError("track_width", f"must be a positive number of metres, got {track_width!r}")
        c_b = self.scale / self.heading_scale
        half = self.heading_per_m * c_b * track_width / 2
        return {"left_wheel_radius_multiplier": self.scale - half, "right_wheel_radius_multiplier": self.scale + half,
                "wheel_separation_multiplier": c_b}  # fmt: skip


def odometry_increments(T_odo: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-sample travel Δs (m, signed along the heading) and turn Δθ (rad) of an odometry's poses
    (n, 3, 3): the relative pose of each sample in the previous one's frame, whose chord
    ``hypot(dx, dy)`` is the midpoint rule's Δs (its direction the half turn)."""
    T = np.asarray(T_odo, float)
    if T.ndim != 3 or T.shape[1:] != (3, 3) or len(T) < 2:
        raise ValueError("T_odo must be (n >= 2, 3, 3) poses")
    rel = p(se2_inv(T[:-1]) @ T[1:])
    ds = np.hypot(rel[:, 0], rel[:, 1]) * np.where(rel[:, 0] < 0, -1.0, 1.0)
    return ds, rel[:, 2]


def integrate_increments(ds: ArrayLike, dtheta: ArrayLike) -> NDArray[np.float64]:
    """Poses (n + 1, 3, 3) from the origin by the midpoint rule (diff_drive_controller's
    second-order Runge–Kutta): each step moves Δs along the heading at its half turn."""
    ds, dtheta = np.asarray(ds, float), np.asarray(dtheta, float)
    theta = np.concatenate([[0.0], np.cumsum(dtheta)])
    mid = theta[:-1] + dtheta / 2
    x = np.concatenate([[0.0], np.cumsum(ds * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(ds * np.sin(mid))])
    return se2(x, y, theta)


def corrected_track(T_odo: ArrayLike, correction: WheelCorrection) -> NDArray[np.float64]:
    """A leg's odometry (n, 3, 3, from its start) re-integrated with the corrected increments."""
    ds, dth = odometry_increments(T_odo)
    return integrate_increments(*correction.apply(ds, dth))


@dataclass
class FittedCorrection:
    """A correction of an odometry's parameters fitted to legs, and its cluster-robust uncertainty
    (a differential drive's :class:`WheelCalibration`, a car's
    :class:`jou_lib.models.bicycle.BicycleCalibration`).

    ``correction``: the estimate; ``cov`` (p, p): the cluster-robust covariance of its p parameters
    (rows and columns of a fixed parameter are zero); ``free``: which parameters were fitted;
    ``notes``: what the motion could not determine; ``n_legs``, ``n_clusters``; ``q_per_m`` (3, 3):
    the residuals' per-metre covariance after the correction (the weights); ``rms_before``/``rms_after``:
    the RMS of the legs' e_x, e_y (m), e_θ (rad) with the nominal and the corrected odometry.
    """

    correction: Any
    cov: NDArray[np.float64]
    free: tuple[bool, ...]
    n_legs: int
    n_clusters: int
    q_per_m: NDArray[np.float64]
    rms_before: NDArray[np.float64]
    rms_after: NDArray[np.float64]
    notes: list[str] = field(default_factory=list)

    @property
    def se(self) -> NDArray[np.float64]:
        """Cluster-robust standard errors of the parameters; 0 for a fixed one, NaN without two clusters."""
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))


@dataclass
class WheelCalibration(FittedCorrection):
    """The fitted (σ, κ, ψ) (a :class:`WheelCorrection`, ``cov`` 3 × 3) and its cluster-robust
    uncertainty (:class:`FittedCorrection`)."""

    def interval(self, name: str, level: float = 0.95) -> tuple[float, float]:
        """A Student-t interval with G − 1 degrees of freedom (G clusters), as for a cluster mean."""
        from scipy import stats  # here: only an interval needs scipy

        k = PARAMETERS.index(name)
        v = getattr(self.correction, name)
        if self.n_clusters < 2:
            return (math.nan, math.nan)
        h = stats.t.ppf(0.5 + level / 2, self.n_clusters - 1) * self.se[k]
        return (v - h, v + h)


def leg_errors(T_odo: Sequence[ArrayLike] | WheelLegs, T_ref: Sequence[ArrayLike] | None = None,
               correction: WheelCorrection | None = None) -> NDArray[np.float64]:  # fmt: skip
    """Every leg's end-pose error ``e = p(T_ref⁻¹ T_odo')`` (4.54), (legs, 3), with its odometry
    re-integrated by ``correction`` (None: the nominal odometry, (σ, κ, ψ) = (1, 0, 1)); the legs
    as tracks and reference motions, or as :class:`WheelLegs` (``T_ref`` None)."""
    c = correction or WheelCorrection()
    legs = T_odo if isinstance(T_odo, WheelLegs) else WheelLegs(T_odo, T_ref)
    return legs.errors((c.scale, c.heading_per_m, c.heading_scale), c.track_width)


class WheelLegs:
    """Every leg's increments end to end (one array: a fit re-integrates all legs at once); built
    once, :meth:`subset` selects legs without recomputing their increments."""

    def __init__(self, T_odo: Sequence[ArrayLike] | None, T_ref: Sequence[ArrayLike] | None) -> None:
        if T_odo is None:  # an empty shell for subset()
            return
        tracks = [np.asarray(T, float) for T in T_odo]
        if any(T.ndim != 3 or T.shape[1:] != (3, 3) or len(T) < 2 for T in tracks):
            raise ValueError("every leg's T_odo must be (n >= 2, 3, 3) poses")
        # every leg's increments at once (odometry_increments on the legs end to end, the pairs across
        # two legs dropped): the same numbers as leg by leg, without a Python loop over the legs
        ds_all, dth_all = odometry_increments(np.concatenate(tracks))
        sizes = np.array([len(T) for T in tracks], dtype=np.int64)
        leg = np.repeat(np.arange(len(tracks)), sizes - 1)
        within = np.ones(len(ds_all), dtype=bool)
        within[np.cumsum(sizes)[:-1] - 1] = False  # the pair (last sample of a leg, first of the next)
        ds_all, dth_all = ds_all[within], dth_all[within]
        moving = (ds_all != 0) | (dth_all != 0)  # a standstill's samples move nothing: dropped (one kept per leg)
        n_moving = np.bincount(leg[moving], minlength=len(tracks))
        first = np.concatenate([[0], np.cumsum(sizes - 1)[:-1]])
        moving[first[n_moving == 0]] = True
        self._set(np.bincount(leg[moving], minlength=len(tracks)).astype(np.int64), ds_all[moving], dth_all[moving],
                  se2_inv(np.stack([np.asarray(R, float) for R in T_ref])))  # fmt: skip

    def _set(self, n, ds, dth, T_ref_inv) -> None:
        self.n = n
        self.starts = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.int64)
        self.ds, self.dth, self.T_ref_inv = ds, dth, T_ref_inv
        self.distance = np.maximum(np.add.reduceat(np.abs(ds), self.starts), 1e-6)
        self.turn = np.add.reduceat(np.abs(dth), self.starts)
        self._mid_sums = None  # (Σ_{j<i} v_j + v_i/2 of Δs, of Δθ): made when a Jacobian first needs them

    def _before(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """Σ_{j<i} v_j within each leg (the running sum before each sample)."""
        t = np.cumsum(v) - v
        return t - np.repeat(t[self.starts], self.n)

    def _mids(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The midpoint sums of the reported Δs and Δθ, the same at every correction: the derivatives of
        the midpoint heading with respect to κ and ψ (computed once per set of legs)."""
        if self._mid_sums is None:  # one assignment: a thread sees both sums or neither
            self._mid_sums = (self._before(self.ds) + self.ds / 2, self._before(self.dth) + self.dth / 2)
        return self._mid_sums

    def __len__(self) -> int:
        return len(self.n)

    def subset(self, rows: ArrayLike) -> WheelLegs:
        """The legs ``rows`` (indices, in that order)."""
        rows = np.asarray(rows, dtype=np.int64)
        n = self.n[rows]
        # the samples of each chosen leg in order: its start plus 0 … n − 1 (one vectorised ramp, no loop over legs)
        idx = np.repeat(self.starts[rows] - np.concatenate([[0], np.cumsum(n)[:-1]]), n) + np.arange(int(n.sum()), dtype=np.int64)
        out = WheelLegs(None, None)
        out._set(self.n[rows], self.ds[idx], self.dth[idx], self.T_ref_inv[rows])
        return out

    def corrected(self, correction: WheelCorrection) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Every leg's error (legs, 3), path (m: Σ|Δs'|) and heading change (rad: ΣΔθ') with the
        corrected increments (K1)–(K2)."""
        c = correction
        ds, dth = c.apply(self.ds, self.dth)
        e = self.errors((c.scale, c.heading_per_m, c.heading_scale), c.track_width)
        return e, np.add.reduceat(np.abs(ds), self.starts), np.add.reduceat(dth, self.starts)

    def errors(self, theta: ArrayLike, track_width: float | None, memo: dict | None = None) -> NDArray[np.float64]:
        """e = p(T_ref⁻¹ T_odo') (4.54) of every leg (legs, 3) with the correction ``theta``
        (``memo``: as for :meth:`errors_jacobian`)."""
        return self.errors_jacobian(theta, track_width, jacobian=False, memo=memo)[0]

    def errors_jacobian(self, theta: ArrayLike, track_width: float | None, jacobian: bool = True,
                        columns: ArrayLike | None = None, memo: dict | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:  # fmt: skip
        """The errors (legs, 3) and their exact derivatives (legs, 3, 3) with respect to (σ, κ, ψ).

        The re-integration is ``X = Σ Δs'ᵢ cos mᵢ``, ``Y = Σ Δs'ᵢ sin mᵢ``, ``Θ = Σ Δθ'ᵢ`` with the
        midpoint heading ``mᵢ = Σ_{j<i} Δθ'ⱼ + Δθ'ᵢ/2`` and (K1)–(K2) for Δs', Δθ'; so
        ``∂X/∂k = Σ (∂Δs'ᵢ cos mᵢ − Δs'ᵢ sin mᵢ ∂mᵢ)`` (and alike for Y), ``∂mᵢ`` the same running sum
        of ``∂Δθ'ⱼ``, and e = p(T_ref⁻¹ T') turns (∂X, ∂Y) by T_ref⁻¹'s rotation. ``columns`` (3 bools):
        the derivatives computed (a fit's free parameters; the others' columns are left 0).

        ``memo``: a dict of the caller's (one fit's) that keeps the last re-integration (its Δs', cos m,
        sin m and errors); a call at the same (σ, κ, ψ) and track width takes them from it instead of
        re-integrating (the same numbers: the cosines and sines are most of a call's time). The caller
        drops it with the fit, so the long arrays live no longer than the fit.
        """
        sg, ka, ps = (float(v) for v in theta)
        c2 = (track_width or 0.0) ** 2 / 4
        ds, dth = self.ds, self.dth
        key = np.array((sg, ka, ps, c2)).tobytes()  # by the bits (+0.0 and −0.0 differ)
        if memo is not None and memo.get("key") == key:
            dsp, cm, sm, e = memo["forward"]
            dsp_cm, dsp_sm = (dsp * cm, dsp * sm) if jacobian else (None, None)
        else:
            dsp = sg * ds + ka * (sg / ps) * c2 * dth  # (K1)
            dthp = ka * ds + ps * dth  # (K2)
            mid = self._before(dthp) + dthp / 2
            cm, sm = np.cos(mid), np.sin(mid)
            dsp_cm, dsp_sm = dsp * cm, dsp * sm
            x = np.add.reduceat(dsp_cm, self.starts)
            y = np.add.reduceat(dsp_sm, self.starts)
            th = np.add.reduceat(dthp, self.starts)
            e = p(self.T_ref_inv @ se2(x, y, th))
            if memo is not None:
                memo.clear()
                memo.update(key=key, forward=(dsp, cm, sm, e))
        if memo is not None:
            e = e.copy()  # the memo's own stays as computed
        if not jacobian:
            return e, None
        R = self.T_ref_inv[:, :2, :2]
        J = np.zeros((len(self.n), 3, 3))
        wanted = (True, True, True) if columns is None else tuple(bool(c) for c in columns)
        d_ds = (lambda: ds + ka / ps * c2 * dth, lambda: sg / ps * c2 * dth, lambda: -ka * sg / ps**2 * c2 * dth)  # ∂Δs'/∂(σ, κ, ψ)
        d_dth = (None, ds, dth)  # ∂Δθ'/∂(σ, κ, ψ): σ does not turn
        d_mid = (None, *self._mids()) if wanted[1] or wanted[2] else (None, None, None)  # ∂m/∂(σ, κ, ψ)
        for k in range(3):
            if not wanted[k]:
                continue
            dsk = d_ds[k]()
            if d_dth[k] is None:
                dx = np.add.reduceat(dsk * cm, self.starts)
                dy = np.add.reduceat(dsk * sm, self.starts)
                dt = np.zeros(len(self.n))
            else:
                dm = d_mid[k]
                dx = np.add.reduceat(dsk * cm - dsp_sm * dm, self.starts)
                dy = np.add.reduceat(dsk * sm + dsp_cm * dm, self.starts)
                dt = np.add.reduceat(d_dth[k], self.starts)
            J[:, 0, k] = R[:, 0, 0] * dx + R[:, 0, 1] * dy
            J[:, 1, k] = R[:, 1, 0] * dx + R[:, 1, 1] * dy
            J[:, 2, k] = dt
        return e, J


_Legs = WheelLegs  # the name the module used before


def fit_wheel_correction(
    T_odo: Sequence[ArrayLike] | WheelLegs,
    T_ref: Sequence[ArrayLike] | None,
    clusters: Sequence,
    track_width: float | None = None,
    fit: Sequence[str] = PARAMETERS,
    *,
    start: WheelCorrection | None = None,
    q_per_m: ArrayLike | None = None,
    standard_errors: bool = True,
) -> WheelCalibration:
    """Fit (σ, κ, ψ) of (K1)–(K2) to legs.

    Parameters
    ----------
    T_odo : per leg, the odometry's poses (n_i, 3, 3) from the leg start (``T_odo[0] = I``); or the
        legs as :class:`WheelLegs` (then ``T_ref`` is None).
    T_ref : per leg, the reference's motion over the leg (3, 3), eqs. (4.47)–(4.51), in the same
        (base_link) frame.
    clusters : per leg, its independent unit (bag or session name): the standard errors are
        clustered by it.
    track_width : the odometry's nominal track width (m), for the (K1) coupling term; None drops it.
    fit : the parameters to fit; the others stay nominal.
    start : the starting values (default nominal): a refit of a subset of legs (a held-out fold)
        from the pooled estimate, by Gauss–Newton steps with the exact Jacobian (quadratic convergence
        from within a few standard errors: two or three steps).
    q_per_m : fixed weights ``(Q d)⁻¹`` (3, 3, per metre) instead of the two passes that estimate
        them (a fold's refit with the pooled fit's Q).
    standard_errors : False skips the cluster-robust covariance (``cov`` NaN).

    Returns
    -------
    WheelCalibration
    """
    from scipy.optimize import least_squares  # here: only a fit needs scipy

    if isinstance(T_odo, WheelLegs):
        legs = T_odo
        if len(legs) != len(clusters) or len(legs) == 0:
            raise JouError("legs", "need as many clusters as legs, and at least one leg")
    else:
        if T_ref is None or not (len(T_odo) == len(T_ref) == len(clusters)) or len(T_odo) == 0:
            raise JouError("legs", "need as many odometry tracks, reference motions and clusters as legs, and at least one leg")
        legs = WheelLegs(T_odo, T_ref)
    dist = legs.distance
    sq = np.sqrt(dist)[:, None]
    free = np.array([name in fit for name in PARAMETERS])
    notes = []
    if free[2] and legs.turn.sum() < 0.5:  # less than half a radian of turning in all: ψ is not seen
        free[2] = False
        notes.append(f"heading scale not determined (the legs turn {legs.turn.sum():.2f} rad in all): kept at 1")
    if (free[0] or free[1]) and dist.sum() < 1.0:
        free[:2] = False
        notes.append(f"scale and heading drift not determined (the legs drive {dist.sum():.2f} m in all): kept nominal")
    theta0 = np.array([1.0, 0.0, 1.0])
    memo: dict = {}  # the last re-integration, for the calls at the same parameters (errors_jacobian)
    e0 = legs.errors(theta0, track_width, memo) if (standard_errors or q_per_m is None) else None  # a fold's refit needs neither
    theta = theta0.copy()
    if start is not None:
        theta[free] = np.array([start.scale, start.heading_per_m, start.heading_scale])[free]
    if q_per_m is not None:
        W = np.linalg.inv(np.asarray(q_per_m, float) + 1e-18 * np.eye(3))
        passes = 1
    else:  # pass 1: weights from a robust per-component scale of the nominal errors per √metre
        scale = np.median(np.abs(e0) / sq, axis=0) / 0.6745
        W = np.diag(1.0 / np.maximum(scale, 1e-9) ** 2)
        passes = 2
    k = int(free.sum())
    cache: dict = {}

    def eval_at(x, L):
        """Whitened residuals (legs·3,) and their exact Jacobian (legs·3, k) at the free parameters x."""
        key = (tuple(np.asarray(x, float)), id(L))
        if key not in cache:
            full = theta0.copy()
            full[free] = x
            e, J = legs.errors_jacobian(full, track_width, columns=free, memo=memo)
            r = (e / sq) @ L
            Jw = np.einsum("lci,cd->ldi", J[:, :, free] / sq[:, :, None], L)
            cache.clear()
            cache[key] = (r.ravel(), Jw.reshape(-1, k))
        return cache[key]

    for rnd in range(passes):  # feasible GLS: weights (Q d)⁻¹ with Q from the previous pass's residuals
        L = np.linalg.cholesky(W)
        if free.any() and (start is not None or rnd > 0):  # near the optimum: Gauss–Newton with the exact Jacobian
            x = theta[free].copy()
            for _ in range(5):
                r, Jw = eval_at(x, L)
                dx = np.linalg.solve(Jw.T @ Jw, -(Jw.T @ r))
                x = x + dx
                if np.all(np.abs(dx) <= 1e-10 * np.array([1.0, 0.01, 1.0])[free]):
                    break
            theta[free] = x
        elif free.any():
            sol = least_squares(lambda x, L=L: eval_at(x, L)[0], theta[free], jac=lambda x, L=L: eval_at(x, L)[1],
                                x_scale=np.array([1.0, 0.01, 1.0])[free], xtol=1e-12, ftol=1e-12, gtol=1e-12)  # fmt: skip
            theta[free] = sol.x
        if e0 is None:  # a fold's refit with fixed weights: no residual covariance, no RMS
            Q = np.asarray(q_per_m, float)
            continue
        e = legs.errors(theta, track_width, memo)
        Q = (e / sq).T @ (e / sq) / max(len(e) - k, 1)
        W = np.linalg.inv(Q + 1e-18 * np.eye(3))
    cov = np.zeros((3, 3))
    ids, g = np.unique(np.asarray([str(c) for c in clusters]), return_inverse=True)
    G = len(ids)
    if free.any() and not standard_errors:
        cov[:] = np.nan
    elif free.any():
        L = np.linalg.cholesky(W)
        r, Jw = eval_at(theta[free], L)
        r, Jw = r.reshape(-1, 3), Jw.reshape(-1, 3, k)  # (legs, 3), (legs, 3, k)
        bread = np.linalg.inv(np.einsum("lci,lcj->ij", Jw, Jw))
        if G >= 2:
            score = np.einsum("lci,lc->li", Jw, r)
            S = np.zeros((G, k))
            np.add.at(S, g, score)
            meat = S.T @ S * G / (G - 1)
            sub = bread @ meat @ bread
        else:
            sub = np.full((k, k), np.nan)
            notes.append("one cluster only: no cluster-robust uncertainty (give several bags or sessions)")
        idx = np.flatnonzero(free)
        cov[np.ix_(idx, idx)] = sub
    if e0 is None:
        rms_before = rms_after = np.full(3, np.nan)
    else:
        rms_before = np.sqrt(np.mean(e0**2, axis=0))
        rms_after = np.sqrt(np.mean(legs.errors(theta, track_width, memo) ** 2, axis=0))
    corr = WheelCorrection(*theta, track_width=track_width)
    return WheelCalibration(corr, cov, tuple(bool(f) for f in free), len(dist), G, Q, rms_before, rms_after, notes)
