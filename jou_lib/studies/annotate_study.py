"""What the annotated covariance buys a consumer: the NEES of the odometry against the reference on
held-out legs with the covariance each source would hand a localisation node (pure math on
:class:`~jou_lib.pipeline.pose_tracks.CheckpointTrack`).

The sources (one covariance per leg and checkpoint, in the robot frame, the leg start playing a SLAM
update, i.e. ``jou annotate --update-distance`` equal to the leg; ``field`` says which message field):

* ``original`` — what the bag carried. The simulator writes all-zero covariances; a node reading
  them sees robot_localization's substitute for a zero variance, 1e-6 (:func:`rl_reading`).
  ``pose``: that value; ``twist``: the twist covariance integrated over the leg (:func:`integrate`).
* ``diff_drive_controller`` — the constant diagonals of ``jou rosparam --for diff_drive_controller``
  at its nominal velocity: ``pose`` the constant pose diagonal, ``twist`` its twist diagonal integrated
  over the leg message by message (Δt² D per message, whatever the velocity).
* ``annotated`` — ``jou annotate``: ``pose`` the §7 accumulation (with the chosen scaling) from the
  leg start; ``twist`` the velocity-dependent twist covariance ``Q |v| / Δt`` integrated over the leg,
  ``Δt² Q |v| / Δt = Q Δd`` per message (Δd the odometry's step), i.e. the per-metre noise compounded
  along the odometry's own path; ``pose + mean`` the pose covariance with ``--include-mean``,
  ``Σ + ē ēᵀ``.

**Integrating a twist covariance** (what a filter fusing the twist as independent measurements
accumulates between updates): ``Σ_{k+1} = Ad(δ_k⁻¹) Σ_k Ad(δ_k⁻¹)ᵀ + Δt² C_k``, δ_k the odometry's
step, C_k the twist covariance of the message ending it.

**Residuals** in the robot (base_link) frame: the reference measures the triplet frame G = se2(ℓ) on
the robot (the setup's reflector layout), so the base's true motion from the leg start is
``A = G T_L G⁻¹`` (T_L the triplet frame's motion, 4.51) and the odometry's error is
``r = p(A⁻¹ T_O)`` — the **as annotated** residual: ``jou annotate`` does not correct the pose, so r
contains the odometry's systematic error. ``mean removed``: ``r = p(A⁻¹ T̂)`` with T̂ the corrected
pose of the §7 accumulator (what ``jou apply`` writes) — the covariance's own claim, the spread
about the model's mean. Both need the covariance of the base's pose: a physical model
(:mod:`jou_lib.models.physical`); a quadratic model's covariance refers to the triplet frame.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..models.accumulator import UncertaintyAccumulator
from ..core.geometry import p, se2, se2_inv
from ..models.physical import adjoint
from ..models.ros_covariance import UNUSED_VARIANCE, per_metre_twist_noise
from ..core.statistics import COV_KEYS, cov_to_vec, vec_to_cov
from ..pipeline.pose_tracks import CheckpointTrack
from .validation import consistency

__all__ = ["RL_EPSILON", "SOURCES", "rl_reading", "integrate", "leg_covariances", "annotation_consistency", "anees_pivot"]

#: robot_localization's substitute for a zero variance of a fused variable.
RL_EPSILON = UNUSED_VARIANCE
#: (source, field) pairs, in the order of the tables.
SOURCES = (("original", "pose"), ("original", "twist"), ("diff_drive_controller", "pose"),
           ("diff_drive_controller", "twist"), ("annotated", "pose"), ("annotated", "twist"),
           ("annotated", "pose + mean"))  # fmt: skip


def rl_reading(S: ArrayLike, eps: float = RL_EPSILON) -> NDArray[np.float64]:
    """A covariance as robot_localization uses it: a zero variance on the diagonal becomes ``eps``."""
    S = np.array(S, dtype=float)
    d = np.diagonal(S, axis1=-2, axis2=-1).copy()
    idx = np.arange(S.shape[-1])
    S[..., idx, idx] = np.where(d == 0, eps, d)
    return S


def integrate(T_odo: ArrayLike, noise: ArrayLike) -> NDArray[np.float64]:
    """Covariances along a path from a per-step noise: ``Σ_{k+1} = Ad(δ_k⁻¹) Σ_k Ad(δ_k⁻¹)ᵀ + N_k``.

    Parameters
    ----------
    T_odo : array, shape (n, 3, 3)
        The path's poses (the first is the start, Σ_0 = 0).
    noise : array, shape (n − 1, 3, 3) or (3, 3)
        N_k, added over step k (from pose k to k + 1), in the frame of pose k + 1.

    Returns
    -------
    ndarray, shape (n, 3, 3)
    """
    T = np.asarray(T_odo, dtype=float)
    N = np.broadcast_to(np.asarray(noise, dtype=float), (len(T) - 1, 3, 3))
    J = adjoint(se2_inv(se2_inv(T[:-1]) @ T[1:]))
    out = np.zeros((len(T), 3, 3))
    S = np.zeros((3, 3))
    for k in range(len(T) - 1):
        S = J[k] @ S @ J[k].T + N[k]
        out[k + 1] = S
    return out


def leg_covariances(
    track: CheckpointTrack,
    model,
    diff_drive: tuple[Sequence[float], Sequence[float]],
    period_s: float,
    scaling: str = "linear",
    original: tuple[ArrayLike, ArrayLike] = (np.zeros((3, 3)), np.zeros((3, 3))),
) -> tuple[dict, NDArray[np.float64]]:
    """The covariance of each source at the checkpoints of one track (module docstring).

    Parameters
    ----------
    track : CheckpointTrack
    model : PhysicalModel (or a quadratic model, whose covariance refers to the triplet frame)
    diff_drive : (pose diagonal, twist diagonal)
        The 6-vectors of ``jou rosparam --for diff_drive_controller`` (x, y, z, roll, pitch, yaw).
    period_s : float
        Δt between odometry messages (s).
    scaling : {'linear', 'compounded'}
        Of the annotated pose covariance.
    original : (pose, twist) planar covariances the bag's messages carried (default: zeros).

    Returns
    -------
    covs : dict
        (source, field) → (m, 3, 3) at the m checkpoints.
    T_hat : ndarray, shape (m, 3, 3)
        The accumulator's corrected poses at the checkpoints (for the mean-removed residual).
    """
    idx = np.asarray(track.index)
    T = track.T_odo
    steps = se2_inv(T[:-1]) @ T[1:]
    dd = np.hypot(steps[:, 0, 2], steps[:, 1, 2])
    acc = UncertaintyAccumulator(model, scaling=scaling)
    poses = p(T)
    pose_cov, mean, T_hat = {}, {}, {}
    want = set(int(i) for i in idx)
    for i, pose in enumerate(poses):
        acc.advance(pose, track.vx, track.vtheta, track.imu_ok)
        if i in want:
            pose_cov[i] = acc.cov.copy()
            T_hat[i] = se2(*acc.pose)
            mean[i] = p(se2_inv(T_hat[i]) @ T[i])  # the odometry seen from the corrected pose: ē
    P = np.array([pose_cov[int(i)] for i in idx])
    e = np.array([mean[int(i)] for i in idx])
    Q = per_metre_twist_noise(model, track.vx, track.vtheta)
    j = [0, 1, 5]
    D_pose = np.diag(np.asarray(diff_drive[0], dtype=float)[j])
    D_twist = np.diag(np.asarray(diff_drive[1], dtype=float)[j])
    orig_pose, orig_twist = (np.asarray(o, dtype=float) for o in original)
    dt2 = period_s**2
    covs = {
        ("original", "pose"): np.broadcast_to(rl_reading(orig_pose), (len(idx), 3, 3)).copy(),
        ("original", "twist"): integrate(T, rl_reading(orig_twist) * dt2)[idx],
        ("diff_drive_controller", "pose"): np.broadcast_to(rl_reading(D_pose), (len(idx), 3, 3)).copy(),
        ("diff_drive_controller", "twist"): integrate(T, D_twist * dt2)[idx],
        ("annotated", "pose"): P,
        ("annotated", "twist"): integrate(T, Q[None] * dd[:, None, None])[idx],
        ("annotated", "pose + mean"): P + np.einsum("ni,nj->nij", e, e),
    }
    return covs, np.array([T_hat[int(i)] for i in idx])


def annotation_consistency(
    tracks: Sequence[CheckpointTrack],
    model,
    lever: Callable[[str], tuple[float, float]],
    diff_drive: tuple[Sequence[float], Sequence[float]],
    period_s: float,
    scaling: str = "linear",
    original: tuple[ArrayLike, ArrayLike] = (np.zeros((3, 3)), np.zeros((3, 3))),
    level: float = 0.95,
    return_residuals: bool = False,
):
    """NEES of held-out legs per (source, field, residual, checkpoint) (module docstring).

    Parameters
    ----------
    tracks : sequence of CheckpointTrack
        Held-out legs (e.g. :func:`jou_lib.studies.validation.extract_tracks` on bags not used for the fit).
    model : PhysicalModel
    lever : callable
        side → (x, y) of the reference (triplet) frame in base_link, m (e.g. a setup's
        ``reference.lever``).
    diff_drive, period_s, scaling, original
        As :func:`leg_covariances`.

    Returns
    -------
    DataFrame
        One row per (source, field, residual ∈ {'as annotated', 'mean removed'}, checkpoint): the
        median distance and the statistics of :func:`jou_lib.studies.validation.consistency` (n, anees with
        its χ² bounds, coverage of the ``level`` region, per-component NEES). With
        ``return_residuals``: also the per-leg rows (r, Σ entries).
    """
    rows = []
    for tr in tracks:
        covs, T_hat = leg_covariances(tr, model, diff_drive, period_s, scaling, original)
        lx, ly = lever(tr.side)
        G = se2(lx, ly, 0.0)
        A = G @ tr.T_ref @ se2_inv(G)  # the base's true motion from the leg start
        r_raw = p(se2_inv(A) @ tr.T_odo[tr.index])
        r_corr = p(se2_inv(A) @ T_hat)
        for (src, field), S in covs.items():
            for res_name, r in (("as annotated", r_raw), ("mean removed", r_corr)):
                if field == "pose + mean" and res_name == "mean removed":
                    continue
                for c in range(len(tr.index)):
                    rows.append({"source": src, "field": field, "residual": res_name, "trajectory": tr.trajectory,
                                 "vx": tr.vx, "vtheta": tr.vtheta, "loop": tr.loop, "checkpoint": c + 1,
                                 "distance": float(tr.distance[c]), "r_x": r[c, 0], "r_y": r[c, 1], "r_theta": r[c, 2],
                                 **{f"s_{k[2:]}": v for k, v in zip(COV_KEYS, cov_to_vec(S[c]))}})  # fmt: skip
    res = pd.DataFrame(rows)
    out = []
    for (src, field, rname, c), sub in res.groupby(["source", "field", "residual", "checkpoint"], sort=False):
        r = sub[["r_x", "r_y", "r_theta"]].to_numpy()
        S = vec_to_cov(sub[[f"s_{k[2:]}" for k in COV_KEYS]].to_numpy())
        out.append({"source": src, "field": field, "residual": rname, "checkpoint": int(c),
                    "distance": float(sub["distance"].median()), **consistency(r, S, level)})  # fmt: skip
    table = pd.DataFrame(out)
    return (table, res) if return_residuals else table


def anees_pivot(table: pd.DataFrame, residual: str = "as annotated", column: str = "anees") -> pd.DataFrame:
    """A compact view: one row per (source, field), one column per checkpoint distance (rounded, m)."""
    sub = table[table["residual"] == residual].copy()
    sub["at"] = sub["distance"].round(0).map(lambda d: f"{column} @ {d:.0f} m")
    order = [s for s in SOURCES if ((sub["source"] == s[0]) & (sub["field"] == s[1])).any()]
    piv = sub.pivot_table(index=["source", "field"], columns="at", values=column, sort=False)
    return piv.reindex(pd.MultiIndex.from_tuples(order, names=["source", "field"]))
