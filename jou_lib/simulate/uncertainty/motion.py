"""Kinematics: the timeline and poses of one bag (the true motion, the filtered and raw odometry,
the IMU outage) and the reflectors seen from the Leica.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from ...io.setup import SIDES, triplet_indices
from ...core.detlinalg import matmul
from ...core.geometry import compose, p, pose_from_triplet, se2, se2_inv
from ...models.physical import PhysicsParams, odometry_paths
from .draw import _Legs
from .parameters import (
    ACCEL_M_S2, ImuOutage, LEICA_DELAY_S, LEICA_HEIGHT_M, PHYSICS_STEPS, STANDSTILL_S, STEERING_BIAS_RAD_S,
)  # fmt: skip


# --- kinematics ------------------------------------------------------------------------------


def _arc(kappa, sigma) -> NDArray[np.float64]:
    """Relative pose after a signed arc length σ (m) on a circle of curvature κ (1/m)."""
    th = kappa * sigma
    x = sigma * np.sinc(th / np.pi)  # sin θ / κ
    y = sigma * (th / 2) * np.sinc(th / (2 * np.pi)) ** 2  # (1 − cos θ) / κ
    return se2(x, y, th)


class _Bag:
    """The timeline and poses of one bag, evaluated at arbitrary times (s since the bag start)."""

    def __init__(
        self,
        legs: _Legs,
        T_L_R0: NDArray[np.float64],
        side: str,
        reflectors: Mapping[str, NDArray[np.float64]],
        physics: PhysicsParams | None = None,
        rng_physics: np.random.Generator | None = None,
        checkpoints: tuple[float, ...] = (),
        outage: ImuOutage | None = None,
    ):
        self.legs = legs
        self.physics = physics
        self.rng_physics = rng_physics
        self.checkpoints = tuple(checkpoints) if physics is not None else ()
        self.checkpoint_rows: list[tuple] = []
        K = len(legs.vx)
        vmax = np.abs(legs.vx)
        t_acc = vmax / ACCEL_M_S2
        short = legs.d < vmax * t_acc
        t_acc = np.where(short, np.sqrt(legs.d / ACCEL_M_S2), t_acc)
        self.vpeak = ACCEL_M_S2 * t_acc
        self.t_acc = t_acc
        self.t_cruise = np.where(short, 0.0, (legs.d - self.vpeak * t_acc) / self.vpeak)
        self.t_move = 2 * t_acc + self.t_cruise
        self.t_start = STANDSTILL_S + np.concatenate([[0.0], np.cumsum(self.t_move + STANDSTILL_S)[:-1]])
        self.t_stop = self.t_start + self.t_move
        # the Leica measures 1 s into each standstill: before the first start, after each stop
        self.t_leica = np.concatenate([[LEICA_DELAY_S], self.t_stop + LEICA_DELAY_S])
        self.t_end = self.t_stop[-1] + STANDSTILL_S
        self.sgn = np.sign(legs.vx)
        if physics is None:
            self.kappa = (legs.vtheta + STEERING_BIAS_RAD_S) / legs.vx  # ω = (vθ + bias)·|v|/vmax
        else:  # heading change (vθ/|vx| + b)·d, as jou_lib.models.physical
            self.kappa = (legs.vtheta / np.abs(legs.vx) + physics.turn_bias) * self.sgn
        A_end = _arc(self.kappa, self.sgn * legs.d)
        # true robot poses at the standstills (before leg k: index k; after the last: K)
        T_true = np.empty((K + 1, 3, 3))
        T_true[0] = T_L_R0
        for k in range(K):
            T_true[k + 1] = compose(T_true[k], A_end[k])
        self.T_true_stand = T_true
        # the facing triplet at the standstills, noise-free, in L (x, y, z)
        idx = list(triplet_indices(side))
        self.side = side
        self.reflectors_R = np.vstack([reflectors[s] for s in SIDES])  # reflectors 1–6 (setup.triplet_indices)
        if physics is not None:  # the facing triplet shifted rigidly: reflector 3 at the lever arm
            self.reflectors_R[idx, :2] += np.asarray(physics.lever(side)) - self.reflectors_R[idx[2], :2]
        self.triplet_R = self.reflectors_R[idx]
        self.triplets_true = _reflectors_in_L(T_true, self.triplet_R)
        poses = pose_from_triplet(self.triplets_true)  # (4.47)–(4.50)
        T_L_ref = compose(se2_inv(poses[:-1]), poses[1:])  # (4.51)
        self.odo_path = None
        if physics is None:
            e = legs.e
            T_O = compose(T_L_ref, se2(e[:, 0], e[:, 1], e[:, 2]))  # so that p(T_L⁻¹ T_O) = e, (4.54)
            self.c = p(compose(se2_inv(A_end), T_O))
        else:  # the odometry generated from the physics; e is what the method measures of it
            _, self.odo_path = odometry_paths(physics, legs.vx, legs.vtheta, legs.d, rng_physics, PHYSICS_STEPS)
            T_O = self.odo_path[:, -1]
            legs.e = p(compose(se2_inv(T_L_ref), T_O))
            self.c = None
        P_F = np.empty((K + 1, 3, 3))
        P_F[0] = np.eye(3)
        for k in range(K):
            P_F[k + 1] = compose(P_F[k], T_O[k])
        self.P_F = P_F
        if legs.imu_ok:
            dl = legs.delta
            T_R = compose(T_O, se2(dl[:, 0], dl[:, 1], dl[:, 2]))
            P_R = np.empty((K + 1, 3, 3))
            P_R[0] = np.eye(3)
            for k in range(K):
                P_R[k + 1] = compose(P_R[k], T_R[k])
            self.P_R = P_R
        self.outage = None  # (kind, t_change in s, fused and raw poses at t_change)
        self.imu_fraction = np.full(K, 1.0 if legs.imu_ok else 0.0)
        if outage is not None and legs.imu_ok:
            self._set_outage(outage, T_L_ref)

    def _set_outage(self, outage: ImuOutage, T_L_ref: NDArray[np.float64]) -> None:
        """The IMU outage of this bag: the change time, each leg's fraction with the IMU working,
        and each leg's error e as the method measures the filtered odometry written (4.54)."""
        K = len(self.legs.vx)
        k = int(math.floor(outage.at_leg))
        late = outage.kind == "late_start"
        if k >= K:  # no change in this bag
            self.outage = (outage.kind, math.inf, None, None)
            if not late:  # the IMU never fails: the bag is the one without an outage
                return
            frac = np.zeros(K)
        else:
            f = outage.at_leg - k
            t_c = self.time_at_distance(k, f * float(self.legs.d[k])) if f > 0 else float(self.t_start[k])
            (F_c, _, _), (R_c, _, _) = self._fused(np.array([t_c]))
            self.outage = (outage.kind, t_c, F_c[0], R_c[0])
            on = np.arange(K) > k if late else np.arange(K) < k
            frac = on.astype(float)
            frac[k] = 1.0 - f if late else f
        self.imu_fraction = frac
        (F0, _, _), _ = self.odometry(self.t_start)
        (F1, _, _), _ = self.odometry(self.t_stop)
        self.legs.e = p(se2_inv(T_L_ref) @ se2_inv(F0) @ F1)

    def imu_working(self, t: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the IMU works at times t (s since the bag start)."""
        t = np.asarray(t, dtype=float)
        if self.outage is None:
            return np.full(t.shape, bool(self.legs.imu_ok))
        kind, t_c = self.outage[:2]
        return t > t_c if kind == "late_start" else t <= t_c

    def state(self, t: NDArray[np.float64]):
        """Leg index, signed speed v (m/s), signed acceleration (m/s²), distance D (m) at times t."""
        i = np.clip(np.searchsorted(self.t_start, t, side="right") - 1, 0, len(self.t_start) - 1)
        tau = np.clip(t - self.t_start[i], 0.0, self.t_move[i])
        ta, tc, vp, tm, d = self.t_acc[i], self.t_cruise[i], self.vpeak[i], self.t_move[i], self.legs.d[i]
        r = tm - tau
        ph1, ph2 = tau < ta, tau < ta + tc
        D = np.where(ph1, 0.5 * ACCEL_M_S2 * tau**2, np.where(ph2, vp * (tau - ta / 2), d - 0.5 * ACCEL_M_S2 * r**2))
        sp = np.where(ph1, ACCEL_M_S2 * tau, np.where(ph2, vp, ACCEL_M_S2 * r))
        acc = np.where(ph1, ACCEL_M_S2, np.where(ph2, 0.0, -ACCEL_M_S2))
        moving = (t > self.t_start[i]) & (t < self.t_stop[i])
        acc = np.where(moving, acc, 0.0)
        sp = np.where(moving, sp, 0.0)
        D = np.where(t <= self.t_start[i], 0.0, np.where(t >= self.t_stop[i], d, D))
        s = self.sgn[i]
        return i, s * sp, s * acc, D

    def true_pose(self, t):
        i, v, acc, D = self.state(t)
        A = _arc(self.kappa[i], self.sgn[i] * D)
        return compose(self.T_true_stand[i], A), i, v, acc

    def odometry(self, t):
        """Filtered and raw odometry (absolute 3 × 3 poses, body vx, wz) at times t.

        During an IMU outage the filtered odometry moves by the raw odometry's increments from
        the pose it had at the change (late start: the raw pose itself before the change, then
        the fused increments from there)."""
        fused, raw = self._fused(t)
        if self.outage is None or not math.isfinite(self.outage[1]):
            if self.outage is not None and self.outage[0] == "late_start":
                return raw, raw  # the IMU never starts in this bag
            return fused, raw
        kind, t_c, F_c, R_c = self.outage
        after = np.asarray(t, dtype=float) > t_c
        (P_F, vx_F, wz_F), (P_R, vx_R, wz_R) = fused, raw
        if kind == "late_start":  # raw until t_c, then the fused increments from R_c
            P = np.where(after[:, None, None], (R_c @ se2_inv(F_c)) @ P_F, P_R)
            return (P, np.where(after, vx_F, vx_R), np.where(after, wz_F, wz_R)), raw
        P = np.where(after[:, None, None], (F_c @ se2_inv(R_c)) @ P_R, P_F)  # failure
        return (P, np.where(after, vx_R, vx_F), np.where(after, wz_R, wz_F)), raw

    def _fused(self, t):
        """Filtered (IMU fused, or the raw one when the bag's IMU is not initialised) and raw
        odometry at times t, without an outage."""
        i, v, _, D = self.state(t)
        d = self.legs.d[i]
        s = D / d
        sdot = np.abs(v) / d
        if self.odo_path is None:
            w, dw = 3 * s**2 - 2 * s**3, 6 * s - 6 * s**2
            A = _arc(self.kappa[i], self.sgn[i] * D)
            c = self.c[i]
            F = compose(A, se2(w * c[:, 0], w * c[:, 1], w * c[:, 2]))
            vx_F = v + dw * sdot * c[:, 0]
            wz_F = self.kappa[i] * v + dw * sdot * c[:, 2]
        else:
            F = self._odo_at(i, s)
            vx_F = (1.0 + self.physics.scale) * v
            wz_F = self.kappa[i] * v + self.physics.drift * np.abs(v)
        P_F = compose(self.P_F[i], F)
        if not self.legs.imu_ok:
            return (P_F, vx_F, wz_F), (P_F, vx_F, wz_F)
        dl = self.legs.delta[i]
        R = compose(F, se2(s * dl[:, 0], s**2 * dl[:, 1], s * dl[:, 2]))
        P_R = compose(self.P_R[i], R)
        return (P_F, vx_F, wz_F), (P_R, vx_F + sdot * dl[:, 0], wz_F + sdot * dl[:, 2])


    def _odo_at(self, i, s):
        """Physics mode: the odometry (reset at the leg start) at driven fractions s, interpolated
        linearly in x, y, θ between the compounded steps."""
        n = PHYSICS_STEPS
        f = np.clip(s, 0.0, 1.0) * n
        j = np.minimum(np.floor(f).astype(int), n - 1)
        u = f - j
        P0, P1 = p(self.odo_path[i, j]), p(self.odo_path[i, j + 1])
        dth = np.arctan2(np.sin(P1[:, 2] - P0[:, 2]), np.cos(P1[:, 2] - P0[:, 2]))
        P = P0 + u[:, None] * np.column_stack([P1[:, :2] - P0[:, :2], dth])
        return se2(P[:, 0], P[:, 1], P[:, 2])

    def time_at_distance(self, k: int, dist: float) -> float:
        """Time (s since the bag start) at which leg k has driven ``dist`` m (0 ≤ dist ≤ d)."""
        a, ta, tc, vp, d = ACCEL_M_S2, self.t_acc[k], self.t_cruise[k], self.vpeak[k], self.legs.d[k]
        d_acc = 0.5 * a * ta**2
        if dist <= d_acc:
            tau = math.sqrt(2 * dist / a)
        elif dist <= d_acc + vp * tc:
            tau = ta + (dist - d_acc) / vp
        else:
            tau = self.t_move[k] - math.sqrt(max(2 * (d - dist) / a, 0.0))
        return float(self.t_start[k] + tau)


def _reflectors_in_L(T_L_R: NDArray[np.float64], reflectors_R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Reflector positions (…, n, 3) in L of a robot at planar poses T_L_R (…, 3, 3) on the floor."""
    xy = matmul(reflectors_R[:, :2], np.swapaxes(T_L_R[..., :2, :2], -1, -2)) + T_L_R[..., None, :2, 2]
    z = np.broadcast_to(reflectors_R[:, 2] - LEICA_HEIGHT_M, xy.shape[:-1])
    return np.concatenate([xy, z[..., None]], axis=-1)
