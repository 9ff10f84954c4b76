"""Figures of the sensor characterisation (notebook 01, thesis §6.2, Figs. 6.4–6.13).

The tracks come from :func:`jou_lib.core.ekf.sensor_tracks` (columns :data:`jou_lib.core.ekf.TRACK_COLUMNS`),
the true path from the simulator's ``truth_sensors_*.csv``, the GNSS comparison from
:func:`jou_lib.core.ekf.compare_with_gnss`. Angles are drawn in degrees, lengths in m.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from .core import axes_or_new, legend_entries

__all__ = [
    "SOURCE_STYLE",
    "moving_average",
    "plot_paths",
    "plot_sensor_paths",
    "plot_sensor_timeseries",
    "plot_gnss_paths",
    "plot_gnss_headings",
]

#: Label, colour and line style of each source (and of the references).
SOURCE_STYLE = {
    "truth": {"label": "truth (simulated)", "color": "black", "ls": (0, (4, 2)), "lw": 1.0},
    "encoders": {"label": "encoder odometry", "color": "#ff7f0e", "ls": "-", "lw": 1.3},
    "imu": {"label": "integrated IMU", "color": "#1f77b4", "ls": "-", "lw": 1.1},
    "imu_no_lateral": {"label": "integrated IMU, lateral velocity removed", "color": "#9467bd", "ls": "-", "lw": 1.1},
    "ekf": {"label": "EKF (encoders + gyro)", "color": "#2ca02c", "ls": "-", "lw": 2.2, "alpha": 0.75},
    "gnss": {"label": "GPS /fix (ENU)", "color": "0.45"},
}


def _style(name: str, **over) -> dict:
    st = dict(SOURCE_STYLE.get(name, {"label": name}))
    st.update(over)
    return st


def moving_average(t: Sequence[float], y: Sequence[float], window_s: float) -> np.ndarray:
    """Centred moving average of ``y`` over ``window_s`` seconds (for display of noisy signals).

    The window is ``window_s`` divided by the median sample interval, in samples (at least 1);
    at the ends it shrinks to the samples available.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) < 2 or window_s <= 0:
        return y.copy()
    k = max(1, int(round(window_s / float(np.median(np.diff(t))))))
    return pd.Series(y).rolling(k, center=True, min_periods=1).mean().to_numpy()


def plot_paths(
    tracks: dict[str, pd.DataFrame],
    truth: pd.DataFrame | None = None,
    sources: Sequence[str] | None = None,
    ax=None,
    limits: tuple[float, float, float, float] | None = None,
    legend: bool = True,
):
    """XY paths of the given sources (and the true path), equal axes; returns the Axes.

    ``limits = (xmin, xmax, ymin, ymax)`` zooms in (a detail view); the start pose is marked ▶.
    """
    ax = axes_or_new(ax, (3.4, 3.0))
    if truth is not None:
        ax.plot(truth["x"], truth["y"], **_style("truth"), zorder=5)
    for name in sources or tracks:
        tr = tracks[name]
        ax.plot(tr["x"], tr["y"], **_style(name))
    ax.plot([0.0], [0.0], ">", color="black", ms=6, zorder=6, label="start = end pose" if truth is not None else "start")
    if limits is not None:
        ax.set_xlim(limits[0], limits[1])
        ax.set_ylim(limits[2], limits[3])
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if legend:
        ax.legend(frameon=True, framealpha=0.9, loc="best")
    return ax


