"""The plan: trajectories, IMU-state segments, bags and error distributions, from a STATS.csv, a
MODEL.yaml or physics parameters, and the checks of a truth.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...errors import JouError
from ...models.quadratic import QuadraticModel
from ...models.physical import PhysicsParams
from ...core.statistics import GroupStats
from .parameters import (
    ACCEL_M_S2, MAX_LOOPS, MAX_LOOPS_PER_BAG, MAX_TRUTH_HEADING_ERROR_RAD, MAX_TRUTH_POSITION_ERROR_PER_M,
    MODEL_LOOPS, MODEL_TRAJECTORIES, STANDSTILL_S, _THESIS_PLAN,
)  # fmt: skip


# --- the plan: trajectories, IMU-state segments, bags and error distributions ----------------


@dataclass(frozen=True)
class _Direction:
    """The legs of one direction in one segment: commanded velocities and error distribution."""

    vx: float
    vtheta: float
    d: float  # m, leg length
    mean: NDArray[np.float64]  # (3,)
    cov: NDArray[np.float64]  # (3, 3)
    n_outliers: int


@dataclass(frozen=True)
class _Segment:
    """Consecutive loops of one trajectory with one IMU state, split into bags."""

    imu_ok: bool
    bag_loops: tuple[int, ...]
    forward: _Direction
    backward: _Direction
    encoder_in_error: bool = False  # MODEL truth, IMU fault: e = model error ∘ encoder error

    @property
    def loops(self) -> int:
        return sum(self.bag_loops)


@dataclass(frozen=True)
class _Trajectory:
    name: str
    stem: str  # file-name safe
    side: str  # LEFT or RIGHT: the triplet facing the Leica
    vtheta: float  # forward commanded vθ
    segments: tuple[_Segment, ...]


def _stem(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.+-]+", "_", name).strip("._")
    return s or "trajectory"


def _side(vtheta: float) -> str:
    """The Leica stands on the side the robot turns to (straight: left)."""
    return "LEFT" if vtheta >= 0 else "RIGHT"


def _split(n: int) -> tuple[int, ...]:
    """Split n loops into as few bags of at most :data:`MAX_LOOPS_PER_BAG` as equal as possible."""
    nb = max(1, math.ceil(n / MAX_LOOPS_PER_BAG))
    return tuple(n // nb + (1 if i < n % nb else 0) for i in range(nb))


def _thesis_key(vtheta: float) -> float | None:
    for k in _THESIS_PLAN:
        if abs(vtheta - k) < 1e-6:
            return k
    return None


def _direction_from_group(g: GroupStats, outliers: bool) -> _Direction:
    return _Direction(
        vx=g.vx, vtheta=g.vtheta, d=g.d0, mean=g.mean, cov=g.cov, n_outliers=g.n_outliers if outliers else 0
    )


def _plan_from_stats(
    groups: list[GroupStats], where: str, loops: int | None, outliers: bool, thesis: bool
) -> list[_Trajectory]:
    """Trajectories from STATS.csv groups; ``thesis`` forces the thesis's loop counts and bags."""
    names: list[str] = []
    for g in groups:
        if g.trajectory not in names:
            names.append(g.trajectory)
    stems: set[str] = set()
    out = []
    for name in names:
        rows = [g for g in groups if g.trajectory == name]
        fwd_vt = sorted({g.vtheta for g in rows if g.vx >= 0})
        if len(fwd_vt) != 1:
            raise JouError(
                where, f"trajectory {name!r}: expected one forward (vx >= 0) vtheta, found {fwd_vt or 'none'}"
            )
        vt = fwd_vt[0]
        states = sorted({g.imu_ok for g in rows}, reverse=True)  # IMU ok first
        key = _thesis_key(vt)
        plan = dict(_THESIS_PLAN[key]) if key is not None else {}
        if thesis:
            if key is None:
                raise JouError(where, f"trajectory {name!r}: vtheta {vt:g} is not one of the thesis's")
            missing = [s for s in plan if s not in states]
            if missing:
                raise JouError(
                    where, f"trajectory {name!r}: no groups with imu_ok = {str(missing[0]).lower()}"
                )
            states = [s for s, _ in _THESIS_PLAN[key]]
        elif key is not None and set(plan) == set(states):
            states = [s for s, _ in _THESIS_PLAN[key]]  # the thesis's order of IMU states
        segments = []
        for state in states:
            f = [g for g in rows if g.imu_ok == state and g.vx >= 0]
            b = [g for g in rows if g.imu_ok == state and g.vx < 0]
            if len(f) != 1 or len(b) != 1:
                raise JouError(
                    where,
                    f"trajectory {name!r}, imu_ok = {str(state).lower()}: expected one forward (vx >= 0) "
                    f"and one backward (vx < 0) group, found {len(f)} and {len(b)}",
                )
            f, b = f[0], b[0]
            if f.vx == 0 or b.vx == 0:
                raise JouError(where, f"trajectory {name!r}: vx must not be 0")
            for g in (f, b):
                place = f"{where}: trajectory {name!r} (vx {g.vx:g}, vtheta {g.vtheta:g}, imu_ok {str(g.imu_ok).lower()})"
                _check_truth_cov(g.cov, place)
                _check_truth_size(g.mean, g.cov, g.d0, place)
            n = max(f.n + f.n_outliers, b.n + b.n_outliers)
            if loops is None and not (thesis and state in plan) and n > MAX_LOOPS:
                raise JouError(where, f"trajectory {name!r}, imu_ok = {str(state).lower()}: n = {n} loops; "
                                      f"the simulator drives at most {MAX_LOOPS} (MAX_LOOPS); give --loops")  # fmt: skip
            if thesis and loops is None:
                bags = plan[state]
            elif loops is not None:
                bags = _split(loops)
            elif n < 1:
                raise JouError(where, f"trajectory {name!r}, imu_ok = {str(state).lower()}: n is 0, no loops")
            elif state in plan and sum(plan[state]) == n:
                bags = plan[state]
            else:
                bags = _split(n)
            segments.append(
                _Segment(state, tuple(bags), _direction_from_group(f, outliers), _direction_from_group(b, outliers))
            )
        stem = _stem(name)
        if stem in stems:
            raise JouError(where, f"trajectory names {name!r} and another give the same file name {stem!r}")
        stems.add(stem)
        out.append(_Trajectory(name, stem, _side(vt), vt, tuple(segments)))
    return out


