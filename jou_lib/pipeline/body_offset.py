"""Where a tracked body sits on a differential-drive robot, from the motion: ``body_in_base``.

A motion-capture or laser tracker follows a body B (a marker set, a reflector triplet) rigidly
attached to the robot, not base_link itself. SPEC §5 states its pose in base_link as
``body_in_base: [x, y, yaw]`` (m, m, rad) — ``T_base_B = se2(x, y, yaw)``, so that
``p_B = p_base + R(θ_base) (x, y)`` and ``θ_B = θ_base + yaw``. This module estimates it from a log.

The constraint is the one every differential-drive (and, slip aside, skid-steer) base obeys: its
reference point — the midpoint of the wheel axle — has **no lateral velocity**. With ``u`` the
body's velocity in the body frame, ``ω`` the yaw rate and ``(bx, by, φ)`` the body's pose in
base_link, the base point's velocity in base_link is

    ``R(φ) u − ω J b = (v, 0)``,  ``J b = (−by, bx)``,

i.e. (lateral) ``sin φ · u_x + cos φ · u_y − ω bx = 0`` and (forward)
``cos φ · u_x − sin φ · u_y = v − ω by``.

* The lateral equation involves the tracker alone. For each candidate ``(sin φ, cos φ)`` it is
  linear in ``bx``; eliminating ``bx`` leaves a 2 × 2 symmetric eigenproblem whose smallest
  eigenvector is ``(sin φ, cos φ)`` (a constrained least squares, exact, no iteration). It
  determines ``φ`` up to π and ``bx`` (up to the same sign). ``bx`` needs turning while driving or
  turning in place; ``φ`` needs driving.
* The forward equation needs the base's speed ``v``, i.e. the wheel odometry on the tracker's
  clock: regressed as ``f = k · v_odo − ω by`` it gives ``by`` and the odometry's distance scale
  ``k`` (tracker metres per odometry metre), and resolves the π of ``φ`` (the base drives along +x
  when the wheels say forward). ``by`` needs turning in place (ω varying independently of v);
  without odometry ``by`` is not identified (reported 0) and the π is resolved by assuming the
  robot mostly drives forward.

**A vehicle that slips** (a car at speed: its rear axle's velocity points outward of the turn by a
sideslip angle ``β ≈ c · a_y`` proportional to the lateral acceleration ``a_y = v ω``, a linear tyre)
breaks the lateral equation: base_link's lateral velocity is ``−c v² ω``, not 0. Fitted without it, the
lever arm takes it up — ``bx`` comes out ``c v̄²`` too far back/forward (``v̄²`` the turns' mean squared
speed): on a car at 8 m/s with 3 mrad per m/s² a quarter of a metre. With ``slip=True``
(:func:`solve_body_in_base`) the lateral equation is

    ``sin φ · u_x + cos φ · u_y = bx · ω − c · q ω``,  ``q = (f + ω by)²``,

``q`` base_link's squared forward speed (``f`` the body's forward speed in base_link), and ``c`` is
fitted with ``bx`` (the eigenproblem projects both regressors out; ``q`` is updated from the previous
pass's ``φ`` and ``by``, three passes). Identifiability: ``φ`` still rests on straight driving (``ω =
0``: no lateral velocity there, slip or not); ``bx`` and ``c`` are told apart only by turns at different
speeds — on turns all driven at one speed (a constant-speed circle) ``q ω ∝ ω`` and only ``bx − c v²``
is fixed: then ``c`` is reported not determined and ``bx`` with the precision the jackknife gives
(large). The heading the reference gives (a pose reference: mocap, a dual-antenna receiver) is what
makes this possible: ``φ``, ``bx`` and ``c`` come from the reference alone.

Signals are derived on a uniform grid by Savitzky–Golay filters (:func:`scipy.signal.savgol_filter`)
as in :mod:`jou_lib.pipeline.clock`; standard errors by a delete-a-block jackknife (8 blocks), which allows
for the residuals' correlation in time, widened for what no block replicate sees: the yaw–x trade-off
of a motion with one curvature (:func:`_trade_off`) and, for x and y, the attenuation by the noise in
the yaw rate (:func:`_attenuation`).

:func:`leave_one_out_body_in_base` pools the rows of every log but one: the body offset a held-out
trial's reference would be given by the other trials alone, so that nothing of the held-out trial
enters the frame its errors are measured in. Pure numpy/scipy, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import savgol_coeffs, savgol_filter

from ..errors import JouError

__all__ = ["MIN_TURN_RMS", "MAX_SLIP_VIF", "BodyMotion", "BodyOffset", "body_motion", "solve_body_in_base", "estimate_body_in_base",
           "leave_one_out_body_in_base"]

_BLOCKS = 8

#: Below this rms yaw rate (rad/s) over the moving samples a log does not turn enough to locate the
#: body's x and y (the PHIL trial 6, straight driving, has 0.015 rad/s; the others 0.2–0.6).
MIN_TURN_RMS = 0.05
#: ``slip=True``: beyond this variance inflation of the slip's regressor ``q ω`` against the yaw rate
#: ``ω`` (uncentred, ``1/(1 − ρ²)``) the turns are driven at too nearly one speed to tell a slip from
#: the lever arm ``bx``: the slip is not determined (VIF 100: the turns' squared speeds vary by about 10 %).
MAX_SLIP_VIF = 100.0


@dataclass(frozen=True)
class BodyMotion:
    """Per-sample rows of the two constraints, from one log (see :func:`body_motion`).

    Attributes
    ----------
    ux, uy : (m,) the body's velocity in its own frame (m/s)
    w : (m,) yaw rate (rad/s)
    v_odo : (m,) or None — the odometry's signed speed on the tracker's clock (m/s)
    where : str
    w_noise_var : float
        The variance ((rad/s)²) of the tracker's yaw noise in ``w`` (its white noise through the
        derivative filter; 0 when not known): for the precision of x only (:func:`solve_body_in_base`).
    """

    ux: NDArray[np.float64]
    uy: NDArray[np.float64]
    w: NDArray[np.float64]
    v_odo: NDArray[np.float64] | None
    where: str
    w_noise_var: float = 0.0


@dataclass(frozen=True)
class BodyOffset:
    """The body's pose in base_link and how well the log determines it.

    Attributes
    ----------
    x, y : float, m
    yaw : float, rad, in (−π, π]
    sd_x, sd_y, sd_yaw : float
        Jackknife standard errors, widened by the yaw–x trade-off and the yaw-rate noise's attenuation
        (module docstring; ``nan`` for ``y`` when it is not identified).
    x_identified : bool
        False when the log hardly turns (rms yaw rate below :data:`MIN_TURN_RMS`): then ``x`` (and
        ``y``) are 0 by convention, not estimates.
    y_identified : bool
        False without odometry or without turning (then ``y`` is 0 by convention, not an estimate).
    scale : float
        Tracker distance per odometry distance (``k``), ``nan`` without odometry.
    lateral_rms : float
        RMS of the lateral residual (m/s): the base point's lateral speed left unexplained (slip,
        tracker noise, timing).
    n_samples : int
        Moving samples used.
    slip, sd_slip : float
        ``slip=True`` only: base_link's sideslip angle per unit lateral acceleration (rad per m/s²,
        positive outward of the turn; module docstring) and its jackknife standard error; 0 and
        ``nan`` when not fitted.
    slip_identified : bool
        True when the slip was fitted and the turns' speeds vary enough to tell it from ``bx``
        (:data:`MAX_SLIP_VIF`).
    slip_note : str
        ``slip=True`` but the slip not told from ``bx``: why (then ``x`` is the no-slip estimate, which
        takes up a slip ``c`` as ``−c v̄²``).
    """

    x: float
    y: float
    yaw: float
    sd_x: float
    sd_y: float
    sd_yaw: float
    x_identified: bool
    y_identified: bool
    scale: float
    lateral_rms: float
    n_samples: int
    slip: float = 0.0
    sd_slip: float = math.nan
    slip_identified: bool = False
    slip_note: str = ""

    @property
    def body_in_base(self) -> list[float]:
        """``[x, y, yaw]`` as a setup file (SPEC §5) writes it."""
        return [self.x, self.y, self.yaw]

    def summary(self) -> str:
        x = f"{self.x * 1e3:+.1f} ± {self.sd_x * 1e3:.1f} mm" if self.x_identified else "not identified (0: no turning)"
        y = f"{self.y * 1e3:+.1f} ± {self.sd_y * 1e3:.1f} mm" if self.y_identified else "not identified (0)"
        k = f", odometry distance scale {self.scale:.4f}" if math.isfinite(self.scale) else ""
        if self.slip_identified:
            k += f", slip {self.slip * 1e3:+.2f} ± {self.sd_slip * 1e3:.2f} mrad per m/s²"
        elif self.slip_note:
            k += f"; {self.slip_note}"
        return (
            f"body_in_base x {x}, y {y}, yaw "
            f"{math.degrees(self.yaw):+.2f} ± {math.degrees(self.sd_yaw):.2f} deg "
            f"({self.n_samples} moving samples, lateral residual {self.lateral_rms * 1e3:.1f} mm/s{k})"
        )


def _white_sd(x: NDArray) -> float:
    """Robust 1σ of the white noise on a smooth sampled series: the third differences (variance 20 σ²
    for white noise, a bounded jerk negligible at tracker rates) by the normalised MAD (as
    ``jou_lib.pipeline.clock.noise_sd``, which a sibling stage may not import)."""
    d = np.diff(x, n=3)
    d = d[np.isfinite(d)]
    if len(d) < 5:
        return math.nan
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(20.0))


def body_motion(
    ref_t_ns: ArrayLike,
    ref_pose: ArrayLike,
    *,
    odo_t_ns: ArrayLike | None = None,
    odo_distance: ArrayLike | None = None,
    clock_offset_ns: int = 0,
    smooth_s: float = 0.1,
    min_motion: tuple[float, float] = (0.02, 0.1),
    where: str = "reference",
) -> BodyMotion:
    """The constraint rows of one log: body-frame velocity, yaw rate and (optionally) odometry speed.

    Parameters
    ----------
    ref_t_ns : int array, shape (m,)
        The tracker's stamps (ns, its own clock), strictly increasing.
    ref_pose : array, shape (m, 3)
        ``[x, y, yaw]`` of the body in the tracker's world frame (m, m, rad).
    odo_t_ns : int array, shape (n,), optional
        The odometry's stamps (ns, the odometry's clock).
    odo_distance : array, shape (n,), optional
        The odometry's signed driven distance since its start (m), e.g. the cumulative sum of the
        wheel increments.
    clock_offset_ns : int
        Added to the tracker's stamps to put them on the odometry's clock (SPEC §5).
    smooth_s : float
        Savitzky–Golay window (s) of the derivatives.
    min_motion : (float, float)
        ``(min_speed, min_yaw_rate)``: a sample is used when the body moves faster than ``min_speed``
        (m/s) or turns faster than ``min_yaw_rate`` (rad/s); standing still says nothing.
    where : str
        For errors.
    """
    P = np.asarray(ref_pose, dtype=float)
    t = np.asarray(ref_t_ns)
    if P.ndim != 2 or P.shape[1] != 3 or len(t) != len(P) or len(P) < 5:
        raise JouError(where, f"reference poses must have shape (n >= 5, 3) with one stamp each, got {P.shape}")
    if t.dtype.kind not in "iu" or np.any(np.diff(t) <= 0):
        raise JouError(where, "reference stamps must be strictly increasing integer nanoseconds")
    if not np.all(np.isfinite(P)):
        raise JouError(where, "reference poses are not all finite")
    t = t.astype(np.int64)
    h = float(np.median(np.diff(t))) * 1e-9
    ts = (t - t[0]) * 1e-9
    grid = np.arange(0.0, ts[-1] + 0.5 * h, h)
    w = max(5, int(round(smooth_s / h)) | 1)
    if len(grid) < 2 * w:
        raise JouError(where, f"too short for the body offset: {len(grid)} samples")
    x, y, th = (np.interp(grid, ts, c) for c in (P[:, 0], P[:, 1], np.unwrap(P[:, 2])))
    vx, vy, om = (savgol_filter(c, w, 2, deriv=1, delta=h) for c in (x, y, th))
    c, s = np.cos(th), np.sin(th)
    ux, uy = c * vx + s * vy, -s * vx + c * vy
    # grid samples that a gap in the raw data would falsify, and the filter's edges, are not used
    gap = 3.0 * h
    j = np.clip(np.searchsorted(ts, grid, side="right"), 1, len(ts) - 1)
    ok = (ts[j] - ts[j - 1]) <= gap
    ok[: w // 2 + 1] = False
    ok[-(w // 2 + 1) :] = False
    v_odo = None
    if (odo_t_ns is None) != (odo_distance is None):
        raise ValueError("give both odo_t_ns and odo_distance, or neither")
    if odo_t_ns is not None:
        to = np.asarray(odo_t_ns).astype(np.int64)
        so = np.asarray(odo_distance, dtype=float)
        if len(to) != len(so) or len(to) < 2 or np.any(np.diff(to) <= 0):
            raise JouError(where, "odometry stamps must be strictly increasing, one per distance")
        tg = grid + (t[0] + int(clock_offset_ns) - to[0]) * 1e-9  # grid on the odometry's clock
        ok &= (tg >= 0.0) & (tg <= (to[-1] - to[0]) * 1e-9)
        d = np.interp(tg, (to - to[0]) * 1e-9, so)
        v_odo = savgol_filter(d, w, 2, deriv=1, delta=h)
    min_speed, min_yaw_rate = min_motion
    moving = ok & ((np.hypot(vx, vy) > min_speed) | (np.abs(om) > min_yaw_rate))
    yaw_sd = _white_sd(np.unwrap(P[:, 2]))  # the tracker's white yaw noise, through the filter's gain
    gain = float(np.linalg.norm(savgol_coeffs(w, 2, deriv=1, delta=h)))
    w_noise_var = (yaw_sd * gain) ** 2 if math.isfinite(yaw_sd) else 0.0
    return BodyMotion(ux[moving], uy[moving], om[moving], None if v_odo is None else v_odo[moving], where, w_noise_var)


def _solve(ux: NDArray, uy: NDArray, w: NDArray, v: NDArray | None) -> tuple[float, float, float, float, float, float]:
    """(x, y, yaw, scale, lateral_rms, sign-resolved) of stacked rows; y = scale = nan without v."""
    ww = float(w @ w)

    def perp(a: NDArray) -> NDArray:  # remove the part explained by bx·ω
        return a - w * (float(w @ a) / ww) if ww > 0 else a

    px, py = perp(ux), perp(uy)
    G = np.array([[px @ px, px @ py], [px @ py, py @ py]])
    evals, evecs = np.linalg.eigh(G)
    sphi, cphi = evecs[:, 0]  # smallest eigenvalue: minimises |sinφ px + cosφ py|²
    phi = math.atan2(sphi, cphi)
    # resolve φ vs φ + π by the sense of driving
    f = math.cos(phi) * ux - math.sin(phi) * uy
    if v is not None:
        flip = float(f @ v) < 0
    else:
        flip = float(np.sum(f)) < 0
    if flip:
        phi = phi + math.pi if phi <= 0 else phi - math.pi
    s, c = math.sin(phi), math.cos(phi)
    lat = s * ux + c * uy
    bx = float(w @ lat) / ww if ww > 0 else 0.0
    rms = float(np.sqrt(np.mean((lat - w * bx) ** 2)))
    if v is None:
        return bx, math.nan, phi, math.nan, rms, 0.0
    f = c * ux - s * uy
    A = np.stack([v, -w], axis=1)
    (k, by), *_ = np.linalg.lstsq(A, f, rcond=None)
    return bx, float(by), phi, float(k), rms, 1.0


def _slip_rows(ux: NDArray, uy: NDArray, w: NDArray, phi: float, by: float) -> NDArray:
    """The slip's regressor ``−q ω`` (module docstring) at the yaw ``phi`` and the lateral offset ``by``."""
    f = math.cos(phi) * ux - math.sin(phi) * uy
    return -((f + w * by) ** 2) * w


