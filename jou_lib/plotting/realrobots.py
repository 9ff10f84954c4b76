"""Figures of the chain on real recordings (notebook 06): clock offsets, raw vs fused odometry per
group, the two models against the group statistics, the held-out NEES with the trial as the unit
(:func:`plot_clustered_anees`), and the mower's pipeline checks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..core.statistics import GroupStats
from .core import SIDE_COLOURS, axes_or_new

__all__ = [
    "plot_clock_offsets", "plot_odometry_comparison", "plot_model_fits", "plot_heldout_rms", "plot_clustered_anees",
    "plot_heading_law", "plot_leg_errors",
]

_UNIT = {"e_x": ("mm", 1e3), "e_y": ("mm", 1e3), "e_theta": ("mrad", 1e3)}
_SYM = {"e_x": r"e_x", "e_y": r"e_y", "e_theta": r"e_\theta"}
_ODO = {"raw": ("#ff7f0e", "raw wheel odometry"), "fused": ("#1f77b4", "wheels + gyro (EKF)")}
_MODEL = {"quadratic": ("#7f7f7f", "--", "quadratic (thesis, 4.58)"), "physical": ("#1f77b4", "-", "physical"),
          "none": ("k", ":", "no model (the odometry)")}


def plot_clock_offsets(offsets: pd.DataFrame, ax=None):
    """Each trial's clock offset by other signals, minus the one used (ms): against the raw odometry,
    the yaw rate alone and the speed alone; the used one's ±2σ (jackknife) as the bar at 0.

    ``offsets``: :func:`jou_lib.pipeline.pose_tracks.clock_offsets` (rows ``odometry`` 'filtered' and 'raw').
    """
    ax = axes_or_new(ax, (3.6, 2.6))
    used = offsets[offsets["odometry"] == "filtered"].set_index("trajectory")
    raw = offsets[offsets["odometry"] == "raw"].set_index("trajectory")
    x = np.arange(len(used))
    ax.errorbar(x, np.zeros(len(x)), yerr=2e3 * used["precision_s"], fmt="s", color="k", ms=4, capsize=3,
                label="used (filtered odometry), ±2σ")  # fmt: skip
    series = [("yaw_rate_s", used, "o", "#2ca02c", "yaw rate alone"), ("speed_s", used, "v", "#d62728", "speed alone")]
    if len(raw):
        series.insert(0, ("offset_s", raw.reindex(used.index), "D", "#ff7f0e", "against the raw odometry"))
    for k, (col, df, m, c, label) in enumerate(series):
        ax.plot(x + 0.12 * (k + 1), (df[col] - used["offset_s"]) * 1e3, m, color=c, ms=4, ls="none", label=label)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(x)
    ax.set_xticklabels([f"{t}\n{o * 1e3:+.0f} ms" for t, o in zip(used.index, used["offset_s"])], fontsize=7)
    ax.set_ylabel("offset − used offset (ms)")
    return ax


def plot_odometry_comparison(table: pd.DataFrame, axes=None, components: Sequence[str] = ("e_x", "e_y", "e_theta")):
    """RMS leg error per group of the raw and the fused odometry (bars), one panel per component.

    ``table``: :func:`jou_lib.studies.odometry_checks.compare_odometries` with keys direction, vx, vtheta.
    """
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, len(components), figsize=(7.2, 2.6), sharey=True)
    fused = table[table["odometry"] == "fused"].reset_index(drop=True)
    raw = table[table["odometry"] == "raw"].reset_index(drop=True)
    short = {"forward": "fwd", "backward": "bwd"}
    labels = [("all legs" if r.direction == "all" else f"{short.get(r.direction, r.direction)} vθ bin {r.vtheta:+.2f}") + f" (n={r.n})"
              for r in fused.itertuples()]  # fmt: skip
    y = np.arange(len(fused))
    for ax, comp in zip(np.atleast_1d(axes), components):
        unit, f = _UNIT[comp]
        for k, (name, df) in enumerate((("raw", raw), ("fused", fused))):
            colour, label = _ODO[name]
            ax.barh(y + (k - 0.5) * 0.38, df[f"rms_{comp}"] * f, height=0.36, color=colour, label=label)
        ax.set_xlabel(rf"RMS ${_SYM[comp]}$ per leg ({unit})")
    first = np.atleast_1d(axes)[0]
    first.set_yticks(y)
    first.set_yticklabels(labels, fontsize=7)
    first.invert_yaxis()
    return axes


def plot_model_fits(groups: Sequence[GroupStats], models: dict, vtheta_range: tuple[float, float] | None = None, axes=None):
    """Group means (±2 s.e.) and standard deviations against vθ with each model's curve, for the
    forward groups (vx ≥ 0): row 1 the means, row 2 the standard deviations, per component.

    ``models``: name → model ('quadratic': a :class:`jou_lib.models.quadratic.QuadraticModel` with a forward
    side; 'physical': a :class:`jou_lib.models.physical.PhysicalFit`), evaluated at the groups' mean vx and
    d0. A quadratic variance below 0 has no standard deviation (a gap in its curve).
    """
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(2, 3, figsize=(7.2, 4.6), sharex=True)
    fwd = [g for g in groups if g.vx >= 0 and g.imu_ok]
    vt = np.array([g.vtheta for g in fwd])
    vx = float(np.mean([g.vx for g in fwd]))
    d0 = fwd[0].d0
    lo, hi = vtheta_range or (vt.min() - 0.1, vt.max() + 0.1)
    v = np.linspace(lo, hi, 201)
    curves = {}
    for name, m in models.items():
        if hasattr(m, "params"):
            mc = [m.mean_cov(vx, x, d0, "LEFT") for x in v]
        else:
            mc = [m.forward.mean_cov(x) for x in v]
        mu = np.array([a for a, _ in mc])
        var = np.array([np.diag(S) for _, S in mc])
        curves[name] = (mu, np.sqrt(np.where(var >= 0, var, np.nan)))
    for j, comp in enumerate(("e_x", "e_y", "e_theta")):
        unit, f = _UNIT[comp]
        ax_m, ax_s = axes[0, j], axes[1, j]
        for name, (mu, sd) in curves.items():
            colour, ls, label = _MODEL.get(name, ("k", "-", name))
            ax_m.plot(v, mu[:, j] * f, color=colour, ls=ls, label=label)
            ax_s.plot(v, sd[:, j] * f, color=colour, ls=ls, label=label)
        y = np.array([g.mean[j] for g in fwd]) * f
        se = np.array([np.sqrt(g.cov[j, j] / g.n) for g in fwd]) * f
        sd = np.array([np.sqrt(g.cov[j, j]) for g in fwd]) * f
        ax_m.errorbar(vt, y, yerr=2 * se, fmt="o", color="k", mfc="white", ms=4, capsize=2, label="group mean ±2 s.e.")
        ax_s.plot(vt, sd, "o", color="k", mfc="white", ms=4, label="group standard deviation")
        for g, s in zip(fwd, sd):
            ax_s.annotate(f"{g.n}", (g.vtheta, s), textcoords="offset points", xytext=(4, 3), fontsize=6)
        ax_m.axhline(0, color="k", lw=0.5)
        ax_m.set_ylabel(rf"mean ${_SYM[comp]}$ per d0 ({unit})")
        ax_s.set_ylabel(rf"sd of ${_SYM[comp]}$ per d0 ({unit})")
        ax_s.set_xlabel(r"$v_\theta$ (rad/s)")
        ax_s.set_ylim(bottom=0)
    return axes


def plot_heldout_rms(prediction: pd.DataFrame, component: str = "e_y", ax=None):
    """RMS residual of held-out legs against the distance driven, per model, and of the odometry
    without a model (``prediction``: :func:`jou_lib.studies.heldout.heldout_prediction`)."""
    ax = axes_or_new(ax, (3.4, 2.6))
    unit, f = _UNIT[component]
    for m, sub in prediction.groupby("model", sort=False):
        colour, ls, label = _MODEL.get(m, ("C0", "-", m))
        ax.plot(sub["distance"], sub[f"rms_{component}"] * f, marker="o", ms=3.5, color=colour, ls=ls, label=label)
    ax.set_xlabel("distance driven since the update (m)")
    ax.set_ylabel(rf"RMS ${_SYM[component]}$ residual ({unit})")
    ax.set_ylim(bottom=0)
    return ax


def plot_clustered_anees(table: pd.DataFrame, ax=None, spread: float = 0.025, log: bool = False, floor: float = 0.3):
    """Average NEES of held-out legs per checkpoint distance and (model, scaling), with its
    cluster-robust interval (trials as the units, ``lo``–``hi``, clipped at 0) as error bars and the naive
    χ² bounds of independent legs shaded (``table``: :func:`jou_lib.studies.heldout.heldout_verdicts`).

    A (model, scaling) that fails somewhere (no valid Σ on a leg) is drawn with open markers and says
    on how many legs (at most, over the checkpoints) in its label; its average is over its valid legs
    only. Models are spread by ``spread`` m along the distance so that their bars do not overlap. With
    ``log`` the axis is logarithmic and the intervals' lower ends are clipped at ``floor`` instead of 0.
    """
    from .validation import MODEL_STYLE

    ax = axes_or_new(ax, (3.6, 2.8))
    keys = list(dict.fromkeys(zip(table["model"], table["scaling"])))
    b = table.drop_duplicates("checkpoint")
    ax.fill_between(b["distance"], b["anees_lo"], b["anees_hi"], color="0.88", zorder=0,
                    label=r"95 % $\chi^2$ bounds, legs as if independent")  # fmt: skip
    ax.axhline(3.0, color="k", lw=0.6, ls=":")
    for k, key in enumerate(keys):
        sub = table[(table.model == key[0]) & (table.scaling == key[1])]
        colour, ls, label = MODEL_STYLE.get(key, ("k", "-", " ".join(key)))
        x = sub["distance"].to_numpy() + (k - (len(keys) - 1) / 2) * spread
        y = sub["anees"].to_numpy(float)
        err = np.vstack([y - np.clip(sub["lo"].to_numpy(float), floor if log else 0.0, None), sub["hi"].to_numpy(float) - y])
        failed = int(sub["failed"].max())
        if failed:
            label += f" (no valid Σ on {failed} legs)"
        ax.errorbar(x, y, yerr=err, color=colour, ls=ls, marker="o", ms=3.5, capsize=2, lw=1.0,
                    mfc="none" if failed else colour, label=label)  # fmt: skip
    if log:
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0)
    ax.set_xlabel("distance driven since the update (m)")
    ax.set_ylabel("average NEES (3 DoF)")
    return ax


def plot_heading_law(e_theta, predicted, ax=None, label: str = "legs"):
    """Leg heading errors against a law's prediction (mrad), with the identity line."""
    ax = axes_or_new(ax, (3.4, 2.8))
    e = np.asarray(e_theta, dtype=float) * 1e3
    q = np.asarray(predicted, dtype=float) * 1e3
    lim = [min(e.min(), q.min()), max(e.max(), q.max())]
    ax.plot(lim, lim, color="0.6", lw=0.8, label="identity")
    ax.plot(q, e, "o", ms=3, color=SIDE_COLOURS["forward"], mfc="none", label=label)
    ax.set_xlabel(r"law $(g-1)\,\Delta\theta_{ref} - c\,n$ (mrad)")
    ax.set_ylabel(r"leg $e_\theta$ (mrad)")
    return ax


def plot_leg_errors(legs: pd.DataFrame, mark=None, ax=None, mark_label: str = "marked legs"):
    """Leg position errors e_x against e_y (m), the legs of ``mark`` (a boolean mask) highlighted."""
    ax = axes_or_new(ax, (3.4, 2.8))
    mark = np.zeros(len(legs), bool) if mark is None else np.asarray(mark, bool)
    ax.plot(legs["e_y"][~mark], legs["e_x"][~mark], "o", ms=3, color="0.5", mfc="none", label="other legs")
    if mark.any():
        ax.plot(legs["e_y"][mark], legs["e_x"][mark], "o", ms=5, color=SIDE_COLOURS["backward"], label=mark_label)
    ax.set_xlabel(r"$e_y$ (m)")
    ax.set_ylabel(r"$e_x$ (m)")
    return ax