def _model_direction(model: QuadraticModel, vx: float, vtheta: float, d: float) -> _Direction:
    mu, cov = model.side(vx).mean_cov(model.argument(vx, vtheta))  # per d0, eqs. (6.31)–(6.34); κ for a curvature model
    scale = d / model.d0  # (4.68)
    return _Direction(vx, vtheta, d, np.asarray(mu) * scale, np.asarray(cov) * scale, 0)


def _plan_from_model(
    model: QuadraticModel, loops: int | None, imu_faults: int | Mapping[str, int] | None, d: float, where: str = "truth"
) -> list[_Trajectory]:
    n = MODEL_LOOPS if loops is None else loops
    names = [name for name, _ in MODEL_TRAJECTORIES]
    if len(getattr(model, "sides", ("forward", "backward"))) < 2:  # the thesis's trajectories drive both ways
        raise JouError(where, f"the model has the {model.sides[0]} side only; the simulator drives the thesis's "
                              f"trajectories forward and backward, so its truth needs both")  # fmt: skip
    if isinstance(imu_faults, Mapping):
        unknown = [k for k in imu_faults if k not in names]
        if unknown:
            raise JouError("imu_faults", f"unknown trajectory {unknown[0]!r}; expected one of {', '.join(names)}")
        faults = {k: imu_faults.get(k, 0) for k in names}
    else:
        faults = {k: (imu_faults or 0) for k in names}
    out = []
    for name, vt in MODEL_TRAJECTORIES:
        k = faults[name]
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= n:
            raise JouError("imu_faults", f"{name}: expected an integer number of loops in 0 … {n}, got {k!r}")
        fwd = _model_direction(model, 0.5, vt, d)
        bwd = _model_direction(model, -0.5, -vt, d)
        for dr in (fwd, bwd):
            _check_truth_cov(dr.cov, f"{where}: trajectory {name!r} (vx {dr.vx:g}, vtheta {dr.vtheta:g})")
            _check_truth_size(dr.mean, dr.cov, dr.d, f"{where}: trajectory {name!r} (vx {dr.vx:g}, vtheta {dr.vtheta:g})")
        segments = []
        if n - k > 0:
            segments.append(_Segment(True, _split(n - k), fwd, bwd))
        if k > 0:
            segments.append(_Segment(False, _split(int(k)), fwd, bwd, encoder_in_error=True))
        out.append(_Trajectory(name, _stem(name), _side(vt), vt, tuple(segments)))
    return out