def _solve_slip(ux: NDArray, uy: NDArray, w: NDArray, v: NDArray | None) -> tuple[float, float, float, float, float, float]:
    """(x, y, yaw, scale, lateral_rms, slip) of stacked rows with base_link's lateral velocity ``−c q ω``
    (module docstring): :func:`_solve`'s eigenproblem with both ``ω`` and ``−q ω`` projected out, ``q``
    from the previous pass (the first from the no-slip solution), three passes."""
    bx, by, phi, k, _, _ = _solve(ux, uy, w, v)
    slip = 0.0
    for _ in range(3):
        A = np.stack([w, _slip_rows(ux, uy, w, phi, by if math.isfinite(by) else 0.0)], axis=1)
        Q, _ = np.linalg.qr(A)
        px, py = ux - Q @ (Q.T @ ux), uy - Q @ (Q.T @ uy)
        G = np.array([[px @ px, px @ py], [px @ py, py @ py]])
        sphi, cphi = np.linalg.eigh(G)[1][:, 0]
        phi = math.atan2(sphi, cphi)
        f = math.cos(phi) * ux - math.sin(phi) * uy
        if (float(f @ v) if v is not None else float(np.sum(f))) < 0:
            phi = phi + math.pi if phi <= 0 else phi - math.pi
        sn, cs = math.sin(phi), math.cos(phi)
        lat = sn * ux + cs * uy
        (bx, slip), *_ = np.linalg.lstsq(A, lat, rcond=None)
        if v is not None:
            (k, by), *_ = np.linalg.lstsq(np.stack([v, -w], axis=1), cs * ux - sn * uy, rcond=None)
    rms = float(np.sqrt(np.mean((lat - A @ np.array([bx, slip])) ** 2)))
    return float(bx), float(by), phi, float(k), rms, float(slip)


