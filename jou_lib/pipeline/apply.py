"""``jou apply``: the thesis's §7 proposal run over a bag — corrected poses and covariances between
SLAM-like updates, gated on the IMU state (eqs. 7.1–7.3, :mod:`jou_lib.models.accumulator`).

The bag's ``/odometry/filtered`` poses are fed to :class:`~jou_lib.models.accumulator.UncertaintyAccumulator`
one by one with the commanded velocities of ``/cmd_vel`` (the last command received at or before
each pose). The thesis's SLAM updated every 15 cm driven: at each update the accumulated covariance
is what a SLAM would take (the row is flagged ``update``), then Σ := 0. The bag holds no SLAM pose,
so the corrected pose carries on through an update (a SLAM would replace it).

* **IMU gate** (§7): the thesis's rule (:func:`~jou_lib.models.accumulator.imu_initialised`) on the raw and
  filtered positions from the bag start (the filtered interpolated to the raw header stamps, as in
  :mod:`jou_lib.pipeline.legs`); offline, the verdict after the first 5 cm applies to the whole bag. IMU not
  initialised, or undecided (the robot never drove 5 cm): the model is not applied.
* **Velocities** (one rule for ``jou apply`` and ``jou annotate``, :func:`model_velocities`): a setup that
  groups by command takes the command in force (:func:`commands_in_force`), one that groups by measured
  velocity the odometry's own (:func:`measured_velocities`), as its groups were made. Either is mapped
  to the speed the model was fitted at (``reference_speed``: a vθ model's recorded speed, else the
  thesis's 0.5 m/s; :func:`jou_lib.models.ros_covariance.reference_speeds`) keeping the curvature,
  ``vθ' = wz · v_ref/|vx|``, so the ramps of a smooth start and stop count as the set point they belong
  to (rounded to 1e-3 rad/s); a curvature or physical model depends on the curvature only.
* **Sides**: a model with one side (a robot that never reverses) is not applied to poses on the
  other: they pass through uncorrected and Σ does not grow, like the IMU gate, and the count is
  reported (``attrs['n_missing_side']``, a note).
* **A valid covariance**: with the linear scaling of a quadratic model a non-PSD covariance
  increment (the six entries are fitted independently) is replaced by its nearest PSD matrix and
  counted; compounded and physical covariances are PSD by construction. Every Σ written is PSD.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..io.common import atomic_write, check_output, refuse_inputs
from ..io.formats.model import read_any_model
from ..models.accumulator import IMU_MIN_DIFFERENCE_M, IMU_MIN_DISTANCE_M, SCALINGS, UncertaintyAccumulator, imu_initialised
from ..errors import JouError
from ..core.geometry import MAX_POSITION_M, p, yaw_from_quaternion
from ..models.quadratic import QuadraticModel
from ..models.physical import PhysicalModel
from ..models.ros_covariance import (STOP_SPEED_M_S, fitted_range, has_side, model_argument, model_sides, model_variable,
                                     reference_speeds)  # fmt: skip
from ..io.setup import Setup, as_setup

__all__ = [
    "POSES_COLUMNS", "UPDATE_DISTANCE_M", "REFERENCE_SPEED", "STOP_SPEED", "imu_state", "commands_in_force", "set_points",
    "measured_velocities", "model_velocities", "missing_side_note", "check_poses",
    "apply_model", "write_poses",
]  # fmt: skip

#: Columns of ``POSES.csv``: SI units, covariance of the corrected pose (m², m·rad, rad²).
POSES_COLUMNS = (
    "stamp_ns", "x", "y", "theta", "c_xx", "c_xy", "c_xtheta", "c_yy", "c_ytheta", "c_thetatheta",
    "applied", "since_update", "update", "ekf_x", "ekf_y", "ekf_theta",
)  # fmt: skip
#: The thesis's SLAM updated after every 15 cm driven.
UPDATE_DISTANCE_M = 0.15
#: The speed the thesis's model was calibrated at (m/s).
REFERENCE_SPEED = 0.5
#: Below this |vx| (m/s) a command is a stop (:data:`jou_lib.models.ros_covariance.STOP_SPEED_M_S`).
STOP_SPEED = STOP_SPEED_M_S


def _planar(df: pd.DataFrame) -> np.ndarray:
    yaw = yaw_from_quaternion(*(df[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw")))
    return np.column_stack([df["x"].to_numpy(float), df["y"].to_numpy(float), yaw])


def check_poses(poses: NDArray[np.float64], stamp_ns: NDArray[np.int64], where: str) -> None:
    """Every pose of the odometry under test is a measurement: finite, and within
    :data:`~jou_lib.core.geometry.MAX_POSITION_M`; else a :class:`JouError` naming the first message.
    (One NaN pose turned every later distance into NaN: no update after it, NaN covariances.)"""
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(poses), axis=1) & np.all(np.abs(poses[:, :2]) <= MAX_POSITION_M, axis=1)
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        raise JouError(where, f"message {k + 1} (stamp {int(stamp_ns[k])} ns): pose {poses[k].tolist()}: not finite or beyond "
                              f"{MAX_POSITION_M:g} m, not a measurement ({int((~ok).sum())} such message(s)); the model cannot be "
                              "carried across it")  # fmt: skip


def imu_state(raw: pd.DataFrame, filt: pd.DataFrame) -> bool | None:
    """The §7 rule from the start of the bag: raw positions against the filtered ones interpolated to
    the raw header stamps (:func:`jou_lib.models.accumulator.imu_initialised`); None when undecided."""
    if len(raw) < 2 or len(filt) < 2:
        return None
    rs, fs = raw["stamp_ns"].to_numpy(np.int64), filt["stamp_ns"].to_numpy(np.int64)
    inside = (rs >= fs.min()) & (rs <= fs.max())
    if not inside.any():
        return None
    order = np.argsort(fs, kind="stable")
    f_xy = np.column_stack([np.interp(rs[inside], fs[order], filt[c].to_numpy(float)[order]) for c in ("x", "y")])
    r_xy = raw[["x", "y"]].to_numpy(float)[inside]
    return imu_initialised(r_xy, f_xy, IMU_MIN_DISTANCE_M, IMU_MIN_DIFFERENCE_M)


def commands_in_force(time_ns: NDArray[np.int64], cmd: pd.DataFrame) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The commanded (vx, wz) in force at each ``time_ns``: the last cmd_vel message received at or
    before it (``time_ns``, ``vx``, ``wz`` columns); none yet, or no commands at all: a stop."""
    t = np.asarray(time_ns, dtype=np.int64)
    if not len(cmd):
        return np.zeros(len(t)), np.zeros(len(t))
    k = np.searchsorted(cmd["time_ns"].to_numpy(np.int64), t, side="right") - 1
    vx = np.where(k >= 0, cmd["vx"].to_numpy(float)[np.maximum(k, 0)], 0.0)
    wz = np.where(k >= 0, cmd["wz"].to_numpy(float)[np.maximum(k, 0)], 0.0)
    return vx, wz


