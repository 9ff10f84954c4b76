"""Figures of the per-group error statistics of experiment 3 (notebook 03, thesis §6.4.3).

The inputs are the library's own records: the legs (``LEGS.csv`` columns, :mod:`jou_lib.pipeline.legs`),
their odometry time series (:class:`jou_lib.pipeline.legs.LegTrack`, from ``extract_legs(...,
return_tracks=True)``), the group statistics (:class:`jou_lib.core.statistics.GroupStats`) and the
removal record of :func:`jou_lib.pipeline.groups.group_statistics`. Errors are drawn in mm and mrad.
Single-panel functions take ``ax=None`` and return the Axes; the grids return the Figure.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..pipeline.legs import LegTrack
from ..pipeline.groups import GROUP_KEYS, outlier_mask
from ..studies.normality import ellipse_mass, ellipse_radius, squared_radius_quantiles
from ..core.statistics import GroupStats
from .core import SIDE_COLOURS, axes_or_new, legend_entries

__all__ = [
    "ERROR_LABELS",
    "IMU_COLOURS",
    "plot_errors_vs_loop",
    "plot_errors_vs_loop_grid",
    "plot_leg_paths",
    "plot_leg_paths_grid",
    "plot_theta_time",
    "plot_imu_signature",
    "plot_final_poses",
    "plot_final_poses_grid",
    "plot_error_pair",
    "plot_error_pairs_grid",
    "plot_mahalanobis_qq",
    "plot_normality_p_values",
    "plot_sampling_z",
]

#: Axis labels of the error components (shown in mm and mrad: factor 1e3).
ERROR_LABELS = {"e_x": r"$e_x$ (mm)", "e_y": r"$e_y$ (mm)", "e_theta": r"$e_\theta$ (mrad)"}
_E = ("e_x", "e_y", "e_theta")
#: Colours of the IMU states (shading and markers).
IMU_COLOURS = {True: "#2ca02c", False: "#ff7f0e"}
_RAW_COLOUR = "0.55"
_REF_COLOUR = "black"
_OUTLIER_COLOUR = "#9467bd"


def _trajectories(legs: pd.DataFrame, trajectories: Sequence[str] | None) -> list[str]:
    return list(trajectories) if trajectories is not None else list(dict.fromkeys(legs["trajectory"]))


def _vtheta_title(legs: pd.DataFrame, trajectory: str) -> str:
    """Panel title: the forward legs' commanded vθ (the backward legs drive −vθ), and the name
    of the trajectory unless it only repeats vθ."""
    fwd = legs[(legs["trajectory"] == trajectory) & (legs["direction"] == "forward")]
    vt = float(fwd["vtheta"].iloc[0]) if len(fwd) else float("nan")
    text = rf"$v_\theta$ = {vt:+g} rad/s" if vt != 0 else r"$v_\theta$ = 0"
    return text if trajectory.startswith("vtheta") else f"{trajectory}, {text}"


def _imu_runs(loops: np.ndarray, ok: np.ndarray) -> list[tuple[float, float, bool]]:
    """Contiguous runs of one IMU state over the loop numbers: (first − ½, last + ½, state)."""
    order = np.argsort(loops, kind="stable")
    loops, ok = loops[order], ok[order]
    runs = []
    start = 0
    for i in range(1, len(loops) + 1):
        if i == len(loops) or ok[i] != ok[start]:
            runs.append((loops[start] - 0.5, loops[i - 1] + 0.5, bool(ok[start])))
            start = i
    return runs


def plot_errors_vs_loop(
    legs: pd.DataFrame,
    trajectory: str,
    component: str = "e_y",
    *,
    removals: pd.DataFrame | None = None,
    raw: bool = False,
    legend: bool = True,
    ax=None,
):
    """One error component of the legs of a trajectory against the loop number (Figs 6.17–6.18).

    Forward and backward legs in their colours; the loops with an uninitialised IMU shaded;
    legs removed by the outlier rule circled. ``raw`` adds the raw encoder odometry's error
    (``raw_e_*``) as small grey markers.
    """
    ax = axes_or_new(ax, figsize=(4.5, 2.6))
    sel = legs[legs["trajectory"] == trajectory]
    out = outlier_mask(sel, removals)
    per_loop = sel.groupby("loop")["imu_ok"].all()
    runs = _imu_runs(per_loop.index.to_numpy(), per_loop.to_numpy())
    for lo, hi, ok in runs:
        if not ok:
            ax.axvspan(lo, hi, color=IMU_COLOURS[False], alpha=0.15, lw=0, zorder=0)
    for direction, colour in SIDE_COLOURS.items():
        m = (sel["direction"] == direction).to_numpy()
        if raw:
            ax.plot(sel["loop"][m], sel[f"raw_{component}"][m] * 1e3, "x", color=_RAW_COLOUR, ms=3, mew=0.8,
                    label=f"{direction}, raw odometry" if direction == "forward" else None)  # fmt: skip
        loop = sel["loop"].to_numpy()
        for r, (lo, hi, _) in enumerate(runs):  # one line per IMU-state interval: none joins two
            k = m & (loop > lo) & (loop < hi)
            ax.plot(loop[k], sel[component][k] * 1e3, ".-", color=colour, lw=0.6, ms=4, label=None if r else direction)
        if (m & out).any():
            ax.plot(sel["loop"][m & out], sel[component][m & out] * 1e3, "o", mfc="none", mec=_OUTLIER_COLOUR,
                    ms=9, mew=1.3, label="removed outlier")  # fmt: skip
    ax.set_xlabel("loop number")
    ax.set_ylabel(ERROR_LABELS[component])
    if legend:
        ax.legend(frameon=False, fontsize=7)
    return ax


def plot_errors_vs_loop_grid(
    legs: pd.DataFrame,
    removals: pd.DataFrame | None = None,
    trajectories: Sequence[str] | None = None,
    title: str | None = None,
):
    """The three error components (rows) against the loop number for each trajectory (columns)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    trajs = _trajectories(legs, trajectories)
    fig, axes = plt.subplots(3, len(trajs), figsize=(2.05 * len(trajs) + 0.6, 5.6), squeeze=False)
    for j, traj in enumerate(trajs):
        for i, comp in enumerate(_E):
            ax = axes[i, j]
            plot_errors_vs_loop(legs, traj, comp, removals=removals, legend=False, ax=ax)
            if i < 2:
                ax.set_xlabel("")
            if j > 0:
                ax.set_ylabel("")
        axes[0, j].set_title(_vtheta_title(legs, traj), fontsize=7.5)
    handles = [
        plt.Line2D([], [], color=SIDE_COLOURS["forward"], marker=".", lw=0.6, label="forward legs"),
        plt.Line2D([], [], color=SIDE_COLOURS["backward"], marker=".", lw=0.6, label="backward legs"),
        plt.Line2D([], [], ls="none", marker="o", mfc="none", mec=_OUTLIER_COLOUR, ms=8, label="removed outlier"),
        Patch(color=IMU_COLOURS[False], alpha=0.25, label="IMU not initialised"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def _legs_of(legs: pd.DataFrame, tracks: Sequence[LegTrack], mask) -> list[tuple[pd.Series, LegTrack]]:
    if len(tracks) != len(legs):
        raise ValueError(
            f"{len(tracks)} tracks for {len(legs)} legs: pass the tracks of extract_legs(..., return_tracks=True)"
        )
    idx = np.flatnonzero(np.asarray(mask))
    return [(legs.iloc[i], tracks[i]) for i in idx]


def plot_leg_paths(
    legs: pd.DataFrame, tracks: Sequence[LegTrack], trajectory: str, *, reference: bool = True, ax=None
):
    """XY paths of the raw and the filtered odometry of every leg of a trajectory, each reset at
    its leg start (the thesis's "adjusted trajectories", Fig. 6.19), and the reference end
    positions of the triplet frame (4.51)."""
    ax = axes_or_new(ax, figsize=(3.4, 2.6))
    pairs = _legs_of(legs, tracks, legs["trajectory"] == trajectory)
    for row, tr in pairs:
        ax.plot(tr.raw[:, 0], tr.raw[:, 1], color=_RAW_COLOUR, lw=0.5, alpha=0.5, zorder=1)
    for row, tr in pairs:
        ax.plot(tr.filt[:, 0], tr.filt[:, 1], color=SIDE_COLOURS[row["direction"]], lw=0.5, alpha=0.5, zorder=2)
    if reference:
        sel = legs[legs["trajectory"] == trajectory]
        ax.plot(sel["ref_x"], sel["ref_y"], ".", color=_REF_COLOUR, ms=2.5, zorder=3)
    ax.plot([0], [0], "k+", ms=8, mew=1.2, zorder=4)
    ax.set_xlabel("x in the leg's start frame (m)")
    ax.set_ylabel("y (m)")
    return ax


def plot_leg_paths_grid(
    legs: pd.DataFrame, tracks: Sequence[LegTrack], trajectories: Sequence[str] | None = None, title: str | None = None
):
    """:func:`plot_leg_paths` for each trajectory, one panel each, in one row."""
    import matplotlib.pyplot as plt

    trajs = _trajectories(legs, trajectories)
    fig, axes = plt.subplots(1, len(trajs), figsize=(2.05 * len(trajs) + 0.6, 2.9), squeeze=False)
    for j, traj in enumerate(trajs):
        ax = axes[0, j]
        plot_leg_paths(legs, tracks, traj, ax=ax)
        ax.set_title(_vtheta_title(legs, traj), fontsize=7.5)
        if j > 0:
            ax.set_ylabel("")
    handles = [
        plt.Line2D([], [], color=SIDE_COLOURS["forward"], label="filtered odometry, forward legs"),
        plt.Line2D([], [], color=SIDE_COLOURS["backward"], label="filtered odometry, backward legs"),
        plt.Line2D([], [], color=_RAW_COLOUR, label="raw encoder odometry"),
        plt.Line2D([], [], ls="none", marker=".", color=_REF_COLOUR, label="reference end positions (Leica)"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def plot_theta_time(
    legs: pd.DataFrame,
    tracks: Sequence[LegTrack],
    bag: str,
    *,
    n_loops: int | None = None,
    difference: bool = False,
    ax=None,
):
    """θ(t) of the raw and the filtered odometry over the legs of one bag, reset at each leg
    start (Figs 6.25, 6.33), in mrad against the time since the bag's first leg start (s).

    ``difference`` draws θ_filtered − θ_raw instead (at the raw odometry's samples): identically
    zero when the IMU is not initialised (robot_pose_ekf passes the encoders through), varying
    when it is. ``n_loops`` keeps the first loops of the bag.
    """
    ax = axes_or_new(ax, figsize=(4.5, 2.4))
    mask = (legs["bag"] == bag).to_numpy().copy()
    if n_loops is not None:
        first = legs.loc[mask, "loop"].min()
        mask &= (legs["loop"] < first + n_loops).to_numpy()
    pairs = _legs_of(legs, tracks, mask)
    if not pairs:
        raise ValueError(f"no legs of bag {bag!r}")
    t0 = min(tr.t_start_ns for _, tr in pairs)
    for k, (row, tr) in enumerate(pairs):
        tr_s = (tr.raw_time_ns - t0) * 1e-9
        tf_s = (tr.filt_time_ns - t0) * 1e-9
        if difference:
            d = np.interp(tr.raw_time_ns, tr.filt_time_ns, tr.filt[:, 2]) - tr.raw[:, 2]
            ax.plot(tr_s, d * 1e3, color=IMU_COLOURS[bool(row["imu_ok"])], lw=1.0,
                    label=None if k else r"$\theta_{filtered} - \theta_{raw}$")  # fmt: skip
        else:
            ax.plot(tr_s, tr.raw[:, 2] * 1e3, color=_RAW_COLOUR, lw=1.8, label=None if k else "raw encoder odometry")
            ax.plot(tf_s, tr.filt[:, 2] * 1e3, color=SIDE_COLOURS[row["direction"]], lw=0.9, ls="--",
                    label=None if k > 1 else f"filtered odometry, {row['direction']}")  # fmt: skip
    identical = [np.array_equal(t.filt[:, 2], t.raw[:, 2]) and np.array_equal(t.filt_time_ns, t.raw_time_ns)
                 for _, t in pairs]  # fmt: skip
    if difference and all(identical):
        ax.text(0.5, 0.62, "identical bit for bit: the EKF passes the encoders through", transform=ax.transAxes,
                ha="center", fontsize=7, color="0.25")  # fmt: skip
    ax.set_xlabel("time since the first leg start (s)")
    ylabel = r"$\theta_{filtered} - \theta_{raw}$" if difference else r"$\theta$ since the leg start"
    ax.set_ylabel(ylabel + " (mrad)")
    return ax


def plot_imu_signature(
    legs: pd.DataFrame, tracks: Sequence[LegTrack], bags: Sequence[str], n_loops: int = 3, title: str | None = None
):
    """The IMU-state signature: θ(t) of both odometries (top) and their difference (bottom) for
    the first ``n_loops`` loops of each bag (columns), e.g. one bag per IMU state."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(bags), figsize=(3.6 * len(bags), 4.4), sharex="col", squeeze=False)
    for j, bag in enumerate(bags):
        plot_theta_time(legs, tracks, bag, n_loops=n_loops, ax=axes[0, j])
        plot_theta_time(legs, tracks, bag, n_loops=n_loops, difference=True, ax=axes[1, j])
        ok = legs.loc[legs["bag"] == bag, "imu_ok"]
        state = "IMU initialised" if ok.all() else ("IMU not initialised" if not ok.any() else "mixed IMU state")
        axes[0, j].set_title(f"{bag}: {state}", fontsize=8)
        axes[0, j].set_xlabel("")
        axes[0, j].legend(frameon=False, fontsize=6.5, loc="best")
    if title:
        fig.suptitle(title)
    return fig


def plot_final_poses(
    legs: pd.DataFrame,
    trajectory: str,
    direction: str,
    *,
    raw: bool = True,
    removals: pd.DataFrame | None = None,
    ax=None,
):
    """End positions of the legs of one trajectory and direction, in the leg's start frame (m):
    the reference (the Leica triplet frame, 4.51), the filtered odometry with its error vector
    from the reference, and optionally the raw odometry (Figs 6.21–6.23, 6.26–6.28)."""
    ax = axes_or_new(ax, figsize=(3.0, 2.6))
    m = ((legs["trajectory"] == trajectory) & (legs["direction"] == direction)).to_numpy()
    sel = legs[m]
    out = outlier_mask(sel, removals)
    colour = SIDE_COLOURS[direction]
    seg_x = np.column_stack([sel["ref_x"], sel["filt_x"], np.full(len(sel), np.nan)]).ravel()
    seg_y = np.column_stack([sel["ref_y"], sel["filt_y"], np.full(len(sel), np.nan)]).ravel()
    ax.plot(seg_x, seg_y, color=colour, lw=0.5, alpha=0.6, zorder=1)
    if raw:
        ax.plot(sel["raw_x"], sel["raw_y"], "x", color=_RAW_COLOUR, ms=3, mew=0.7, zorder=1, label="raw odometry")
    for ok, marker in ((True, "o"), (False, "s")):
        k = (sel["imu_ok"] == ok).to_numpy()
        if k.any():
            ax.plot(sel["filt_x"][k], sel["filt_y"][k], marker, color=colour, ms=2.8, mew=0, zorder=2,
                    label=f"filtered, IMU {'ok' if ok else 'not initialised'}")  # fmt: skip
    if out.any():
        ax.plot(sel["filt_x"][out], sel["filt_y"][out], "o", mfc="none", mec=_OUTLIER_COLOUR, ms=8, mew=1.2,
                zorder=3, label="removed outlier")  # fmt: skip
    ax.plot(sel["ref_x"], sel["ref_y"], ".", color=_REF_COLOUR, ms=3, zorder=3, label="reference (Leica)")
    from matplotlib.ticker import MaxNLocator

    ax.set_aspect("equal", adjustable="datalim")
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.yaxis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax


def plot_final_poses_grid(
    legs: pd.DataFrame,
    removals: pd.DataFrame | None = None,
    trajectories: Sequence[str] | None = None,
    title: str | None = None,
):
    """:func:`plot_final_poses` per trajectory (columns) and direction (rows)."""
    import matplotlib.pyplot as plt

    trajs = _trajectories(legs, trajectories)
    fig, axes = plt.subplots(2, len(trajs), figsize=(2.05 * len(trajs) + 0.6, 4.9), squeeze=False)
    for j, traj in enumerate(trajs):
        for i, direction in enumerate(("forward", "backward")):
            plot_final_poses(legs, traj, direction, removals=removals, ax=axes[i, j])
            if j > 0:
                axes[i, j].set_ylabel("")
            axes[i, j].tick_params(labelsize=6.5)
        axes[0, j].set_title(_vtheta_title(legs, traj), fontsize=7.5)
        axes[0, j].set_xlabel("")
    handles = [
        plt.Line2D([], [], ls="none", marker=".", color=_REF_COLOUR, label="reference end position (Leica)"),
        plt.Line2D([], [], ls="none", marker="o", color="0.3", ms=3, label="filtered odometry, IMU ok"),
        plt.Line2D([], [], ls="none", marker="s", color="0.3", ms=3, label="filtered, IMU not initialised"),
        plt.Line2D([], [], color="0.3", lw=0.6, label="error vector"),
        plt.Line2D([], [], ls="none", marker="x", color=_RAW_COLOUR, ms=3, label="raw odometry"),
        plt.Line2D([], [], ls="none", marker="o", mfc="none", mec=_OUTLIER_COLOUR, ms=7, label="removed outlier"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def _ellipse_xy(mean: np.ndarray, cov: np.ndarray, radius: float, n: int = 181) -> np.ndarray:
    """Points of the ellipse ``(x − µ)ᵀ C⁻¹ (x − µ) = radius²`` (2-D)."""
    w, V = np.linalg.eigh(cov)
    t = np.linspace(0, 2 * np.pi, n)
    circle = np.vstack([np.cos(t), np.sin(t)])
    return (mean[:, None] + V @ (np.sqrt(np.clip(w, 0, None))[:, None] * radius * circle)).T


def plot_error_pair(
    errors: np.ndarray,
    mean: np.ndarray,
    cov: np.ndarray,
    i: int,
    j: int,
    *,
    sigmas: Sequence[float] = (1, 2, 3),
    convention: str = "mass",
    outliers: np.ndarray | None = None,
    colour: str = "#1f77b4",
    ax=None,
):
    """Scatter of error components i and j (0 e_x, 1 e_y, 2 e_θ) with the group's kσ ellipses.

    The ellipses are those of the 2-D marginal N(µ_ij, Σ_ij) of the group's estimated µ̂, Σ̂,
    of Mahalanobis radius :func:`jou_lib.studies.normality.ellipse_radius` (``convention`` 'mass': the
    kσ ellipse holds the 1-D ±kσ probability, 68.3 / 95.4 / 99.7 %; 'radius': radius k,
    39.3 / 86.5 / 98.9 %). ``outliers`` (n, 3) are drawn as crosses (they are not in µ̂, Σ̂).
    Units: the inputs in m and rad, drawn in mm and mrad.
    """
    ax = axes_or_new(ax, figsize=(2.6, 2.4))
    k = 1e3
    E = np.asarray(errors, dtype=float)
    mu = np.asarray(mean, dtype=float)[[i, j]]
    C = np.asarray(cov, dtype=float)[np.ix_([i, j], [i, j])]
    ax.plot(E[:, i] * k, E[:, j] * k, "o", color=colour, ms=2.6, mew=0, alpha=0.85)
    radii = np.atleast_1d(ellipse_radius(np.asarray(sigmas, float), 2, convention))
    for s, r, ls in zip(sigmas, radii, ("-", "--", ":", "-."), strict=False):
        xy = _ellipse_xy(mu, C, float(r)) * k
        ax.plot(xy[:, 0], xy[:, 1], color="0.2", lw=0.8, ls=ls,
                label=f"{s:g}σ ({100 * float(ellipse_mass(r, 2)):.1f} %)")  # fmt: skip
    if outliers is not None and len(outliers):
        O = np.asarray(outliers, dtype=float)
        ax.plot(O[:, i] * k, O[:, j] * k, "x", color=_OUTLIER_COLOUR, ms=6, mew=1.4, label="removed outlier")
    ax.plot(*(mu * k), "+", color="0.2", ms=7)
    ax.set_xlabel(ERROR_LABELS[_E[i]])
    ax.set_ylabel(ERROR_LABELS[_E[j]])
    return ax


def _group_key(g: GroupStats) -> tuple:
    return (g.trajectory, g.vx, g.vtheta, g.imu_ok)


def _group_label(g: GroupStats) -> str:
    imu = "ok" if g.imu_ok else "not init."
    return rf"{g.trajectory}, $v_x$ {g.vx:+g}, $v_\theta$ {g.vtheta:+g}, IMU {imu}, n = {g.n}"


def plot_error_pairs_grid(
    legs: pd.DataFrame,
    groups: Sequence[GroupStats],
    removals: pd.DataFrame | None = None,
    *,
    sigmas: Sequence[float] = (1, 2, 3),
    convention: str = "mass",
    title: str | None = None,
):
    """Pairwise error scatter (columns x–y, x–θ, y–θ) with kσ ellipses for each group (rows)
    (Figs 6.29–6.31): the legs kept in the statistics, the removed outliers as crosses."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(groups), 3, figsize=(7.0, 1.8 * len(groups) + 0.5), squeeze=False)
    out_all = outlier_mask(legs, removals)
    for r, g in enumerate(groups):
        m = np.ones(len(legs), dtype=bool)
        for key, val in zip(GROUP_KEYS, _group_key(g), strict=True):
            m &= (legs[key] == val).to_numpy()
        E = legs.loc[m & ~out_all, list(_E)].to_numpy(float)
        O = legs.loc[m & out_all, list(_E)].to_numpy(float)
        colour = SIDE_COLOURS["forward" if g.vx >= 0 else "backward"]
        for c, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
            plot_error_pair(E, g.mean, g.cov, i, j, sigmas=sigmas, convention=convention, outliers=O,
                            colour=colour, ax=axes[r, c])  # fmt: skip
        axes[r, 1].set_title(_group_label(g), fontsize=7.5)
    h, lab = legend_entries(axes.flat)  # one entry per label across the panels
    fig.legend(h, lab, loc="outside lower center", ncol=len(lab), frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def plot_mahalanobis_qq(
    table: Sequence[tuple[str, np.ndarray, bool]], dim: int = 3, ax=None
):
    """Q–Q plot of the in-sample squared Mahalanobis distances of each group against their
    exact law under normality (Gnanadesikan & Kettenring 1972): with the group's own mean and
    unbiased covariance, ``d² ~ (n − 1)²/n · Beta(p/2, (n − p − 1)/2)``.

    ``table``: (label, d² of the group's legs, imu_ok) per group. Points on the diagonal: normal.
    """
    ax = axes_or_new(ax, figsize=(3.4, 3.0))
    hi = 0.0
    for label, d2, ok in table:
        d2 = np.sort(np.asarray(d2, dtype=float))
        q = squared_radius_quantiles(len(d2), dim)
        ax.plot(q, d2, ".", ms=3, color=IMU_COLOURS[bool(ok)], alpha=0.7, label=label)
        hi = max(hi, q.max(), d2.max())
    ax.plot([0, hi], [0, hi], color="0.3", lw=0.8)
    import matplotlib.pyplot as plt

    ax.legend(handles=[plt.Line2D([], [], ls="none", marker=".", color=IMU_COLOURS[k],
                                  label=f"groups with the IMU {'initialised' if k else 'not initialised'}")
                       for k in (True, False)], frameon=False, fontsize=7, loc="upper left")  # fmt: skip
    ax.set_xlabel(r"expected $d^2$ under normality (quantile)")
    ax.set_ylabel(r"observed $d^2$ (sorted)")
    return ax


def plot_normality_p_values(table: pd.DataFrame, alpha: float = 0.01, ax=None):
    """Mardia's skewness and kurtosis p-values per group (rows of ``table``: columns ``label``,
    ``skewness_p``, ``kurtosis_p``), on a log axis with the level ``alpha`` marked."""
    ax = axes_or_new(ax, figsize=(3.6, 3.0))
    y = np.arange(len(table))[::-1]
    ax.plot(table["skewness_p"], y + 0.12, "o", ms=4, color="#1f77b4", label="skewness")
    ax.plot(table["kurtosis_p"], y - 0.12, "s", ms=4, color="#d62728", label="kurtosis")
    ax.axvline(alpha, color="0.3", lw=0.8, ls="--", label=f"α = {alpha:g}")
    ax.set_xscale("log")
    ax.set_xlim(min(alpha / 10, float(np.nanmin(table[["skewness_p", "kurtosis_p"]].to_numpy())) / 2), 1.5)
    ax.set_yticks(y, table["label"], fontsize=6.5)
    ax.set_xlabel("Mardia p-value")
    ax.grid(axis="y", alpha=0)
    ax.legend(frameon=False, fontsize=7, loc="lower left")
    return ax


def plot_sampling_z(
    table: pd.DataFrame,
    columns: Sequence[str],
    labels: Sequence[str] | None = None,
    vmax: float = 3.0,
    colorbar_label: str = "(estimate − truth) / standard error",
    ax=None,
):
    """Differences estimate − truth in standard errors as an annotated map: one row per group
    (``table['label']``), one column per component (``columns``); |z| > 2 in bold. For an
    unbiased pipeline the values are roughly standard normal (≈ 5 % beyond ±2)."""
    ax = axes_or_new(ax, figsize=(4.6, 4.0))
    Z = table[list(columns)].to_numpy(float)
    im = ax.imshow(Z, cmap="RdBu_r", vmin=-vmax, vmax=vmax, aspect="auto")
    for (r, c), z in np.ndenumerate(Z):
        if np.isfinite(z):
            weight = "bold" if abs(z) > 2 else "normal"
            colour = "white" if abs(z) > 0.75 * vmax else "black"
            ax.text(c, r, f"{z:+.1f}", ha="center", va="center", fontsize=6.5, fontweight=weight, color=colour)
    ax.set_xticks(range(len(columns)), list(labels) if labels is not None else list(columns), fontsize=7)
    ax.set_yticks(range(len(table)), table["label"], fontsize=6.5)
    ax.grid(False)
    for side in ("top", "right", "left", "bottom"):
        ax.spines[side].set_visible(False)
    ax.tick_params(length=0)
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label=colorbar_label)
    return ax
