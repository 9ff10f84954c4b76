"""Figures of the model's validation (notebook 05): coefficient intervals and their coverage, the
lever-arm fit of the published means, leave-one-velocity-out errors, positive semi-definiteness,
distance scaling and NEES, and the covariance of ``jou apply`` between updates."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..models.quadratic import design_matrix
from ..models.physical import frame_offset_error, heading_change, predict_cov, predict_mean, side_of_group
from ..core.statistics import GroupStats, vec_to_cov
from .core import SIDE_COLOURS, axes_or_new

__all__ = [
    "METHOD_STYLE",
    "plot_coefficient_intervals",
    "plot_interval_coverage",
    "plot_lever_arm_fit",
    "plot_lovo_errors",
    "plot_min_eigenvalue",
    "plot_distance_scaling",
    "plot_anees",
    "plot_apply_covariance",
]

#: Colours and labels of the interval methods and the models.
METHOD_STYLE = {
    "sampling": ("#1f77b4", "sampling error, propagated"),
    "ols": ("#ff7f0e", "least squares (residuals, t)"),
    "bootstrap": ("#2ca02c", "bootstrap over legs"),
    "parametric": ("#9467bd", "parametric bootstrap"),
}
MODEL_STYLE = {
    ("quadratic", "linear"): ("#7f7f7f", "--", "quadratic (thesis), linear"),
    ("quadratic", "compounded"): ("#bcbd22", ":", "quadratic, compounded"),
    ("physical", "linear"): ("#ff7f0e", "--", "physical, linear"),
    ("physical", "compounded"): ("#1f77b4", "-", "physical, compounded (SE(2))"),
}
_UNIT = {"e_x": ("mm", 1e3), "e_y": ("mm", 1e3), "e_theta": ("mrad", 1e3)}
_SYM = {"e_x": r"e_x", "e_y": r"e_y", "e_theta": r"e_\theta"}


def plot_coefficient_intervals(intervals: dict[str, pd.DataFrame], components: Sequence[str] = ("e_x", "e_y", "e_theta"), axes=None):
    """Half-widths of the 95 % intervals of the mean components' coefficients a, b, c, per method.

    ``intervals``: method → frame of :func:`jou_lib.studies.validation.coefficient_intervals` (or a
    bootstrap). One panel per term, rows side × component, the half-width on a log axis in mm or
    mrad per d0 per (rad/s)^k, and the coefficient's own |value| (grey bar) for scale.
    """
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, 3, figsize=(7.2, 2.9), sharey=True)
    rows = [(s, c) for s in ("forward", "backward") for c in components]
    units = {"a": r" (rad/s)$^{-2}$", "b": r" (rad/s)$^{-1}$", "c": ""}
    markers = {"sampling": "o", "ols": "s", "bootstrap": "^", "parametric": "x"}
    first = next(iter(intervals.values()))
    for ax, term in zip(axes, ("a", "b", "c")):
        est = first[first.term == term].set_index(["side", "component"])
        vals = [abs(est.loc[key, "estimate"]) * _UNIT[key[1]][1] for key in rows]
        ax.barh(range(len(rows)), vals, height=0.6, color="0.88", label="|coefficient|")
        for method, df in intervals.items():
            colour, label = METHOD_STYLE.get(method, ("k", method))
            sub = df[df.term == term].set_index(["side", "component"])
            hw = [(sub.loc[key, "upper"] - sub.loc[key, "lower"]) / 2 * _UNIT[key[1]][1] for key in rows]
            ax.plot(hw, range(len(rows)), markers.get(method, "o"), color=colour, mfc="none" if method == "parametric" else colour,
                    ms=5, label=f"± 95 %: {label}")  # fmt: skip
        ax.set_xscale("log")
        ax.set_xlabel(f"mm or mrad per d0{units[term]}")
        ax.set_title(f"term {term}")
    axes[0].set_yticks(range(len(rows)))
    axes[0].set_yticklabels([f"{s} ${_SYM[c]}$" for s, c in rows])
    axes[0].invert_yaxis()
    return axes


def plot_interval_coverage(coverage: pd.DataFrame, level: float = 0.95, ax=None, label_col: str = "method",
                           colour_col: str | None = None):  # fmt: skip
    """Coverage rate of each row's intervals (with the 95 % interval of the rate: ``rate_lo``,
    ``rate_hi``) against the level; colours by ``colour_col`` (default ``label_col``) in
    :data:`METHOD_STYLE`."""
    ax = axes_or_new(ax, (3.4, 2.4))
    for i, r in enumerate(coverage.itertuples()):
        name = getattr(r, colour_col or label_col)
        colour = METHOD_STYLE.get(name, ("#1f77b4", name))[0]
        ax.errorbar(r.rate * 100, i, xerr=[[(r.rate - r.rate_lo) * 100], [(r.rate_hi - r.rate) * 100]], fmt="o",
                    color=colour, capsize=3)  # fmt: skip
    ax.axvline(level * 100, color="k", lw=0.8, ls="--")
    ax.set_yticks(range(len(coverage)))
    ax.set_yticklabels([METHOD_STYLE.get(m, (None, m))[1] for m in coverage[label_col]])
    ax.invert_yaxis()
    ax.set_xlabel("intervals containing the truth (%)")
    return ax


def plot_lever_arm_fit(groups: Sequence[GroupStats], fit, quadratic=None, vtheta_range=(-0.25, 0.25), axes=None):
    """The published (or any) group means against vθ: the physical fit, its lever-arm term (L) alone,
    and the quadratic, for e_x, e_y, e_θ and both directions; error bars ±2 sampling s.e."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, 3, figsize=(7.2, 2.8))
    pm = fit.params
    d0 = fit.d0
    for side, sign in (("forward", 1.0), ("backward", -1.0)):
        colour = SIDE_COLOURS[side]
        v = np.linspace(*vtheta_range, 241)
        vx = 0.5 * sign
        sides = np.array([side_of_group(vx, x) for x in v])
        full = predict_mean(pm, vx, v, d0, sides)
        lev = np.array([frame_offset_error(heading_change(vx, x, d0, pm.turn_bias), pm.lever(s)) for x, s in zip(v, sides)])
        sel = [g for g in groups if g.imu_ok and np.sign(g.vx) == sign]
        for j, comp in enumerate(("e_x", "e_y", "e_theta")):
            ax = axes[j]
            f = _UNIT[comp][1]
            # break the curves where the facing triplet changes (vθ = 0 of the trajectory)
            for part in (v < 0, v >= 0):
                ax.plot(v[part], full[part, j] * f, color=colour, label=f"{side}: physical fit" if part[-1] else None)
                if comp != "e_theta":
                    ax.plot(v[part], lev[part, j] * f, color=colour, ls=":", lw=1.2,
                            label=f"{side}: lever-arm term (L)" if part[-1] else None)  # fmt: skip
            if quadratic is not None:
                q = design_matrix(v) @ getattr(quadratic, side).coefficients
                ax.plot(v, q[:, j] * f, color=colour, ls="--", lw=0.9, alpha=0.7, label=f"{side}: quadratic (refit)")
            vt = np.array([g.vtheta for g in sel])
            y = np.array([g.mean[j] for g in sel]) * f
            se = np.array([np.sqrt(g.cov[j, j] / g.n) for g in sel]) * f
            ax.errorbar(vt, y, yerr=2 * se, fmt="o", color=colour, mfc="white", mew=1.2, ms=4, capsize=2,
                        label=f"{side}: published mean" if j == 0 else None)  # fmt: skip
            ax.set_xlabel(r"$v_\theta$ (rad/s)")
            ax.set_ylabel(rf"${_SYM[comp]}$ per d0 ({_UNIT[comp][0]})")
    return axes


