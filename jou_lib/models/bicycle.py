"""The systematic error of a car-like robot's odometry: a bicycle model's speed scale, steering scale
and steering offset from legs measured against a reference (what ``jou calibrate`` corrects for a
setup with ``kinematics: {type: car-like}``).

A car's odometry integrates its speed ``v`` (m/s) and its road-wheel angle ``δ`` (rad, the virtual
front wheel of the bicycle model) over each interval between two samples:

    Δs = v̄ Δt,   Δθ = Δs · tan δ̄ / L                                 (B1)

with the wheelbase ``L`` (m) and the interval's mean speed and angle (the trapezoid of the two
samples). The road-wheel angle comes from a steering reading ``s`` (a steering-wheel angle, or the
road-wheel angle itself) through the steering factor ``F`` (steering-wheel angle per road-wheel
angle; 1 for a road-wheel reading) and the offset ``o`` (rad of road-wheel angle): ``δ = s/F − o``
(:func:`road_wheel_angle`). If the true speed is ``σ`` times the reported one and the true
road-wheel angle is ``k (δ − δ₀)`` — a steering factor ``F/k`` instead of ``F``, and the car driving
straight at the reported angle ``δ₀`` —, the true increments follow from the reported ones:

    Δs' = σ Δs,   δ' = k (δ − δ₀),   Δθ' = Δs' tan δ' / L               (B2)

with ``δ = atan(L Δθ / Δs)`` recovered from each reported interval (exact for an odometry
integrated by (B1)). The corrected setup values are ``F' = F/k`` and ``o' = k (o + δ₀)``, so that
``s/F' − o' = k (s/F − o − δ₀)``; the speed scale multiplies the speed (a wheel radius ``σ r``).
The wheelbase is not fitted, and with the steering scale fitted it cannot be from these data: the
odometry's curvature is ``tan(δ)/L`` and a leg measures only the curvature driven, so a wheelbase
``L' = L/λ`` is the steering scale's ``tan(k δ) ≈ λ tan δ`` exactly at small angles, and the two
differ by ``(k² − 1) δ³/3`` only (≈ 0.1 mrad of road-wheel angle at 0.15 rad and a 5 % error):
telling them apart needs an observable of the length itself (the distance between the axles, or the
front axle's path), which neither the odometry nor a reference of base_link gives. A wrong wheelbase
is therefore corrected *as* a steering factor (``F/k``): the car drives the curvature the corrected
factor and the nominal wheelbase give, which is all the odometry uses.

**Slip** (B3). A car at speed slips: its rear axle's velocity points outward of the turn by a sideslip
angle ``β = c · a_y`` proportional to the lateral acceleration ``a_y = v ω`` (a linear tyre; the yaw
rate is the kinematic one, a neutral-steer car), i.e. a lateral displacement of base_link, in each
interval, of

    Δl' = −c · v'² · Δθ'                                              (B3)

with ``v'`` the interval's true speed. The odometry integrated from speed and steering has no such
term. ``c`` (rad per m/s², :data:`PARAMETERS`' ``slip``) is fitted with the others where the legs'
lateral acceleration determines it (:data:`MIN_LATERAL_ACCEL`; the legs' durations given): ``v'`` is
the leg's mean speed ``σ · path/duration`` (the odometry's samples carry no stamps here; exact for a
leg driven at one speed). It is told from the steering scale by the legs' heading errors (a slip moves
a leg's end sideways, it does not turn it). It is *not* told from an error ``δx`` of the body's lever
arm along base_link's x, which moves a turning leg's end sideways by ``Δθ · δx`` as a slip does by
``c v² Δθ``: at one speed the two are one; with the body fixed from a no-slip estimate (which takes up
the slip as ``δx = −c v̄²``) the slip fitted is only what the speeds' spread about ``v̄`` shows — the
body is to be estimated with its slip (:mod:`jou_lib.pipeline.body_offset`).

To first order (small angles) (B2) is the differential drive's (K2) of
:mod:`jou_lib.models.kinematics` with the heading scale ``ψ = σk`` and the heading drift
``κ = −σkδ₀/L`` per metre; the bicycle model keeps the tangent and states the parameters a car's
steering is set by.

The re-integration is exact for arcs (a constant speed and angle over each interval: the chord
``Δs' · sin(Δθ'/2)/(Δθ'/2)`` along the half turn), as :func:`jou_lib.importers.arcs.integrate_arcs`
integrates; :class:`BicycleLegs` holds every leg's increments end to end and gives the legs' end
errors ``e = p(T_ref⁻¹ T_odo')`` (eq. 4.54) and their exact derivatives with respect to
(σ, k, δ₀); :func:`fit_bicycle` fits them by feasible generalised least squares with
cluster-robust standard errors, as :func:`jou_lib.models.kinematics.fit_wheel_correction` does for
a differential drive. Pure math: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.geometry import p, se2, se2_inv
from ..errors import JouError
from .kinematics import FittedCorrection, odometry_increments

__all__ = ["PARAMETERS", "MAX_STEER_RAD", "BicycleCorrection", "BicycleCalibration", "BicycleLegs", "MIN_LATERAL_ACCEL", "road_wheel_angle",
           "bicycle_increments", "integrate_bicycle", "fit_bicycle", "whitened", "corrected_setup"]

#: The fitted parameters, in this order: speed scale σ, steering scale k, steering offset δ₀ (rad),
#: slip c (rad of sideslip per m/s² of lateral acceleration, positive outward of the turn, (B3)).
PARAMETERS = ("speed_scale", "steering_scale", "steering_offset", "slip")
#: A recovered road-wheel angle is kept within ±this (rad, 80°): an interval that turns without
#: moving (a car cannot) would give ±90°, where tan is unbounded.
MAX_STEER_RAD = math.radians(80.0)


@dataclass(frozen=True)
class BicycleCorrection:
    """(σ, k, δ₀) of (B2) and the slip c of (B3) for a wheelbase ``L`` (m, nominal, fixed)."""

    wheelbase: float
    speed_scale: float = 1.0
    steering_scale: float = 1.0
    steering_offset: float = 0.0
    slip: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.wheelbase) and self.wheelbase > 0):
            raise JouError("kinematics.wheelbase", f"must be a positive number of metres, got {self.wheelbase!r}")

    @property
    def theta(self) -> NDArray[np.float64]:
        return np.array([self.speed_scale, self.steering_scale, self.steering_offset, self.slip])


def road_wheel_angle(steering: ArrayLike, factor: float | None = None, offset: float = 0.0) -> NDArray[np.float64]:
    """The road-wheel angle ``δ = s/F − o`` (rad) of steering readings ``s`` (rad; ``F`` None: a
    road-wheel reading, F = 1)."""
    return np.asarray(steering, float) / (factor or 1.0) - offset


def bicycle_increments(stamp_s: ArrayLike, speed: ArrayLike, delta: ArrayLike, wheelbase: float,
                       speed_scale: float = 1.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """(B1): each interval's travel Δs (m) and turn Δθ (rad) from the speed (m/s, times
    ``speed_scale``) and road-wheel angle (rad) at its two ends (their means: the trapezoid)."""
    t, v, d = (np.asarray(a, float) for a in (stamp_s, speed, delta))
    ds = speed_scale * 0.5 * (v[1:] + v[:-1]) * np.diff(t)
    return ds, ds * np.tan(0.5 * (d[1:] + d[:-1])) / wheelbase


def integrate_bicycle(ds: ArrayLike, dtheta: ArrayLike) -> NDArray[np.float64]:
    """Poses (n + 1, 3, 3) from the origin, each interval an arc: the chord ``Δs·g(Δθ)`` along the
    half turn, ``g(u) = sin(u/2)/(u/2)`` (exact for a constant speed and angle over the interval)."""
    ds, dth = np.asarray(ds, float), np.asarray(dtheta, float)
    c = ds * _g(dth)[0]
    theta = np.concatenate([[0.0], np.cumsum(dth)])
    mid = theta[:-1] + dth / 2
    return se2(np.concatenate([[0.0], np.cumsum(c * np.cos(mid))]), np.concatenate([[0.0], np.cumsum(c * np.sin(mid))]), theta)


def _g(u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``g(u) = sin(u/2)/(u/2)`` (the chord of an arc per its length) and ``g'(u)``, by their series
    near 0."""
    h = 0.5 * np.asarray(u, float)
    small = np.abs(h) < 1e-4
    hs = np.where(small, 1.0, h)
    g = np.where(small, 1 - h**2 / 6, np.sin(hs) / hs)
    dg = np.where(small, -h / 6, (hs * np.cos(hs) - np.sin(hs)) / hs**2 / 2)
    return g, dg