def _slip_vif(ux: NDArray, uy: NDArray, w: NDArray, phi: float, by: float) -> float:
    """The variance inflation ``1/(1 − ρ²)`` of the slip's regressor against ``ω`` (uncentred): large
    where the turns are driven at one speed (:data:`MAX_SLIP_VIF`)."""
    r = _slip_rows(ux, uy, w, phi, by if math.isfinite(by) else 0.0)
    ww, rr = float(w @ w), float(r @ r)
    if ww <= 0.0 or rr <= 0.0:
        return math.inf
    rho2 = float(w @ r) ** 2 / (ww * rr)
    return 1.0 / max(1.0 - rho2, 1e-300)


def _wrap(a: NDArray | float) -> NDArray | float:
    return np.arctan2(np.sin(a), np.cos(a))


def _trade_off(ux: NDArray, uy: NDArray, w: NDArray, phi: float) -> float:
    """``√VIF`` of the yaw–x trade-off of the rows: the factor by which the stated standard errors of
    the yaw and x are widened beyond the jackknife's.

    The lateral equation's derivatives in ``(φ, bx)`` are the body's forward speed in base_link
    ``f = cos φ · u_x − sin φ · u_y`` and ``−ω``; ``ρ`` is their uncentred correlation over the rows
    and ``VIF = 1/(1 − ρ²)``. Where the motion shows one curvature only (a steady circle) ``f`` and
    ``ω`` are proportional, ρ → 1, and only a combination of yaw and x is fixed: along the other the
    estimate is pinned by the tracker's noise (errors in the variables: the same in every block, so
    that the delete-a-block jackknife, which sees the blocks' scatter, not that bias, states a
    precision the truth escapes — on a simulated 1.5-turn circle the yaw's error is 2 jackknife σ on
    average, benchmarks/coverage_sessions.py). The widening by √VIF is an allowance for that bias,
    large where the trade-off is (×45 on such a circle, so that the bag is refused) and ≈ 1 where
    straight driving or both turning directions separate yaw from x (a calibration run: 1.001);
    with one turning direction and straight driving in equal parts it is about √2, conservative.
    Without turning (ω ≡ 0) it is 1.
    """
    ww = float(w @ w)
    f = math.cos(phi) * ux - math.sin(phi) * uy
    ff = float(f @ f)
    if ww <= 0.0 or ff <= 0.0:
        return 1.0
    rho2 = min(float(f @ w) ** 2 / (ff * ww), 1.0 - 1e-12)
    return 1.0 / math.sqrt(1.0 - rho2)