def _check_truth_size(mean: NDArray[np.float64], cov: NDArray[np.float64], d: float, where: str) -> None:
    """A truth's mean error and standard deviations per leg of ``d`` m within the bounds
    :data:`MAX_TRUTH_POSITION_ERROR_PER_M` (× d) and :data:`MAX_TRUTH_HEADING_ERROR_RAD`; the
    covariance is checked first (:func:`_check_truth_cov`: finite, variances >= 0)."""
    limit_m = MAX_TRUTH_POSITION_ERROR_PER_M * abs(d)
    sd = np.sqrt(np.diag(np.asarray(cov, dtype=float)))
    checks = (("e_x", mean[0], limit_m, "m", "MAX_TRUTH_POSITION_ERROR_PER_M"), ("e_y", mean[1], limit_m, "m", "MAX_TRUTH_POSITION_ERROR_PER_M"),
              ("e_theta", mean[2], MAX_TRUTH_HEADING_ERROR_RAD, "rad", "MAX_TRUTH_HEADING_ERROR_RAD"),
              ("c_xx", sd[0], limit_m, "m", "MAX_TRUTH_POSITION_ERROR_PER_M"), ("c_yy", sd[1], limit_m, "m", "MAX_TRUTH_POSITION_ERROR_PER_M"),
              ("c_thetatheta", sd[2], MAX_TRUTH_HEADING_ERROR_RAD, "rad", "MAX_TRUTH_HEADING_ERROR_RAD"))  # fmt: skip
    for name, value, limit, unit, bound in checks:
        if not (math.isfinite(value) and abs(value) <= limit):
            what = (f"the mean error {name} = {value:g} {unit} per leg" if name.startswith("e_")
                    else f"the standard deviation of {name} = {value**2:g} is {value:g} {unit} per leg")  # fmt: skip
            raise JouError(where, f"{what}, beyond {limit:g} {unit} ({bound}{', the leg length' if unit == 'm' else ''}): "
                                  "no odometry's error; a value typed wrong?")  # fmt: skip


def _check_truth_cov(cov: NDArray[np.float64], where: str) -> None:
    """A truth's covariance must be one: finite, symmetric, variances >= 0 and positive
    semi-definite (eigenvalues >= -1e-9 of the largest, the rounding of a STATS.csv)."""
    cov = np.asarray(cov, dtype=float)
    if not np.all(np.isfinite(cov)):
        raise JouError(where, "the covariance is not finite")
    names = ("c_xx", "c_yy", "c_thetatheta")
    for i, k in enumerate(names):
        if cov[i, i] < 0:
            raise JouError(where, f"a negative variance {k} = {cov[i, i]:g}: not a covariance")
    lam = np.linalg.eigvalsh((cov + cov.T) / 2)
    if lam[0] < -1e-9 * max(abs(lam[-1]), np.finfo(float).tiny):
        raise JouError(where, f"the covariance is not positive semi-definite (eigenvalues {', '.join(f'{x:.3g}' for x in lam)}): not a covariance")


def _plan_duration_s(plan: list[_Trajectory]) -> tuple[float, float, str]:
    """Simulated recording time (s) of a plan: legs of the acceleration-limited profile and the
    standstills, as :func:`_duration_s`, without drawing anything; also its longest leg (s) and
    what that leg is (for the error naming it)."""
    total, longest, which = 0.0, 0.0, ""
    for traj in plan:
        for seg in traj.segments:
            per_loop = 0.0
            for dr in (seg.forward, seg.backward):
                vmax, d = abs(dr.vx), abs(dr.d)
                t_acc = vmax / ACCEL_M_S2
                t_move = 2 * math.sqrt(d / ACCEL_M_S2) if d < vmax * t_acc else 2 * t_acc + (d - vmax * t_acc) / vmax
                per_loop += t_move + STANDSTILL_S
                if t_move > longest:
                    longest, which = t_move, f"a leg of {traj.name} ({d:g} m at {dr.vx:g} m/s)"
            total += STANDSTILL_S * len(seg.bag_loops) + seg.loops * per_loop
    return total, longest, which


def _plan_from_physics(loops: int | None, d: float) -> list[_Trajectory]:
    """The five trajectories of :data:`MODEL_TRAJECTORIES`, IMU ok; errors come from the physics."""
    n = MODEL_LOOPS if loops is None else loops
    zero = np.zeros(3), np.zeros((3, 3))
    out = []
    for name, vt in MODEL_TRAJECTORIES:
        fwd = _Direction(0.5, vt, d, *zero, 0)
        bwd = _Direction(-0.5, -vt, d, *zero, 0)
        out.append(_Trajectory(name, _stem(name), _side(vt), vt, (_Segment(True, _split(n), fwd, bwd),)))
    return out


def _check_physics(physics) -> None:
    if not isinstance(physics, PhysicsParams):
        raise JouError("physics", f"expected jou_lib.models.physical.PhysicsParams, got {type(physics).__name__}")
    vals = [v for f in physics.__dataclass_fields__ for v in np.ravel(getattr(physics, f))]
    if not all(math.isfinite(float(v)) for v in vals):
        raise JouError("physics", "every parameter must be finite")
    for k in ("q_long", "q_lat", "q_theta", "r_x", "r_y", "r_theta"):
        if getattr(physics, k) < 0:
            raise JouError(f"physics: {k}", "a variance must be >= 0")
    if physics.r_x or physics.r_y or physics.r_theta:
        raise JouError("physics: r_x, r_y, r_theta", "the simulator has no readout noise; set them to 0")
    if not -0.5 < physics.scale < 0.5:
        raise JouError("physics: scale", f"must lie in (-0.5, 0.5), got {physics.scale}")