def plot_lovo_errors(cv: pd.DataFrame, axes=None, regions: pd.Series | None = None):
    """Leave-one-velocity-out prediction errors of the held-out groups' means, per model; with
    ``regions`` (:func:`jou_lib.studies.validation.lovo_regions`) the extrapolated groups are marked "(extr.)"."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, 3, figsize=(7.2, 2.6), sharey=True)
    colours = {"quadratic": "#7f7f7f", "physical": "#1f77b4"}
    keys = list(dict.fromkeys(zip(cv["vx"], cv["vtheta"])))
    extr = set()
    if regions is not None:
        extr = {(vx, vt) for vx, vt, r in zip(cv["vx"], cv["vtheta"], regions) if r == "extrapolation"}
    labels = [f"({vx:+.1f}, {vt:+.1f})" + (" (extr.)" if (vx, vt) in extr else "") for vx, vt in keys]
    y = np.arange(len(keys))
    for ax, comp in zip(axes, ("e_x", "e_y", "e_theta")):
        f = _UNIT[comp][1]
        for k, (m, sub) in enumerate(cv.groupby("model", sort=False)):
            s = sub.set_index(["vx", "vtheta"]).loc[keys]
            ax.barh(y + (k - 0.5) * 0.38, s[f"err_{comp}"] * f, height=0.36, color=colours.get(m, "C0"), label=m)
        ax.axvline(0, color="k", lw=0.6)
        ax.set_xlabel(rf"predicted − published ${_SYM[comp]}$ ({_UNIT[comp][0]})")
    axes[0].set_yticks(y)
    axes[0].set_yticklabels(labels)
    axes[0].set_ylabel(r"held-out group $(v_x, v_\theta)$")
    axes[0].invert_yaxis()
    return axes


def plot_min_eigenvalue(models: dict, vtheta_range=(-0.3, 0.3), axes=None):
    """The smallest eigenvalue of Σ(vθ) per d0 of each model, both sides (mm², mrad², mixed units as SI·10⁶)."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(7.2, 2.6), sharey=True)
    v = np.linspace(*vtheta_range, 601)
    styles = ["-", "--", ":", "-."]
    for ax, side in zip(axes, ("forward", "backward")):
        for k, (name, m) in enumerate(models.items()):
            y = getattr(m, side).evaluate(v)
            w = np.linalg.eigvalsh(vec_to_cov(y[:, 3:]))[:, 0]
            ax.plot(v, w * 1e6, ls=styles[k % 4], color=f"C{k}", label=name)
        ax.axhline(0, color="k", lw=0.7)
        ax.axvspan(-0.2, 0.2, color="0.9", zorder=0, lw=0)
        ax.set_xlabel(r"$v_\theta$ (rad/s)")
        ax.set_title(f"{side} ($v_x$ {'≥' if side == 'forward' else '<'} 0)")
    axes[0].set_ylabel(r"min. eigenvalue of $\Sigma$ ($10^{-6}$ SI)")
    return axes