def plot_sensor_paths(
    tracks: dict[str, pd.DataFrame], truth: pd.DataFrame, title: str | None = None, margin: float = 1.5
):
    """Three XY views of one run (thesis Figs. 6.4/6.5/6.9 or 6.10/6.11/6.13); returns the Figure.

    (a) every source at full extent — the doubly integrated IMU runs away; (b) detail: the room,
    the true path ± ``margin`` m; (c) the IMU with its lateral velocity removed, beside the EKF.
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(7.2, 3.0))
    plot_paths(tracks, truth, ["ekf", "encoders", "imu"], ax=axes[0], legend=False)
    x0, x1 = float(truth["x"].min()) - margin, float(truth["x"].max()) + margin
    y0, y1 = float(truth["y"].min()) - margin, float(truth["y"].max()) + margin
    plot_paths(tracks, truth, ["ekf", "encoders", "imu"], ax=axes[1], limits=(x0, x1, y0, y1), legend=False)
    plot_paths(tracks, truth, ["ekf", "imu_no_lateral"], ax=axes[2], legend=False)
    axes[0].set_title("(a) all sources")
    axes[1].set_title("(b) detail: the room")
    axes[2].set_title("(c) IMU without lateral velocity")
    fig.legend(*legend_entries(axes), loc="outside lower center", ncol=3, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def plot_sensor_timeseries(
    tracks: dict[str, pd.DataFrame],
    truth: pd.DataFrame | None = None,
    title: str | None = None,
    smooth_s: float = 1.0,
    sources: Sequence[str] = ("ekf", "encoders", "imu", "imu_no_lateral"),
    published_means: tuple[float, float] | None = None,
):
    """θ, heading error, body velocities and accelerations against time (thesis Figs. 6.6–6.8).

    3 × 2 panels: (a) θ (unwrapped, every source from 0); (b) θ − θ_true (or θ − θ_EKF without a
    truth); (c), (d) forward and lateral velocity; (e), (f) forward and lateral acceleration —
    the IMU's measured ones and what the encoders say the robot felt (``dv/dt``, ``v·ω``), both
    averaged over ``smooth_s`` for display; the IMU's means (6.1) as dashed lines and, with
    ``published_means = (ax, ay)``, the thesis's as dotted ones. Returns the Figure.
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(7.2, 6.6), sharex=True)
    ref_name = "true" if truth is not None else "EKF"
    ref = truth if truth is not None else tracks["ekf"]
    ref_t = (ref["stamp_ns"].to_numpy() - tracks["encoders"]["stamp_ns"].iloc[0]) * 1e-9
    if truth is not None:
        axes[0, 0].plot(ref_t, np.degrees(ref["theta"]), **_style("truth"), zorder=5)
    for name in sources:
        tr = tracks[name]
        t = tr["t"].to_numpy()
        st = _style(name)
        if name != "imu_no_lateral":  # same heading as "imu"
            axes[0, 0].plot(t, np.degrees(tr["theta"]), **st)
            if not (truth is None and name == "ekf"):
                err = tr["theta"].to_numpy() - np.interp(t, ref_t, ref["theta"].to_numpy())
                axes[0, 1].plot(t, np.degrees(err), **st)
        axes[1, 0].plot(t, tr["v_fwd"], **st)
        axes[1, 1].plot(t, tr["v_lat"], **st)
        if name in ("encoders", "imu"):
            axes[2, 0].plot(t, moving_average(t, tr["a_fwd"], smooth_s), **st)
            axes[2, 1].plot(t, moving_average(t, tr["a_lat"], smooth_s), **st)
    for j, (ax, col) in enumerate(zip(axes[2], ("a_fwd", "a_lat"))):
        ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
        if "imu" in tracks:
            m = float(tracks["imu"][col].mean())
            ax.axhline(m, color=SOURCE_STYLE["imu"]["color"], ls="--", lw=0.9, label="IMU mean, eq. (6.1)")
        if published_means is not None:
            ax.axhline(published_means[j], color="#d62728", ls=":", lw=1.1, label="thesis's mean, eq. (6.1)")
    axes[0, 0].set_ylabel(r"$\theta$ (°)")
    axes[0, 1].set_ylabel(rf"$\theta - \theta_{{\mathrm{{{ref_name}}}}}$ (°)")
    axes[1, 0].set_ylabel(r"$v_x$ (m/s)")
    axes[1, 1].set_ylabel(r"$v_y$ (m/s)")
    axes[2, 0].set_ylabel(r"$a_x$ (m/s²)")
    axes[2, 1].set_ylabel(r"$a_y$ (m/s²)")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].set_title("(a) heading")
    axes[0, 1].set_title(f"(b) heading error (against the {ref_name} heading)")
    axes[1, 0].set_title("(c) forward velocity")
    axes[1, 1].set_title("(d) lateral velocity (0 if the robot does not slip)")
    axes[2, 0].set_title(rf"(e) forward accel.: IMU vs encoders' $\dot v$ ({smooth_s:g} s mean)")
    axes[2, 1].set_title(rf"(f) lateral accel.: IMU vs encoders' $v\omega$ ({smooth_s:g} s mean)")
    fig.legend(*legend_entries(axes.flat), loc="outside lower center", ncol=3, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def plot_gnss_paths(comparison, enu: pd.DataFrame, sources: Sequence[str] = ("encoders", "ekf"), ax=None):
    """The GNSS track in ENU and the sources rigidly aligned to it; returns the Axes.

    ``comparison``: a :class:`jou_lib.core.ekf.GnssComparison`; the legend gives each source's RMS
    distance to the GNSS after the alignment.
    """
    ax = axes_or_new(ax, (3.6, 5.0))
    ax.plot(enu["east"], enu["north"], ".", ms=1.8, **_style("gnss"), zorder=1)
    for name in sources:
        a = comparison.aligned[name]
        rms = comparison.summary.loc[name, "aligned_rms"]
        st = _style(name)
        st["label"] = f"{st['label']}: RMS {rms:.1f} m"
        ax.plot(a["east"], a["north"], **st, zorder=3)
    e0, n0 = float(enu["east"].iloc[0]), float(enu["north"].iloc[0])
    ax.plot([e0], [n0], "o", mfc="white", mec="black", ms=5, zorder=4, label="first fix (ENU origin)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=1)
    return ax


def plot_gnss_headings(
    tracks: dict[str, pd.DataFrame],
    comparison,
    sources: Sequence[str] = ("ekf", "encoders", "imu"),
    deviation_sources: Sequence[str] = ("encoders", "ekf"),
    title: str | None = None,
):
    """Headings of a real run against the GNSS track's chords; returns the Figure (2 panels).

    (a) θ of each source (unwrapped, from 0) and, as grey bars over their windows, the GNSS
    chord directions shifted by the EKF's offset; (b) per window, the deviation of each source's
    chord direction from the GNSS's (:func:`jou_lib.core.ekf.compare_with_gnss`) and, as a line, the
    gyro heading minus the encoder heading (mean removed): where the encoders' deviation follows
    that line, the GNSS sides with the gyro.
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7.2, 5.0), sharex=True)
    w = comparison.windows
    t0 = int(tracks["encoders"]["stamp_ns"].iloc[0])
    a = (w["start_ns"].to_numpy() - t0) * 1e-9
    b = (w["end_ns"].to_numpy() - t0) * 1e-9
    mid = 0.5 * (a + b)
    for name in sources:
        tr = tracks[name]
        st = _style(name)
        if name == "imu":
            st["label"] = "integrated gyro"
        axes[0].plot(tr["t"], np.degrees(tr["theta"]), **st)
    # GNSS chord directions, continued next to the EKF's heading (same offset)
    off = comparison.summary.loc["ekf", "heading_offset"]
    ekf_mid = np.interp(mid, tracks["ekf"]["t"], tracks["ekf"]["theta"])
    course = w["course"].to_numpy() - off
    course = ekf_mid + np.angle(np.exp(1j * (course - ekf_mid)))  # the branch nearest the EKF's
    axes[0].hlines(np.degrees(course), a, b, color="0.35", lw=2.5, alpha=0.6, label="GPS chord direction (EKF offset)")
    for name in deviation_sources:
        st = _style(name)
        rms = np.degrees(comparison.summary.loc[name, "heading_rms"])
        axes[1].plot(mid, np.degrees(w[f"deviation_{name}"]), "o", color=st["color"], ms=4,
                     label=f"{st['label']}: RMS {rms:.1f}°")  # fmt: skip
    if "imu" in tracks and "encoders" in tracks:
        te = tracks["encoders"]["t"].to_numpy()
        d = np.interp(te, tracks["imu"]["t"], tracks["imu"]["theta"]) - tracks["encoders"]["theta"].to_numpy()
        inside = (te >= a.min()) & (te <= b.max())
        d = d - d[inside].mean()
        axes[1].plot(te, np.degrees(d), color="0.3", lw=1.0, label="gyro − encoder heading (mean removed)")
    axes[1].axhline(0.0, color="0.6", lw=0.6, zorder=0)
    axes[0].set_ylabel(r"$\theta$ (°)")
    axes[1].set_ylabel("deviation from the GPS (°)")
    axes[1].set_xlabel("t (s)")
    axes[0].set_title("(a) heading, every source from 0 at the start")
    axes[1].set_title("(b) chord direction minus the GPS's, per window (constant offset removed)")
    for ax in axes:
        ax.legend(frameon=True, framealpha=0.9, loc="best", fontsize=7)
    if title:
        fig.suptitle(title)
    return fig