def corrected_setup(correction: BicycleCorrection, steering_factor: float | None, steering_offset: float,
                    speed_scale: float = 1.0) -> dict[str, float]:  # fmt: skip
    """The setup's kinematics corrected (module docstring): ``steering_factor F/k``, ``steering_offset
    k (o + δ₀)``, ``speed_scale σ·s``; ``F`` None is a road-wheel reading (F = 1)."""
    k = correction.steering_scale
    return {"steering_factor": (steering_factor or 1.0) / k, "steering_offset": k * (steering_offset + correction.steering_offset),
            "speed_scale": correction.speed_scale * speed_scale}  # fmt: skip


def _theta(theta: ArrayLike) -> tuple[float, float, float, float]:
    """(σ, k, δ₀, c) from θ of 4, or of 3 (σ, k, δ₀: no slip)."""
    t = [float(v) for v in theta]
    return (t[0], t[1], t[2], t[3] if len(t) > 3 else 0.0)


class BicycleLegs:
    """Every leg's reported intervals end to end — travel Δs (m, the arc) and road-wheel angle δ
    (rad, recovered by (B1)) — and its reference motion; :meth:`subset` selects legs. With the legs'
    durations ``duration_s`` (s) each interval carries its leg's reported mean speed squared
    ``speed2`` ((m/s)², for the slip (B3)); without, 0 (no slip can be fitted)."""

    def __init__(self, T_odo: Sequence[ArrayLike] | None, T_ref: Sequence[ArrayLike] | None, wheelbase: float = 1.0,
                 duration_s: ArrayLike | None = None) -> None:  # fmt: skip
        self.wheelbase = float(wheelbase)
        if T_odo is None:  # an empty shell for subset()
            return
        tracks = [np.asarray(T, float) for T in T_odo]
        if any(T.ndim != 3 or T.shape[1:] != (3, 3) or len(T) < 2 for T in tracks):
            raise ValueError("every leg's T_odo must be (n >= 2, 3, 3) poses")
        ds, dth, leg = [], [], []
        for i, T in enumerate(tracks):
            c, t = odometry_increments(T)
            ds.append(c / _g(t)[0])  # the chord back to the arc's length
            dth.append(t)
            leg.append(np.full(len(c), i))
        ds_all, dth_all, leg_all = np.concatenate(ds), np.concatenate(dth), np.concatenate(leg)
        moving = ds_all != 0
        n = np.bincount(leg_all[moving], minlength=len(tracks))
        first = np.concatenate([[0], np.cumsum([len(d) for d in ds])[:-1]]).astype(np.int64)
        moving[first[n == 0]] = True  # a leg that never moves keeps one interval
        ds_all, dth_all, leg_all = ds_all[moving], dth_all[moving], leg_all[moving]
        with np.errstate(divide="ignore", invalid="ignore"):
            delta = np.where(ds_all != 0, np.arctan(self.wheelbase * dth_all / np.where(ds_all != 0, ds_all, 1.0)), 0.0)
        #: intervals whose angle was clipped at ±MAX_STEER_RAD (they turned without moving enough)
        self.clipped = int(np.sum(np.abs(delta) > MAX_STEER_RAD))
        n_legs = np.bincount(leg_all, minlength=len(tracks)).astype(np.int64)
        speed2 = np.zeros(len(ds_all))
        if duration_s is not None:
            dur = np.asarray(duration_s, float)
            if dur.shape != (len(tracks),) or not np.all(dur > 0):
                raise ValueError("duration_s must give every leg a positive duration")
            path = np.bincount(leg_all, np.abs(ds_all), minlength=len(tracks))
            speed2 = ((path / dur) ** 2)[leg_all]
        self._set(n_legs, ds_all, np.clip(delta, -MAX_STEER_RAD, MAX_STEER_RAD),
                  se2_inv(np.stack([np.asarray(R, float) for R in T_ref])), speed2)  # fmt: skip

    def _set(self, n, ds, delta, T_ref_inv, speed2) -> None:
        self.n = n
        self.starts = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.int64)
        self.ds, self.delta, self.T_ref_inv, self.speed2 = ds, delta, T_ref_inv, speed2
        self.distance = np.maximum(np.add.reduceat(np.abs(ds), self.starts), 1e-6) if len(n) else np.zeros(0)

    def __len__(self) -> int:
        return len(self.n)

    def subset(self, rows: ArrayLike) -> BicycleLegs:
        """The legs ``rows`` (indices, in that order)."""
        rows = np.asarray(rows, dtype=np.int64)
        idx = np.concatenate([np.arange(self.starts[r], self.starts[r] + self.n[r]) for r in rows]) if len(rows) else np.zeros(0, np.int64)
        out = BicycleLegs(None, None, self.wheelbase)
        out.clipped = 0
        out._set(self.n[rows], self.ds[idx], self.delta[idx], self.T_ref_inv[rows], self.speed2[idx])
        return out

    def with_reference(self, T_ref: ArrayLike) -> BicycleLegs:
        """The same odometry against other reference motions (N, 3, 3): a fold's body frame."""
        out = BicycleLegs(None, None, self.wheelbase)
        out.clipped = self.clipped
        out._set(self.n, self.ds, self.delta, se2_inv(np.asarray(T_ref, float)), self.speed2)
        return out

    @property
    def steering_spread(self) -> float:
        """The distance-weighted standard deviation of the road-wheel angle over every interval (rad):
        the steering scale and offset are told apart only by legs driven at different angles."""
        w = np.abs(self.ds)
        if w.sum() <= 0:
            return 0.0
        m = float(np.sum(w * self.delta) / w.sum())
        return math.sqrt(float(np.sum(w * (self.delta - m) ** 2) / w.sum()))

    @property
    def lateral_accel_rms(self) -> float:
        """The distance-weighted RMS of the reported lateral acceleration ``v² tan δ / L`` over every
        interval (m/s²; 0 without durations): the slip (B3) is seen only where the car turns at speed."""
        w = np.abs(self.ds)
        if w.sum() <= 0:
            return 0.0
        a = self.speed2 * np.tan(self.delta) / self.wheelbase
        return math.sqrt(float(np.sum(w * a**2) / w.sum()))

    def increments(self, theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(B2): the corrected Δs' (m) and Δθ' (rad) of every interval for θ = (σ, k, δ₀[, c])."""
        sg, k, d0, _ = _theta(theta)
        dsp = sg * self.ds
        return dsp, dsp * np.tan(k * (self.delta - d0)) / self.wheelbase

    def corrected(self, correction: BicycleCorrection) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Every leg's error (legs, 3), path (m: Σ|Δs'|) and heading change (rad: ΣΔθ') with (B2)."""
        dsp, dthp = self.increments(correction.theta)
        return self.errors(correction.theta), np.add.reduceat(np.abs(dsp), self.starts), np.add.reduceat(dthp, self.starts)

    def errors(self, theta: ArrayLike) -> NDArray[np.float64]:
        """e = p(T_ref⁻¹ T_odo') (4.54) of every leg (legs, 3) for θ = (σ, k, δ₀[, c])."""
        return self.errors_jacobian(theta, jacobian=False)[0]

    def errors_jacobian(self, theta: ArrayLike, jacobian: bool = True) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """The errors (legs, 3) and their exact derivatives (legs, 3, 4) with respect to (σ, k, δ₀, c).

        The re-integration is ``X = Σ (aᵢ cos mᵢ − bᵢ sin mᵢ)``, ``Y = Σ (aᵢ sin mᵢ + bᵢ cos mᵢ)``,
        ``Θ = Σ Δθ'ᵢ`` with the chord ``aᵢ = Δs'ᵢ g(Δθ'ᵢ)``, the slip's sideways displacement
        ``bᵢ = Δl'ᵢ g(Δθ'ᵢ)`` (B3) and the half-turn heading ``mᵢ = Σ_{j<i} Δθ'ⱼ + Δθ'ᵢ/2``; so
        ``∂X = Σ (∂aᵢ cos mᵢ − ∂bᵢ sin mᵢ − (aᵢ sin mᵢ + bᵢ cos mᵢ) ∂mᵢ)`` (alike for Y) with
        ``∂a = ∂Δs' g + Δs' g' ∂Δθ'``, and e = p(T_ref⁻¹ T') turns (∂X, ∂Y) by T_ref⁻¹'s rotation.
        """
        sg, k, d0, cs = _theta(theta)
        L = self.wheelbase
        dsp, dthp = self.increments(theta)
        g, dg = _g(dthp)
        a = dsp * g
        V = self.speed2
        h, dh = dthp * g, g + dthp * dg  # b = −c σ² V h(Δθ')
        b = -cs * sg**2 * V * h
        rep = self.n

        def before(v):  # Σ_{j<i} v_j within each leg
            cum = np.cumsum(v)
            return cum - v - np.repeat((cum - v)[self.starts], rep)

        mid = before(dthp) + dthp / 2
        cm, sm = np.cos(mid), np.sin(mid)
        x, y = np.add.reduceat(a * cm - b * sm, self.starts), np.add.reduceat(a * sm + b * cm, self.starts)
        th = np.add.reduceat(dthp, self.starts)
        e = p(self.T_ref_inv @ se2(x, y, th))
        if not jacobian:
            return e, None
        sec2 = 1.0 / np.cos(k * (self.delta - d0)) ** 2
        zero = np.zeros_like(dsp)
        d_ds = (self.ds, zero, zero, zero)  # ∂Δs'/∂(σ, k, δ₀, c)
        d_dth = (dthp / sg if sg != 0 else self.ds * np.tan(k * (self.delta - d0)) / L,
                 dsp * sec2 * (self.delta - d0) / L, -dsp * sec2 * k / L, zero)  # ∂Δθ'/∂(σ, k, δ₀, c)  # fmt: skip
        d_b = [-cs * V * (sg**2 * dh * d_dth[j]) for j in range(3)] + [-(sg**2) * V * h]  # ∂b/∂(σ, k, δ₀, c)
        d_b[0] = d_b[0] - cs * V * 2 * sg * h
        R = self.T_ref_inv[:, :2, :2]
        J = np.zeros((len(self.n), 3, 4))
        for j in range(4):
            da = d_ds[j] * g + dsp * dg * d_dth[j]
            dm = before(d_dth[j]) + d_dth[j] / 2
            dx = np.add.reduceat(da * cm - d_b[j] * sm - (a * sm + b * cm) * dm, self.starts)
            dy = np.add.reduceat(da * sm + d_b[j] * cm + (a * cm - b * sm) * dm, self.starts)
            J[:, 0, j] = R[:, 0, 0] * dx + R[:, 0, 1] * dy
            J[:, 1, j] = R[:, 1, 0] * dx + R[:, 1, 1] * dy
            J[:, 2, j] = np.add.reduceat(d_dth[j], self.starts)
        return e, J


@dataclass
class BicycleCalibration(FittedCorrection):
    """The fitted (σ, k, δ₀, c) (a :class:`BicycleCorrection`, ``cov`` 4 × 4) and its cluster-robust
    uncertainty (:class:`jou_lib.models.kinematics.FittedCorrection`)."""


#: Below this distance-weighted spread of the road-wheel angle (rad) the steering scale is not told
#: from the offset: the legs were driven at one angle.
MIN_STEER_SPREAD_RAD = 0.01
#: Below this distance-weighted RMS lateral acceleration (m/s², :attr:`BicycleLegs.lateral_accel_rms`)
#: the slip (B3) is not fitted: a sideslip of a few mrad per m/s² moves a leg's end by less than the
#: odometry's own scatter there (and a car that hardly turns at speed hardly slips).
MIN_LATERAL_ACCEL = 0.5


def whitened(legs: BicycleLegs, cal: BicycleCalibration) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The fit's whitened residuals (legs, 3) and Jacobian (legs, 3, k free) at its optimum."""
    free = np.array(cal.free)
    Lw = np.linalg.cholesky(np.linalg.inv(np.asarray(cal.q_per_m, float) + 1e-18 * np.eye(3)))
    sq = np.sqrt(legs.distance)[:, None]
    e, J = legs.errors_jacobian(cal.correction.theta)
    return (e / sq) @ Lw, np.einsum("lci,cd->ldi", J[:, :, free] / sq[:, :, None], Lw)


def _determined(legs: BicycleLegs, fit: Sequence[str]) -> tuple[NDArray[np.bool_], list[str]]:
    free = np.array([name in fit for name in PARAMETERS])
    notes = []
    if legs.distance.sum() < 1.0 and free.any():
        free[:] = False
        notes.append(f"nothing determined (the legs drive {legs.distance.sum():.2f} m in all): kept nominal")
    spread = legs.steering_spread
    if free[1] and spread < MIN_STEER_SPREAD_RAD:
        free[1] = False
        notes.append(f"steering scale not determined (the legs' road-wheel angle spreads {math.degrees(spread):.2f}° only: "
                     "drive turns both ways and straight): kept at 1")  # fmt: skip
    if free[3]:
        a = legs.lateral_accel_rms
        if not a >= MIN_LATERAL_ACCEL:
            free[3] = False
            why = "the legs' durations are not known" if not np.any(legs.speed2) else (
                f"the legs' lateral acceleration is {a:.2f} m/s² rms, below {MIN_LATERAL_ACCEL:g}: turn at speed")
            notes.append(f"slip not determined ({why}): kept at 0")
    return free, notes


def fit_bicycle(legs: BicycleLegs, clusters: Sequence, fit: Sequence[str] = PARAMETERS, *, start: BicycleCorrection | None = None,
                q_per_m: ArrayLike | None = None, standard_errors: bool = True) -> BicycleCalibration:  # fmt: skip
    """Fit (σ, k, δ₀) of (B2) and the slip c of (B3) to legs (module docstring).

    Parameters
    ----------
    legs : BicycleLegs
    clusters : per leg, its independent unit: the standard errors are clustered by it (CR1, the
        sandwich with the scores summed per cluster, ``G/(G − 1)``).
    fit : the parameters fitted; the others stay nominal (σ = k = 1, δ₀ = c = 0).
    start : the starting values (a fold's refit from the pooled estimate).
    q_per_m : fixed weights ``(Q d)⁻¹`` (per metre) instead of the two passes that estimate them.
    standard_errors : False skips the covariance (NaN).
    """
    from scipy.optimize import least_squares  # here: only a fit needs scipy

    if len(legs) != len(clusters) or len(legs) == 0:
        raise JouError("legs", "need as many clusters as legs, and at least one leg")
    sq = np.sqrt(legs.distance)[:, None]
    free, notes = _determined(legs, fit)
    theta0 = np.array([1.0, 1.0, 0.0, 0.0])
    theta = theta0.copy() if start is None else np.where(free, start.theta, theta0)
    e0 = legs.errors(theta0)
    if q_per_m is not None:
        W, passes = np.linalg.inv(np.asarray(q_per_m, float) + 1e-18 * np.eye(3)), 1
    else:  # pass 1: a robust per-component scale of the nominal errors per √metre
        scale = np.median(np.abs(e0) / sq, axis=0) / 0.6745
        W, passes = np.diag(1.0 / np.maximum(scale, 1e-9) ** 2), 2
    k = int(free.sum())

    def resid(x, Lw, jac=False):
        full = theta0.copy()
        full[free] = x
        e, J = legs.errors_jacobian(full, jacobian=jac)
        if jac:
            return np.einsum("lci,cd->ldi", J[:, :, free] / sq[:, :, None], Lw).reshape(-1, k)
        return ((e / sq) @ Lw).ravel()

    Q = np.asarray(q_per_m, float) if q_per_m is not None else None
    for _ in range(passes):
        Lw = np.linalg.cholesky(W)
        if k:
            sol = least_squares(resid, theta[free], jac=lambda x, Lw=Lw: resid(x, Lw, True), args=(Lw,),
                                x_scale=np.array([1.0, 1.0, 0.01, 0.001])[free], xtol=1e-12, ftol=1e-12, gtol=1e-12)  # fmt: skip
            theta[free] = sol.x
        if q_per_m is None:
            e = legs.errors(theta)
            Q = (e / sq).T @ (e / sq) / max(len(e) - k, 1)
            W = np.linalg.inv(Q + 1e-18 * np.eye(3))
    ids, g = np.unique(np.asarray([str(c) for c in clusters]), return_inverse=True)
    G = len(ids)
    corr = BicycleCorrection(legs.wheelbase, *theta)
    cal = BicycleCalibration(corr, np.zeros((4, 4)), tuple(bool(f) for f in free), len(legs), G, Q, np.sqrt(np.mean(e0**2, axis=0)),
                             np.sqrt(np.mean(legs.errors(theta) ** 2, axis=0)), notes)  # fmt: skip
    if k and standard_errors and G >= 2:
        r, Jw = whitened(legs, cal)
        bread = np.linalg.inv(np.einsum("lci,lcj->ij", Jw, Jw))
        S = np.zeros((G, k))
        np.add.at(S, g, np.einsum("lci,lc->li", Jw, r))
        idx = np.flatnonzero(free)
        cal.cov[np.ix_(idx, idx)] = bread @ (S.T @ S * G / (G - 1)) @ bread
    elif k:
        cal.cov[np.ix_(np.flatnonzero(free), np.flatnonzero(free))] = np.nan
        if standard_errors:
            notes.append("one cluster only: no cluster-robust uncertainty (give several bags or sessions)")
    return cal