def plot_distance_scaling(tracks, model, groups=((0.5, 0.0), (0.5, 0.2)), comp: int = 1, d0: float = 3.0, axes=None):
    """Standard deviation of one error component at the Leica checkpoints against the distance
    driven (points, with the 95 % interval of an sd), over the legs of a group (``tracks``:
    :class:`jou_lib.pipeline.pose_tracks.CheckpointTrack`), and the physical model's prediction compounded on SE(2)
    and scaled linearly from d0 (curves)."""
    import matplotlib.pyplot as plt
    from scipy import stats

    if axes is None:
        _, axes = plt.subplots(1, len(groups), figsize=(7.2, 2.7), sharey=True)
    name = ("x", "y", r"\theta")[comp]
    unit, f = ("mrad", 1e3) if comp == 2 else ("mm", 1e3)
    pm = model.params
    s = np.linspace(0.02, d0, 80)
    for ax, (vx, vt) in zip(np.atleast_1d(axes), groups):
        sel = [t for t in tracks if np.isclose(t.vx, vx) and np.isclose(t.vtheta, vt)]
        comp_sd = np.sqrt([predict_cov(pm, vx, vt, x)[comp, comp] for x in s])
        lin_sd = np.sqrt(predict_cov(pm, vx, vt, d0)[comp, comp] * s / d0)
        ax.plot(s, comp_sd * f, color="#1f77b4", label="compounded on SE(2)")
        ax.plot(s, lin_sd * f, color="#ff7f0e", ls="--", label="linear in distance (4.68)")
        E = np.array([t.errors[:, comp] for t in sel])  # (legs, checkpoints)
        D = np.array([t.distance for t in sel])
        n = len(E)
        for c in range(E.shape[1]):
            sd = E[:, c].std(ddof=1)
            lo = sd * np.sqrt((n - 1) / stats.chi2.ppf(0.975, n - 1))
            hi = sd * np.sqrt((n - 1) / stats.chi2.ppf(0.025, n - 1))
            ax.errorbar(np.median(D[:, c]), sd * f, yerr=[[(sd - lo) * f], [(hi - sd) * f]], fmt="o", color="k", ms=4,
                        capsize=3, label=f"simulated legs (n = {n})" if c == 0 else None)  # fmt: skip
        ax.set_xlabel("distance driven since the update (m)")
        ax.set_title(rf"$(v_x, v_\theta)$ = ({vx:+.1f} m/s, {vt:+.1f} rad/s)")
        ax.set_ylim(bottom=0)
    np.atleast_1d(axes)[0].set_ylabel(rf"standard deviation of $e_{{{name}}}$ ({unit})")
    return axes