def _trade_off_slip(ux: NDArray, uy: NDArray, w: NDArray, phi: float, by: float) -> float:
    """:func:`_trade_off` with the slip: ``√VIF`` of the forward speed ``f`` against both regressors
    of the lateral equation, ``ω`` and ``−q ω`` (the multiple uncentred R² of ``f`` on them)."""
    f = math.cos(phi) * ux - math.sin(phi) * uy
    A = np.stack([w, _slip_rows(ux, uy, w, phi, by if math.isfinite(by) else 0.0)], axis=1)
    ff = float(f @ f)
    if ff <= 0.0 or not np.any(A):
        return 1.0
    Q, _ = np.linalg.qr(A)
    rho2 = min(float(np.sum((Q.T @ f) ** 2)) / ff, 1.0 - 1e-12)
    return 1.0 / math.sqrt(1.0 - rho2)


def _attenuation(motions: Sequence[BodyMotion], w: NDArray, v: NDArray | None = None) -> float:
    """The relative bias of x (or, with ``v``, of y) from the noise in the yaw rate it is regressed on
    (errors in the variables): the coefficient comes out ``(1 − a)`` times its value on average,
    ``a = Σ var(δω) / Σ ω⊥²`` over the rows, ``var(δω)`` each log's :attr:`BodyMotion.w_noise_var`
    and ``ω⊥`` the yaw rate (less its part along the odometry's speed ``v`` for y, regressed on both).
    No replicate of the rows sees a bias that is the same in every block; pooled over many bags (a
    session) the jackknife's σ falls below it (on simulated sessions about 0.06 % of x and 0.07 % of
    y, near 2 σ: benchmarks/coverage_sessions.py), so the stated σ adds ``a · |coefficient|`` in
    quadrature."""
    w_perp = w if v is None or not float(v @ v) > 0.0 else w - v * (float(v @ w) / float(v @ v))
    ww = float(w_perp @ w_perp)
    if ww <= 0.0:
        return 0.0
    return sum(len(m.w) * m.w_noise_var for m in motions) / ww