def set_points(
    time_ns: NDArray[np.int64],
    vx: NDArray[np.float64] | None,
    wz: NDArray[np.float64] | None,
    cmd: pd.DataFrame | None = None,
    reference_speed: float | tuple[float, float] = REFERENCE_SPEED,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The model's (vx, vθ) for each message: the command in force, mapped to the calibration speed.

    With ``cmd`` (a cmd_vel table) the command is :func:`commands_in_force`; without, the given ``vx``,
    ``wz``. A stop (|vx| ≤ :data:`STOP_SPEED`) maps to (v_ref, 0); a motion to
    ``(sign(vx) v_ref, wz·v_ref/|vx|)`` with vθ' rounded to 1e-3 rad/s (the ramps of a smooth start
    count as their set point). ``reference_speed``: v_ref (m/s), or (forward, backward) speeds.
    """
    if cmd is not None:
        vx_c, wz_c = commands_in_force(time_ns, cmd)
    else:
        vx_c, wz_c = np.asarray(vx, dtype=float), np.asarray(wz, dtype=float)
    fwd, bwd = (reference_speed, reference_speed) if np.ndim(reference_speed) == 0 else reference_speed
    moving = np.abs(vx_c) > STOP_SPEED
    v_ref = np.where(moving & (vx_c < 0), bwd, fwd)
    vx_m = np.where(moving, np.sign(vx_c) * v_ref, v_ref)
    vt_m = np.where(moving, np.round(wz_c * v_ref / np.where(moving, np.abs(vx_c), 1.0), 3), 0.0) + 0.0
    return vx_m, vt_m


def measured_velocities(stamp_ns: NDArray[np.int64], poses: NDArray[np.float64], window_s: float = 0.5) -> tuple[NDArray, NDArray]:
    """The odometry's own velocities at each sample: vx (m/s, signed along the heading) and vθ
    (rad/s), central differences over ``window_s`` (the samples ``window_s / 2`` before and after),
    for a model whose groups are measured velocity bins (``groups.by: measured``).

    Parameters
    ----------
    stamp_ns : int array (n,)
    poses : array (n, 3) planar poses [x, y, θ], or (n, 3, 3) SE(2)
    """
    t = np.asarray(stamp_ns, dtype=np.int64)
    poses = np.asarray(poses, dtype=float)
    if poses.ndim == 2 and poses.shape[1:] == (3,):
        pose = poses.copy()
    elif poses.ndim == 3 and poses.shape[1:] == (3, 3):
        pose = p(poses)
    else:
        raise ValueError(f"poses must have shape (n, 3) or (n, 3, 3), got {poses.shape}")
    if len(pose) != len(t):
        raise ValueError(f"{len(t)} stamps for {len(pose)} poses")
    if not len(t):
        return np.zeros(0), np.zeros(0)
    pose[:, 2] = np.unwrap(pose[:, 2])
    half = int(window_s * 0.5e9)
    lo = np.clip(np.searchsorted(t, t - half, side="left"), 0, len(t) - 1)
    hi = np.clip(np.searchsorted(t, t + half, side="right") - 1, 0, len(t) - 1)
    dt = np.maximum((t[hi] - t[lo]) * 1e-9, 1e-9)
    dxy = pose[hi, :2] - pose[lo, :2]
    heading = np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
    vx = np.sum(dxy * heading, axis=1) / dt
    vth = (pose[hi, 2] - pose[lo, 2]) / dt
    return vx, vth


def model_velocities(
    model,
    time_ns: NDArray[np.int64],
    stamp_ns: NDArray[np.int64],
    poses: NDArray[np.float64],
    cmd: pd.DataFrame | None,
    reference_speed: float | tuple[float, float] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The (vx, vθ) the model is evaluated at for each odometry message, and whether it moves.

    The one velocity rule of ``jou apply`` and ``jou annotate`` (module docstring): with ``cmd`` (a
    setup that groups by command) the command in force at each receive time ``time_ns``; without, the
    odometry's own velocities from its planar ``poses`` (n, 3) at its header stamps
    (:func:`measured_velocities`). Both are mapped by :func:`set_points` to ``reference_speed``
    (default: the model's, :func:`jou_lib.models.ros_covariance.reference_speeds`). ``moving``: |vx|
    of the command or measurement above :data:`STOP_SPEED`. A stop belongs to no side: it is put on
    one the model has (forward, unless the model is backward only).
    """
    ref = reference_speeds(model) if reference_speed is None else reference_speed
    if cmd is not None:
        vx_c, wz_c = commands_in_force(time_ns, cmd)
    else:
        vx_c, wz_c = measured_velocities(stamp_ns, poses)
    vx_m, vt_m = set_points(time_ns, vx_c, wz_c, None, ref)
    moving = np.abs(vx_c) > STOP_SPEED
    if "forward" not in model_sides(model):
        bwd = ref if np.ndim(ref) == 0 else ref[1]
        vx_m = np.where(moving, vx_m, -float(bwd))
    return vx_m, vt_m, moving


