"""Figures of the quadratic velocity model (notebook 04)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..models.quadratic import COMPONENTS, QuadraticModel, SideFit
from ..core.statistics import GroupStats
from .core import SIDE_COLOURS, axes_or_new

__all__ = ["COMPONENT_LABELS", "plot_component_fit", "plot_model_components", "plot_per_metre_model"]

#: Axis labels with the units of the per-d0 model components, and the factor to show them in.
COMPONENT_LABELS = {
    "e_x": (r"$e_x$ (mm)", 1e3),
    "e_y": (r"$e_y$ (mm)", 1e3),
    "e_theta": (r"$e_\theta$ (mrad)", 1e3),
    "c_xx": (r"$\Sigma_{xx}$ (mm$^2$)", 1e6),
    "c_xy": (r"$\Sigma_{xy}$ (mm$^2$)", 1e6),
    "c_xtheta": (r"$\Sigma_{x\theta}$ (mm·mrad)", 1e6),
    "c_yy": (r"$\Sigma_{yy}$ (mm$^2$)", 1e6),
    "c_ytheta": (r"$\Sigma_{y\theta}$ (mm·mrad)", 1e6),
    "c_thetatheta": (r"$\Sigma_{\theta\theta}$ (mrad$^2$)", 1e6),
}


def plot_component_fit(
    groups: Sequence[GroupStats],
    fit: SideFit,
    component: str,
    *,
    side: str = "forward",
    published: SideFit | None = None,
    vtheta_range: tuple[float, float] = (-0.25, 0.25),
    ax=None,
):
    """One model component against vθ: the group statistics (points) and the fitted parabola.

    ``published`` adds the thesis's published parabola as a dashed line for comparison.
    """
    ax = axes_or_new(ax)
    label, k = COMPONENT_LABELS[component]
    i = COMPONENTS.index(component)
    colour = SIDE_COLOURS[side]
    v = np.linspace(*vtheta_range, 201)
    ax.plot(v, fit.evaluate(v)[:, i] * k, color=colour, label=f"{side}: refit")
    if published is not None:
        ax.plot(v, published.evaluate(v)[:, i] * k, color=colour, ls="--", lw=1.0, alpha=0.8, label=f"{side}: published")
    vt = np.array([g.vtheta for g in groups])
    y = np.array([g.b_row[i] for g in groups]) * k
    ax.plot(vt, y, "o", color=colour, mfc="white", mew=1.3, label=f"{side}: statistics")
    ax.set_xlabel(r"$v_\theta$ (rad/s)")
    ax.set_ylabel(label)
    return ax


def plot_model_components(
    groups: Sequence[GroupStats],
    model: QuadraticModel,
    published: QuadraticModel | None = None,
    title: str | None = None,
):
    """The nine components against vθ, both signs of vx, in a 3 × 3 grid; returns the figure."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(7.2, 6.6), sharex=True)
    for ax, comp in zip(axes.flat, COMPONENTS):
        for side in ("forward", "backward"):
            sel = [g for g in groups if g.imu_ok and (g.vx >= 0) == (side == "forward")]
            plot_component_fit(
                sel, getattr(model, side), comp, side=side,
                published=getattr(published, side) if published is not None else None, ax=ax,
            )  # fmt: skip
        if ax not in axes[-1]:
            ax.set_xlabel("")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def plot_per_metre_model(model: QuadraticModel, vtheta_range: tuple[float, float] = (-0.25, 0.25), axes=None):
    """The per-metre model (6.35)–(6.36): mean error and standard deviation per metre driven.

    Left: the mean-error contribution per metre (mm/m, mrad/m); right: the square roots of
    the covariance diagonal for 1 m (mm, mrad), for both signs of vx.
    """
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(7.2, 2.8))
    v = np.linspace(*vtheta_range, 201)
    styles = {"e_x": "-", "e_y": "--", "e_theta": ":"}
    names = {"e_x": "x", "e_y": "y", "e_theta": r"\theta"}
    for side in ("forward", "backward"):
        y = getattr(model, side).evaluate(v) / model.d0  # per metre, (4.68) with d = 1 m
        for j, comp in enumerate(("e_x", "e_y", "e_theta")):
            unit = "mrad" if comp == "e_theta" else "mm"
            axes[0].plot(v, y[:, j] * 1e3, styles[comp], color=SIDE_COLOURS[side],
                         label=rf"{side} $\Delta e_{{{names[comp]}}}$ ({unit}/m)")  # fmt: skip
            var = y[:, 3 + (0, 3, 5)[j]]
            sd = np.sqrt(np.clip(var, 0, None)) * 1e3
            axes[1].plot(v, sd, styles[comp], color=SIDE_COLOURS[side],
                         label=rf"{side} $\sigma_{{{names[comp]}}}$ ({unit})")  # fmt: skip
            neg = var < 0
            if neg.any():
                axes[1].plot(v[neg], np.zeros(neg.sum()), "x", color=SIDE_COLOURS[side], ms=3)
    axes[0].set_ylabel("mean error per metre (mm/m, mrad/m)")
    axes[1].set_ylabel("standard deviation for 1 m (mm, mrad)")
    for ax in axes:
        ax.set_xlabel(r"$v_\theta$ (rad/s)")
        ax.legend(fontsize=6.5, ncol=2, frameon=False)
    return axes