def plot_anees(table: pd.DataFrame, ax=None, models: Sequence[tuple[str, str]] | None = None, column: str = "anees",
               bounds: tuple[str, str] = ("anees_lo", "anees_hi"), expected: float = 3.0, ylabel: str = "average NEES (3 DoF)",
               log: bool = True):  # fmt: skip
    """Average NEES (or a per-component NEES, ``column='nees_y'`` with ``bounds=('nees1_lo', 'nees1_hi')``
    and ``expected=1``) per checkpoint distance of each (model, scaling), with its χ² bounds."""
    ax = axes_or_new(ax, (3.6, 2.8))
    keys = models or list(dict.fromkeys(zip(table["model"], table["scaling"])))
    for key in keys:
        sub = table[(table.model == key[0]) & (table.scaling == key[1])]
        colour, ls, label = MODEL_STYLE.get(key, ("k", "-", " ".join(key)))
        ax.plot(sub["distance"], sub[column], marker="o", ms=3.5, color=colour, ls=ls, label=label)
    b = table.drop_duplicates("checkpoint")
    ax.fill_between(b["distance"], b[bounds[0]], b[bounds[1]], color="0.85", zorder=0, label=r"95 % $\chi^2$ bounds")
    ax.axhline(expected, color="k", lw=0.6, ls=":")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("distance driven since the update (m)")
    ax.set_ylabel(ylabel)
    return ax


def plot_apply_covariance(poses: dict[str, pd.DataFrame], ax=None, t0_ns: int | None = None, window_s: tuple[float, float] | None = None):
    """σ_y of ``jou apply``'s covariance against time for several runs (e.g. scalings): the sawtooth of
    the 15 cm updates."""
    ax = axes_or_new(ax, (7.2, 2.4))
    for k, (name, df) in enumerate(poses.items()):
        t0 = df["stamp_ns"].iloc[0] if t0_ns is None else t0_ns
        t = (df["stamp_ns"].to_numpy() - t0) * 1e-9
        sel = np.ones(len(t), bool) if window_s is None else (t >= window_s[0]) & (t <= window_s[1])
        ax.plot(t[sel], np.sqrt(np.clip(df["c_yy"].to_numpy()[sel], 0, None)) * 1e3, color=f"C{k}", lw=1.0, label=name)
    ax.set_xlabel("time since the bag start (s)")
    ax.set_ylabel(r"$\sigma_y$ of the corrected pose (mm)")
    return ax