def missing_side_note(model, vx_m: NDArray[np.float64], what: str = "poses") -> str | None:
    """The line saying how many messages lie on a side the model does not have (None: none do)."""
    missing = ~has_side(model, vx_m)
    if not missing.any():
        return None
    side = "backward (vx < 0)" if "backward" not in model_sides(model) else "forward (vx >= 0)"
    return (f"{int(missing.sum())} of {len(vx_m)} {what} are {side}, a side the model does not have (it was fitted on "
            f"{' and '.join(model_sides(model))} only): the model is not applied there")  # fmt: skip


def apply_model(
    model: QuadraticModel | PhysicalModel | str | os.PathLike,
    bag: str | os.PathLike,
    out: str | os.PathLike | None = None,
    scaling: str = "linear",
    update_distance: float = UPDATE_DISTANCE_M,
    reference_speed: float | None = None,
    *,
    setup: Setup | str | os.PathLike | None = None,
) -> pd.DataFrame:
    """Corrected poses and covariances over a bag between SLAM-like updates (module docstring).

    Parameters
    ----------
    model : model or path
        A :class:`~jou_lib.models.quadratic.QuadraticModel`, a :class:`~jou_lib.models.physical.PhysicalModel`, or the
        path of a MODEL.yaml or physical model YAML.
    bag : path
        A bag with the setup's odometry under test (``odom_filtered``), its raw odometry (if the
        setup has one: the IMU gate) and its commands (``cmd_vel``, for a setup that groups by
        command; a setup that groups by measured velocity takes the velocities from the
        odometry itself, :func:`measured_velocities`).
    out : path, optional
        Where to write POSES.csv (columns :data:`POSES_COLUMNS`), atomically.
    scaling : {'linear', 'compounded'}
        How the covariance grows with distance (:mod:`jou_lib.models.accumulator`).
    update_distance : float
        m driven between two updates (Σ := 0); the thesis's SLAM: 0.15 m.
    reference_speed : float, optional
        m/s, the speed the velocities are mapped to keeping their curvature (default: the model's,
        :func:`jou_lib.models.ros_covariance.reference_speeds`).
    setup : Setup or path, optional
        Default: the thesis's Jackal.

    Returns
    -------
    DataFrame
        Columns :data:`POSES_COLUMNS`, one row per filtered odometry message. ``attrs``: imu_ok,
        n_updates, n_projected (non-PSD increments replaced), n_missing_side (poses on a side the
        model does not have: not applied), scaling, model kind, velocity_source, notes (lines of
        text: poses on a missing side, a quadratic model applied outside the range it was fitted on).

    Raises
    ------
    JouError
        A missing file or topic, a ``/cmd_vel`` without messages, an unreadable model, a bad
        argument, an ``out`` that is one of the inputs.
    """
    from .recording import read_named  # the bag package (and rosbags) only when a bag is read

    if scaling not in SCALINGS:
        raise JouError("scaling", f"must be one of {', '.join(SCALINGS)}, got {scaling!r}")
    if not 0 < update_distance < np.inf:
        raise JouError("update distance", f"must be a finite number > 0 m, got {update_distance}")
    if reference_speed is not None and not 0 < reference_speed < np.inf:
        raise JouError("reference speed", f"must be a finite number > 0 m/s, got {reference_speed}")
    if out is not None:  # before any work: a bad output path, or one that is an input
        check_output(out)
        refuse_inputs([out], [bag, model if isinstance(model, (str, os.PathLike)) else None])
    if isinstance(model, (str, os.PathLike)):
        model = read_any_model(model)
    bag = Path(bag)
    if not bag.exists():
        raise JouError(str(bag), "no such file")
    setup = as_setup(setup)
    t = setup.topics
    command = setup.groups.by == "command"
    need = tuple(x for x in (t.odom_filtered, t.odom_raw, t.cmd_vel if command else None) if x is not None)
    tables = read_named(bag, list(need))  # the setup's names, recorded with or without the leading slash
    filt = tables[t.odom_filtered]
    if len(filt) == 0:
        raise JouError(f"{bag.name}: {t.odom_filtered}", "no messages")
    if command and len(tables[t.cmd_vel]) == 0:  # without commands every pose would get the forward, straight model
        raise JouError(f"{bag.name}: {t.cmd_vel}", "no messages: the commanded velocities choose the model's side and vtheta")
    poses = _planar(filt)
    check_poses(poses, filt["stamp_ns"].to_numpy(np.int64), f"{bag.name}: {t.odom_filtered}")
    imu_ok = imu_state(tables[t.odom_raw], filt) if t.odom_raw else True
    t_f = filt["time_ns"].to_numpy(np.int64)
    vx_m, vt_m, moving = model_velocities(model, t_f, filt["stamp_ns"].to_numpy(np.int64), poses,
                                          tables[t.cmd_vel] if command else None, reference_speed)  # fmt: skip
    on_side = has_side(model, vx_m)

    acc = UncertaintyAccumulator(model, poses[0], scaling=scaling, project_psd=True)
    out_rows = np.empty((len(poses), len(POSES_COLUMNS)))
    since, n_updates = 0.0, 0
    apply = bool(imu_ok)
    for i, pose in enumerate(poses):
        st = acc.step(pose, vx_m[i], vt_m[i], apply and bool(on_side[i]))
        since += st.distance
        upd = since >= update_distance
        c = st.cov
        out_rows[i] = (t_f[i], *st.pose, c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2],
                       st.applied, since, upd, *pose)  # fmt: skip
        if upd:
            n_updates += 1
            acc.reset(st.pose)
            acc.step(pose, vx_m[i], vt_m[i], apply and bool(on_side[i]))  # re-anchor at this EKF pose
            since = 0.0
    notes = []
    if apply:
        side_note = missing_side_note(model, vx_m)
        notes = ([side_note] if side_note else []) + _range_notes(model, vx_m, vt_m, moving & on_side,
                                                                  "commanded" if command else "measured", setup.bins)  # fmt: skip
    df = pd.DataFrame(out_rows, columns=list(POSES_COLUMNS))
    df["stamp_ns"] = filt["stamp_ns"].to_numpy(np.int64)
    df = df.astype({"applied": bool, "update": bool})
    df.attrs.update(imu_ok=imu_ok, n_updates=n_updates, n_projected=acc.n_projected, scaling=scaling,
                    kind="physical" if isinstance(model, PhysicalModel) else "quadratic", bag=bag.name, notes=notes,
                    n_missing_side=int((~on_side).sum()) if apply else 0, velocity_source="cmd_vel" if command else "odometry")  # fmt: skip
    if out is not None:
        write_poses(df, out)
    return df