def _jackknife_sd(a: NDArray) -> float:
    return math.sqrt((_BLOCKS - 1) / _BLOCKS * float(np.sum((a - a.mean()) ** 2)))


def _solve_body_slipping(motions: Sequence[BodyMotion], ux: NDArray, uy: NDArray, w: NDArray, v: NDArray | None) -> BodyOffset | None:
    """:func:`solve_body_in_base` with the slip fitted (module docstring); None where the turns' speeds
    do not tell the slip from the lever arm (:data:`MAX_SLIP_VIF`)."""
    n = len(ux)
    bx, by, phi, k, rms, c = _solve_slip(ux, uy, w, v)
    if not _slip_vif(ux, uy, w, phi, by) <= MAX_SLIP_VIF:
        return None
    block = np.minimum((np.arange(n) * _BLOCKS) // n, _BLOCKS - 1)
    rows = []
    for b in range(_BLOCKS):
        keep = block != b
        e = _solve_slip(ux[keep], uy[keep], w[keep], None if v is None else v[keep])
        rows.append((e[0], e[1], e[2], e[5]))
    E = np.array(rows)
    E[:, 2] = phi + _wrap(E[:, 2] - phi)
    widen = _trade_off_slip(ux, uy, w, phi, by)
    r = _slip_rows(ux, uy, w, phi, by if math.isfinite(by) else 0.0)
    sd_x = math.hypot(widen * _jackknife_sd(E[:, 0]), _attenuation(motions, w, r) * bx)
    y_ok = v is not None
    sd_y = math.hypot(_jackknife_sd(E[:, 1]), _attenuation(motions, w, v) * by) if y_ok else math.nan
    return BodyOffset(
        x=bx, y=by if y_ok else 0.0, yaw=float(_wrap(phi)), sd_x=sd_x, sd_y=sd_y, sd_yaw=widen * _jackknife_sd(E[:, 2]),
        x_identified=True, y_identified=y_ok, scale=k, lateral_rms=rms, n_samples=n, slip=c,
        sd_slip=_jackknife_sd(E[:, 3]), slip_identified=True,
    )  # fmt: skip


def solve_body_in_base(motions: Sequence[BodyMotion], where: str | None = None, *, slip: bool = False) -> BodyOffset:
    """``body_in_base`` from the rows of one or several logs of the same robot and body (pooled).

    With ``slip`` (a car-like robot) base_link may slip sideways in proportion to the lateral
    acceleration, and the slip is fitted with the lever arm where the turns' speeds tell them apart
    (module docstring; else the no-slip estimate, ``slip_identified`` False). Without it, the estimate
    is the no-slip one, as it always was.

    Raises
    ------
    JouError
        Too few moving samples; no driving (φ undetermined); odometry given for some logs but
        not for others. Without turning, x and y are reported as not identified.
    """
    if not motions:
        raise ValueError("no motion given")
    where = where or motions[0].where
    has_v = [m.v_odo is not None for m in motions]
    if any(has_v) and not all(has_v):
        raise JouError(where, "give the odometry for every log or for none")
    ux = np.concatenate([m.ux for m in motions])
    uy = np.concatenate([m.uy for m in motions])
    w = np.concatenate([m.w for m in motions])
    v = np.concatenate([m.v_odo for m in motions]) if all(has_v) else None  # type: ignore[misc]
    n = len(ux)
    if n < 10 * _BLOCKS:
        raise JouError(where, f"only {n} moving samples: too little motion to locate the body")
    speed_rms = float(np.sqrt(np.mean(ux**2 + uy**2)))
    w_rms = float(np.sqrt(np.mean(w**2)))
    if speed_rms < 0.02:
        raise JouError(where, f"the body hardly moves (rms speed {speed_rms:.3f} m/s): its yaw in base_link is undetermined")
    turns = w_rms >= MIN_TURN_RMS
    if not turns:  # x and y need turning: not identified; the yaw still is (by driving)
        w = np.zeros_like(w)
    elif slip:
        slipping = _solve_body_slipping(motions, ux, uy, w, v)
        if slipping is not None:
            return slipping
    bx, by, phi, k, rms, _ = _solve(ux, uy, w, v)
    note = ("slip not told from x (the turns are driven at too nearly one speed): x is the no-slip estimate, which takes "
            "up a slip c as -c v^2") if slip and turns else ""  # fmt: skip
    block = np.minimum((np.arange(n) * _BLOCKS) // n, _BLOCKS - 1)
    est = []
    for b in range(_BLOCKS):
        keep = block != b
        est.append(_solve(ux[keep], uy[keep], w[keep], None if v is None else v[keep]))
    E = np.array([e[:3] for e in est])
    E[:, 2] = phi + _wrap(E[:, 2] - phi)

    def jk(a: NDArray) -> float:
        return math.sqrt((_BLOCKS - 1) / _BLOCKS * float(np.sum((a - a.mean()) ** 2)))

    widen = _trade_off(ux, uy, w, phi)
    sd_x, sd_yaw = math.hypot(widen * jk(E[:, 0]), _attenuation(motions, w) * bx), widen * jk(E[:, 2])
    sd_y = math.hypot(jk(E[:, 1]), _attenuation(motions, w, v) * by) if v is not None else math.nan
    y_ok = v is not None and turns
    return BodyOffset(
        x=bx if turns else 0.0, y=by if y_ok else 0.0, yaw=float(_wrap(phi)),
        sd_x=sd_x if turns else math.nan, sd_y=sd_y if y_ok else math.nan, sd_yaw=sd_yaw,
        x_identified=turns, y_identified=y_ok, scale=k, lateral_rms=rms, n_samples=n, slip_note=note,
    )  # fmt: skip


def estimate_body_in_base(
    ref_t_ns: ArrayLike,
    ref_pose: ArrayLike,
    *,
    odo_t_ns: ArrayLike | None = None,
    odo_distance: ArrayLike | None = None,
    clock_offset_ns: int = 0,
    smooth_s: float = 0.1,
    where: str = "reference",
    slip: bool = False,
) -> BodyOffset:
    """``body_in_base`` of one log: :func:`body_motion` then :func:`solve_body_in_base`.

    Parameters are those of :func:`body_motion`; ``slip`` that of :func:`solve_body_in_base`.

    Returns
    -------
    BodyOffset
    """
    m = body_motion(
        ref_t_ns, ref_pose, odo_t_ns=odo_t_ns, odo_distance=odo_distance, clock_offset_ns=clock_offset_ns,
        smooth_s=smooth_s, where=where,
    )  # fmt: skip
    return solve_body_in_base([m], where, slip=slip)


def leave_one_out_body_in_base(motions: Mapping[str, BodyMotion], *, slip: bool = False) -> dict[str, BodyOffset]:
    """For each log, ``body_in_base`` from the other logs' rows pooled (:func:`solve_body_in_base`).

    Parameters
    ----------
    motions : mapping
        Log name (e.g. a trial) → its :class:`BodyMotion`; at least two logs of the same robot and body.
    slip : bool
        As :func:`solve_body_in_base`.

    Returns
    -------
    dict
        Log name → the estimate without that log. Where every other log hardly turns, x and y are not
        identified (as :func:`solve_body_in_base` reports them).
    """
    if len(motions) < 2:
        raise ValueError(f"leaving one out needs at least two logs, got {len(motions)}")
    return {name: solve_body_in_base([m for other, m in motions.items() if other != name], f"without {name}", slip=slip)
            for name in motions}  # fmt: skip