def _range_notes(model, vx_m: np.ndarray, vt_m: np.ndarray, moving: np.ndarray, how: str = "commanded",
                 bins: tuple | None = None) -> list[str]:  # fmt: skip
    """Where a quadratic model is applied outside the values of its variable (vθ, or κ) it was fitted
    on (its extrapolation); ``moving`` selects the poses to check (on a side the model has); ``how``:
    whether the velocities are ``'commanded'`` or ``'measured'``; ``bins``: a measured setup's bins
    (the range over their edges, :func:`jou_lib.models.ros_covariance.fitted_range`)."""
    if not isinstance(model, QuadraticModel):
        return []
    notes = []
    curv = model_variable(model) == "curvature"
    name, unit = ("curvature", "1/m") if curv else ("vtheta", "rad/s")
    for side, sel in (("forward", moving & (vx_m >= 0)), ("backward", moving & (vx_m < 0))):
        if not sel.any():
            continue
        rng = fitted_range(model, 1.0 if side == "forward" else -1.0, bins)
        used = model_argument(model, vx_m[sel], vt_m[sel])
        if rng is None:
            what = "commands" if how == "commanded" else "measured velocities"
            notes.append(f"the model's {side} side records no fitted {name}: cannot tell whether the {what} "
                         f"({name} {used.min():g} … {used.max():g} {unit}) lie inside its range")  # fmt: skip
            continue
        lo, hi = rng
        out = (used < lo - 1e-9) | (used > hi + 1e-9)
        if out.any():
            notes.append(
                f"{int(out.sum())} of {int(sel.sum())} {side} poses are {how} at {name} {used[out].min():g} … "
                f"{used[out].max():g} {unit}, outside the fitted range [{lo:g}, {hi:g}]: the model is extrapolated there"
            )
    return notes


def write_poses(df: pd.DataFrame, path: str | os.PathLike) -> None:
    """Write POSES.csv atomically (floats in full precision, booleans true/false)."""
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(POSES_COLUMNS) + "\n")
        for rec in df[list(POSES_COLUMNS)].itertuples(index=False):
            fh.write(",".join(
                ("true" if v else "false") if isinstance(v, (bool, np.bool_)) else
                str(int(v)) if isinstance(v, (int, np.integer)) else repr(float(v)) for v in rec
            ) + "\n")  # fmt: skip
