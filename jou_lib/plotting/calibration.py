"""The report of ``jou calibrate``: one self-contained HTML page (``index.html``) about a user's robot.

:func:`calibration_html` renders a :class:`jou_lib.studies.calibration.CalibrationResult`: the
summary, the parameters to paste, the systematic calibration with its intervals (per held-out fold
too), the held-out systematic error before and after, the runs and legs on a map, the corrected legs'
error ellipses per group, the noise models' fits, the held-out NEES, the clock and body offsets found
per bag, and what the data cannot tell. Figures are drawn on matplotlib ``Figure`` objects (no pyplot,
no global state) and embedded as base64 PNG: the page needs no other file and no network.
"""

from __future__ import annotations

import html
import math

import numpy as np

from .core import SIDE_COLOURS, style
from .render import figure_png, figure_uris

__all__ = ["calibration_html", "report_figures", "figure_png", "plot_runs_map", "plot_fold_estimates", "plot_before_after",
           "plot_group_ellipses", "plot_model_fits", "plot_heldout_nees"]

#: At most this many bags (groups) get a panel of the map (of the ellipses).
MAX_PANELS = 12
_MM = 1e3


def _figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _grid(n: int, cols: int = 4) -> tuple[int, int]:
    cols = max(1, min(cols, n))
    return int(math.ceil(n / cols)), cols


def plot_runs_map(res):
    """The reference's path of each bag (its own frame) with the legs' starts: in a group (filled,
    by direction) or outside (open). One panel per bag, at most :data:`MAX_PANELS`."""
    cl = res.cl
    keys = list(cl.paths)[:MAX_PANELS]
    rows, cols = _grid(len(keys))
    fig = _figure(2.6 * cols, 2.4 * rows)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel()[len(keys):]:
        ax.set_visible(False)
    for ax, key in zip(axes.ravel(), keys):
        xy = cl.paths[key]
        ax.plot(xy[:, 0], xy[:, 1], color="0.6", lw=0.8)
        legs = cl.legs[(cl.legs["session"] == key[0]) & (cl.legs["bag"] == key[1])]
        for d, colour in SIDE_COLOURS.items():
            sel = legs[legs["direction"] == d]
            inside = sel[sel["in_group"]]
            outside = sel[~sel["in_group"]]
            ax.plot(inside["x0"], inside["y0"], "o", color=colour, ms=3, mew=0, label=f"{d} leg" if key == keys[0] else None)
            ax.plot(outside["x0"], outside["y0"], "o", mfc="none", color=colour, ms=3.5, mew=0.8,
                    label=f"{d}, outside the groups" if key == keys[0] else None)  # fmt: skip
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{key[1]} ({len(legs)} legs)", fontsize=8)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    if keys:
        fig.legend(loc="outside lower center", ncol=4, frameon=False, fontsize=7)
    return fig


#: Past this many units the per-unit axes carry no tick labels (the units are numbered, coloured by session).
MAX_TICKS = 20
_SESSION_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def _unit_axis(ax, labels: list[str], sessions: list[str]) -> list[str]:
    """Ticks of a per-unit axis: each unit's name up to :data:`MAX_TICKS` units, else none (an index
    axis); returns each unit's colour (its session's)."""
    order = list(dict.fromkeys(sessions))
    colours = [_SESSION_COLOURS[order.index(s) % len(_SESSION_COLOURS)] if len(order) > 1 else _SESSION_COLOURS[0] for s in sessions]
    if len(labels) <= MAX_TICKS:
        ax.set_xticks(np.arange(len(labels)))
        ax.set_xticklabels([str(u)[:16] for u in labels], rotation=60, ha="right", fontsize=6)
    else:
        ax.set_xlabel(f"held-out unit (1 … {len(labels)}" + (", colour: session)" if len(order) > 1 else ")"), fontsize=7)
    return colours


def _fold_sessions(res) -> list[str]:
    h = res.heldout
    if not len(h):
        return ["" for _ in range(len(res.folds))]
    first = h.groupby("fold")["session"].first()
    return [str(first.get(k, "")) for k in res.folds["fold"]]


def plot_fold_estimates(res):
    """σ, κ, ψ fitted without each held-out fold (points), the fit on every unit (line) and its 95 %
    interval (band: CR2 with Bell–McCaffrey degrees of freedom; none with fewer than 3 units). Past
    :data:`MAX_TICKS` folds the axis is numbered and coloured by session, without a label per unit."""
    from ..models.kinematics import PARAMETERS

    cal = res.calibration
    inf = res.inference.set_index("parameter") if res.inference is not None else None
    labels = {"scale": ("scale σ", 1.0), "heading_per_m": ("heading drift κ (mrad/m)", 1e3), "heading_scale": ("heading scale ψ", 1.0)}
    fig = _figure(7.5, 2.3)
    axes = fig.subplots(1, 3, squeeze=False)[0]
    sessions = _fold_sessions(res)
    for k, (ax, name) in enumerate(zip(axes, PARAMETERS)):
        lab, f = labels[name]
        v = getattr(cal.correction, name) * f
        ax.axhline(v, color="k", lw=1)
        if inf is not None and math.isfinite(inf.loc[name, "lo"]):
            ax.axhspan(inf.loc[name, "lo"] * f, inf.loc[name, "hi"] * f, color="0.85", zorder=0)
        if len(res.folds) and name in res.folds:
            y = res.folds[name].to_numpy(float) * f
            colours = _unit_axis(ax, list(res.folds["held_out"]), sessions)
            ax.scatter(np.arange(len(y)), y, c=colours, s=12 if len(y) <= MAX_TICKS else 5, linewidths=0)
        ax.set_title(lab + ("" if cal.free[k] else " (not fitted)"))
    axes[0].set_ylabel("without the held-out fold")
    return fig


def plot_before_after(res):
    """The held-out legs' class means with the nominal (grey) and the corrected (colour) odometry,
    per component, with each class's leg count."""
    h = res.heldout
    classes = list(dict.fromkeys(h["class"]))
    fig = _figure(7.5, 2.6)
    axes = fig.subplots(1, 3, squeeze=False)[0]
    x = np.arange(len(classes))
    for ax, c, f, unit in zip(axes, ("x", "y", "theta"), (_MM, _MM, _MM), ("mm", "mm", "mrad")):
        b = h.groupby("class", sort=False)[f"before_{c}"].mean().reindex(classes).to_numpy() * f
        a = h.groupby("class", sort=False)[f"after_{c}"].mean().reindex(classes).to_numpy() * f
        ax.bar(x - 0.2, b, 0.4, color="0.65", label="nominal")
        ax.bar(x + 0.2, a, 0.4, color="#2ca02c", label="corrected")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xticks(x)
        n = h.groupby("class", sort=False).size().reindex(classes).to_numpy()
        ax.set_xticklabels([f"{_class_label(k)} (n={m})" for k, m in zip(classes, n)], rotation=60, ha="right", fontsize=6)
        ax.set_title(f"mean e_{c} per leg ({unit})")
    axes[0].legend(frameon=False, fontsize=7)
    return fig


def _class_label(cls: str) -> str:
    from ..studies.calibration import class_label

    return class_label(cls)


def _ellipse(mu, C, r: float, n: int = 121):
    w, V = np.linalg.eigh(C)
    t = np.linspace(0, 2 * np.pi, n)
    return (mu[:, None] + V @ (np.sqrt(np.clip(w, 0, None))[:, None] * r * np.vstack([np.cos(t), np.sin(t)]))).T


def plot_group_ellipses(res):
    """Each group's corrected legs (e_x, e_y in mm; its outliers left out) with the 95 % ellipse of
    its µ, Σ (2-D marginal)."""
    groups = res.groups[:MAX_PANELS]
    rows, cols = _grid(max(len(groups), 1))
    fig = _figure(2.3 * cols, 2.2 * rows)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel()[len(groups):]:
        ax.set_visible(False)
    r95 = math.sqrt(-2 * math.log(0.05))  # the 2-D normal's 95 % radius
    for ax, g, members in zip(axes.ravel(), groups, res.group_members):
        sel = res.legs[members]
        colour = SIDE_COLOURS["forward" if g.vx >= 0 else "backward"]
        ax.plot(sel["e_x"] * _MM, sel["e_y"] * _MM, "o", color=colour, ms=2.5, mew=0, alpha=0.8)
        xy = _ellipse(g.mean[:2], g.cov[:2, :2], r95) * _MM
        ax.plot(xy[:, 0], xy[:, 1], color="0.2", lw=0.9)
        ax.plot(g.e_x * _MM, g.e_y * _MM, "+", color="0.2", ms=7)
        ax.set_title(f"vx {g.vx:+.2f}, vθ {g.vtheta:+.2f} (n={g.n})", fontsize=7)
        ax.set_xlabel("e_x (mm)")
        ax.set_ylabel("e_y (mm)")
    return fig


def plot_model_fits(res):
    """The corrected legs' group means and standard deviations (points, ±1.96 sampling SE) against the
    model's variable, with the quadratic's and the physical model's curves (per d0)."""
    from ..models.quadratic import side_of

    groups = res.groups
    fig = _figure(7.5, 4.4)
    axes = fig.subplots(2, 3, squeeze=False)
    if not groups:
        return fig
    curv = res.variable == "curvature"
    arg = lambda vx, vt: (vt / vx if curv else vt)  # noqa: E731
    d0 = groups[0].d0
    names = ("e_x (mm)", "e_y (mm)", "e_θ (mrad)")
    for side, colour in SIDE_COLOURS.items():
        gs = [g for g in groups if side_of(g.vx) == side]
        if not gs:
            continue
        a = np.array([arg(g.vx, g.vtheta) for g in gs])
        mu = np.array([g.mean for g in gs]) * _MM
        sd = np.array([np.sqrt(np.diag(g.cov)) for g in gs]) * _MM
        n = np.array([g.n for g in gs])
        for k in range(3):
            axes[0, k].errorbar(a, mu[:, k], 1.96 * sd[:, k] / np.sqrt(n), fmt="o", color=colour, ms=3.5, capsize=2, label=side)
            axes[1, k].errorbar(a, sd[:, k], 1.96 * sd[:, k] / np.sqrt(2 * (n - 1)), fmt="o", color=colour, ms=3.5, capsize=2)
        vx0 = float(np.median([g.vx for g in gs]))
        grid = np.linspace(a.min() - 0.1 * (np.ptp(a) or 1), a.max() + 0.1 * (np.ptp(a) or 1), 60)
        vt_grid = grid * vx0 if curv else grid
        for name, model, ls in (("quadratic", res.models.get("quadratic"), "--"), ("physical", res.models.get("physical"), "-")):
            if model is None or side not in tuple(getattr(model, "sides", ())):
                continue
            mus, sds = [], []
            for vt in vt_grid:
                m, S = model.mean_cov(vx0, float(vt), d0, "LEFT") if name == "physical" else model.side(vx0).mean_cov(float(model.argument(vx0, vt)))
                mus.append(m * _MM)
                sds.append(np.sqrt(np.clip(np.diag(S), 0, None)) * _MM)
            mus, sds = np.array(mus), np.array(sds)
            for k in range(3):
                axes[0, k].plot(grid, mus[:, k], ls, color=colour, lw=1, label=f"{name}" if k == 0 else None)
                axes[1, k].plot(grid, sds[:, k], ls, color=colour, lw=1)
    xl = "curvature κ = vθ/vx (1/m)" if curv else "vθ (rad/s)"
    for k in range(3):
        axes[0, k].set_title(f"mean {names[k]} per {d0:g} m")
        axes[1, k].set_title(f"SD {names[k]} per {d0:g} m")
        axes[1, k].set_xlabel(xl)
    axes[0, 0].legend(frameon=False, fontsize=6)
    return fig


def plot_heldout_nees(res):
    """The held-out legs' average NEES per unit and model (log scale; a unit with a leg without a
    valid Σ at the top, ×), with the value 3 of a consistent covariance."""
    s = res.scores
    fig = _figure(5.0, 2.6)
    ax = fig.subplots()
    if s is None or s.empty:
        return fig
    units = list(dict.fromkeys(s["unit"]))
    x = np.arange(len(units))
    top = 1.0
    many = len(units) > MAX_TICKS
    for k, (name, colour) in enumerate((("quadratic", "#ff7f0e"), ("physical", "#1f77b4"))):
        sub = s[s["model"] == name]
        if sub.empty:
            continue
        vals = _unit_anees(sub, units)
        finite = np.isfinite(vals)
        top = max(top, float(np.nanmax(vals[finite])) if finite.any() else top)
        ax.plot(x[finite] + (k - 0.5) * 0.2, vals[finite], "o", color=colour, label=name, ms=2.5 if many else 5)
        ax.plot(x[~finite] + (k - 0.5) * 0.2, np.full((~finite).sum(), top * 3), "x", color=colour, ms=4 if many else 7)
    ax.axhline(3.0, color="k", lw=0.8, ls="--")
    ax.set_yscale("log")
    _unit_axis(ax, units, ["" for _ in units])
    ax.set_ylabel("average NEES of the held-out legs")
    ax.legend(frameon=False, fontsize=7)
    return fig


def _unit_anees(rows, units) -> np.ndarray:
    """Per unit, the mean NEES of its held-out legs; inf where a leg has no valid Σ."""
    from ..studies.heldout import leg_nees

    e = leg_nees(rows)
    u = rows["unit"].to_numpy()
    return np.array([float(np.mean(e[u == k])) if np.all(np.isfinite(e[u == k])) else math.inf for k in units])


# --- the page -------------------------------------------------------------------------------------

_CSS = """
body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;max-width:1050px;margin:1.5em auto;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}td,th{border:1px solid #ccc;padding:.2em .5em;text-align:right}
th{background:#f2f2f2}td.l,th.l{text-align:left}pre{background:#f7f7f7;border:1px solid #ddd;padding:.6em;overflow-x:auto;font-size:.8em}
.summary{background:#eef6ee;border:1px solid #9c9;padding:.6em;font-family:monospace;font-size:.85em}
img{max-width:100%;height:auto}li{margin:.2em 0}.note{color:#555;font-size:.9em}
"""


def _e(text) -> str:
    return html.escape(str(text))


def _table(header: list[str], rows: list[list], left: int = 1) -> str:
    th = "".join(f'<th class="l">{_e(h)}</th>' if i < left else f"<th>{_e(h)}</th>" for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td class="l">{_e(v)}</td>' if i < left else f"<td>{_e(v)}</td>" for i, v in enumerate(r))
                   + "</tr>" for r in rows)  # fmt: skip
    return f"<table><tr>{th}</tr>{body}</table>"


def _img(uri: str, alt: str) -> str:
    return f'<p><img alt="{_e(alt)}" src="{uri}"></p>'


def _figure_names(res) -> list[str]:
    """The report's figures for this result (each name its image's alt text), the costliest first: the
    order :func:`figure_uris` hands them to its workers."""
    names = ["calibration_map"]
    if res.groups:
        names += ["calibration_ellipses", "calibration_fits"]
    if len(res.folds):
        names.append("calibration_folds")
    if res.scores is not None:
        names.append("calibration_nees")
    if len(res.heldout):
        names.append("calibration_before_after")
    return names


def report_figures(res, jobs: int | None = 1) -> dict[str, str]:
    """The report's figures of a result as PNG data URIs (name → URI), in ``jobs`` worker processes."""
    plots = {"calibration_map": plot_runs_map, "calibration_ellipses": plot_group_ellipses, "calibration_fits": plot_model_fits,
             "calibration_folds": plot_fold_estimates, "calibration_nees": plot_heldout_nees,
             "calibration_before_after": plot_before_after}  # fmt: skip
    return figure_uris(lambda name: plots[name](res), _figure_names(res), jobs, style=style)


def _num(v, fmt: str = ".4g") -> str:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "—" if not math.isfinite(v) else format(v, fmt)


def _details(summary: str, body: str, open_: bool = False) -> str:
    return f"<details{' open' if open_ else ''}><summary>{_e(summary)}</summary>{body}</details>"


def _odometry_notes(res) -> str:
    """Each sentence about the odometry once, with the sessions it applies to (folded when many)."""
    notes: dict[str, list[str]] = {}
    for sess, ch in res.cl.odometry.items():
        notes.setdefault(ch.why, []).append(str(sess))
    n_all = len(res.cl.odometry)
    out = []
    for why, names in notes.items():
        if len(notes) == 1 and n_all > 1:
            where = f"all {n_all} sessions"
        elif len(names) == 1:
            where = names[0]
        else:
            where = f"{len(names)} sessions"
        line = f"Odometry calibrated ({_e(where)}): {_e(why)}."
        if len(names) > 1:
            line += _details("the sessions", "<p>" + _e(", ".join(names)) + "</p>")
        out.append(f"<p>{line}</p>")
    return "\n".join(out)


def _systematic_section(res) -> str:
    cal = res.calibration
    c = cal.correction
    inf = res.inference.set_index("parameter")
    rows = []
    labels = {"scale": ("scale σ", 1, ".6g"), "heading_per_m": ("heading drift κ (mrad/m)", 1e3, "+.4g"),
              "heading_scale": ("heading scale ψ", 1, ".6g")}  # fmt: skip
    from ..models.kinematics import PARAMETERS

    for k, name in enumerate(PARAMETERS):
        lab, f, fmt = labels[name]
        r = inf.loc[name]
        if cal.free[k]:
            ci = f"{_num(r['lo'] * f, fmt)} … {_num(r['hi'] * f, fmt)}" if math.isfinite(r["lo"]) else f"— ({len(res.units)} {res.unit}s)"
            rows.append([lab, _num(getattr(c, name) * f, fmt), _num(r["se"] * f, ".2g"), _num(r["dof"], ".1f"), ci,
                         _num(r["se_cr1"] * f, ".2g"), _num(r["se_jackknife"] * f, ".2g")])  # fmt: skip
        elif name == "heading_per_m" and res.wheel_choice is not None and len(res.wheel_choice.candidates) > 1:
            rows.append([lab, "0 (not written)", "—", "—", "not supported held out (below)", "—", "—"])
        else:
            rows.append([lab, _num(getattr(c, name) * f, fmt), "fixed", "—", "not determined by the motion", "—", "—"])
    out = [f"<p>Fitted to {cal.n_legs} legs by re-integrating each leg's odometry with (K1)–(K2) "
           f"(<code>jou_lib.models.kinematics</code>), {cal.n_clusters} {res.unit}s as the independent units. The standard errors "
           "are CR2 (small-sample cluster-robust, Bell &amp; McCaffrey) with Bell–McCaffrey degrees of freedom for the t interval; "
           "CR1 (the large-sample sandwich, too small with few units) and the cluster jackknife beside them. With fewer than 3 "
           "units no standard error or interval is given.</p>",
           _table(["parameter", "estimate", "SE (CR2)", "dof", "95 % interval", "SE (CR1)", "SE (jackknife)"], rows)]  # fmt: skip
    if res.wheel_choice is not None and len(res.wheel_choice.candidates) > 1:
        out.append(f"<p><b>The wheel model</b>: {_e(res.wheel_choice.reason)}. Each {res.unit} held out, (σ, ψ) and (σ, κ, ψ) fitted "
                   "to the others (their own weights) and every held-out leg scored by eᵀQ⁻¹e/d (Q: the training units' per-metre "
                   "covariance); κ — unequal left and right radius multipliers — is written only when the paired difference has "
                   "a 95 % interval above 0.</p>")  # fmt: skip
        pu = res.wheel_choice.per_unit
        if pu is not None and len(pu):
            rows = [[r.unit, r.legs, f"{r.loss_sigma_psi:.3g}", f"{r.loss_sigma_kappa_psi:.3g}"] for r in pu.itertuples()]
            out.append(_details(f"the held-out loss per {res.unit} ({len(pu)})",
                                _table([res.unit, "legs", "without κ", "with κ"], rows), open_=len(pu) <= MAX_TICKS))  # fmt: skip
    if res.multipliers:
        out.append(_table(["diff_drive_controller parameter", "value"], [[k, f"{v:.6g}"] for k, v in res.multipliers.items()]))
        out.append(f'<p class="note">Track width {res.track_width:g} m ({_e(res.track_source)}).</p>')
    out.append(f"<p>RMS of the legs' errors with the nominal → corrected odometry (the legs it was fitted on): "
               f"e_x {cal.rms_before[0] * _MM:.2f} → {cal.rms_after[0] * _MM:.2f} mm, e_y {cal.rms_before[1] * _MM:.2f} → "
               f"{cal.rms_after[1] * _MM:.2f} mm, e_θ {cal.rms_before[2] * _MM:.2f} → {cal.rms_after[2] * _MM:.2f} mrad.</p>")  # fmt: skip
    return "\n".join(out)


def _heldout_section(res) -> str:
    if res.systematic is None:
        return "<p>One unit only: no held-out comparison (see below).</p>"
    s = res.systematic
    units = int(s["units"].iat[0])
    rows = []
    for r in s.itertuples():
        f = _MM
        u = "mrad" if r.component == "theta" else "mm"
        ci = f"{r.lo:.2f} … {r.hi:.2f}" if math.isfinite(r.lo) else "— (fewer than 3 units)"
        at_floor = " (at the noise floor: a lower bound)" if r.after <= 1.2 * r.floor else ""
        loo = f"{r.loo_lo:.2f} … {r.loo_hi:.2f}" if math.isfinite(getattr(r, "loo_lo", math.nan)) else "—"
        rows.append([r.component, f"{r.before * f:.3f} {u}", f"{r.after * f:.3f} {u}",
                     f"{r.floor * f:.3f} {u} ({getattr(r, 'floor_independent', math.nan) * f:.3f})",
                     f"×{r.factor:.2f}{at_floor}", ci, loo])  # fmt: skip
    k = len(res.folds)
    how = "each held out in turn (leave one out)" if k == units else f"in {k} folds of units, each held out once"
    bodies = getattr(res, "bodies", None)
    body = ""
    if bodies is not None and len(bodies):  # where the held-out legs' body in base_link came from
        from ..studies.fold_bodies import body_line

        line = body_line(bodies, res.unit)
        body = f"<p>{_e(line[0].upper() + line[1:])}.</p>"
    return (f"<p>{units} {res.unit}s, {how}: the correction fitted on the others and applied to the held-out legs "
            f"({int(s['legs'].iat[0])} legs in {int(s['classes'].iat[0])} classes). The systematic error is the RMS over the legs "
            f"of their class's mean error (what a correction can remove); the noise floor is what zero-mean legs would show, the "
            f"legs of one {res.unit} correlated (in brackets: as if every leg were independent, smaller); the interval is the "
            f"percentile interval of a bootstrap over the {res.unit}s, the range the factor with each {res.unit} left out.</p>"
            + body + _table(["component", "nominal", "corrected", "noise floor (independent)", "factor", "95 % interval",
                             f"one {res.unit} left out"], rows)
            + _verdicts(s, res.unit) + _per_unit_tables(res))  # fmt: skip


def _per_unit_tables(res) -> str:
    """Before → after per session (a summary), per held-out unit and per class (folded when many)."""
    from ..studies.calibration import class_label
    from ..studies.wheel_choice import worse_after

    out = []
    def rows_of(tab, key, label=str):
        return [[label(r[key]), int(r["legs"]), f"{r['before_theta'] * _MM:.2f} → {r['after_theta'] * _MM:.2f}" + (" worse" if r["worse_theta"] else ""),
                 f"{r['before_position'] * _MM:.2f} → {r['after_position'] * _MM:.2f}" + (" worse" if r["worse_position"] else "")]
                for _, r in tab.iterrows()]  # fmt: skip

    head = ["heading (mrad)", "position (mm)"]
    if res.heldout["session"].nunique() > 1:
        ps = worse_after(res.heldout, "session")
        out.append("<p>Per session (its held-out legs; the systematic error nominal → corrected):</p>"
                   + _table(["session", "legs"] + head, rows_of(ps, "session")))  # fmt: skip
    if res.per_unit is not None:
        n = len(res.per_unit)
        bad = int((res.per_unit["worse_theta"] | res.per_unit["worse_position"]).sum())
        out.append(_details(f"per held-out {res.unit} ({n}; {bad} made worse in heading or position)",
                            _table([res.unit, "legs"] + head, rows_of(res.per_unit, "unit")), open_=n <= MAX_TICKS))  # fmt: skip
    if res.per_class is not None:
        out.append(_details(f"per class of held-out legs ({len(res.per_class)})",
                            _table(["class", "legs"] + head, rows_of(res.per_class, "class", class_label)), open_=True))  # fmt: skip
    return "\n".join(out)


def _verdicts(s, unit: str) -> str:
    """What the held-out table shows, component by component, in words: shrunk, or not shown to, and why."""
    out = []
    for r in s.itertuples():
        name = {"x": "along-track", "y": "lateral", "theta": "heading", "position": "position"}[r.component]
        if not math.isfinite(r.lo):
            out.append(f"The {name} error: no interval with fewer than 3 {unit}s (factor ×{r.factor:.2f}, not tested).")
        elif r.lo > 1:
            out.append(f"The {name} error shrinks (×{r.factor:.2f}, interval above 1).")
        elif r.before <= 1.5 * r.floor:
            out.append(f"The {name} error is not shown to shrink: before the correction it was already within 1.5× its noise "
                       "floor, so there was little systematic error to remove.")  # fmt: skip
        else:
            out.append(f"The {name} error is not shown to shrink (its interval over {int(r.units)} {unit}s holds 1): what "
                       f"remains is {r.after / r.floor:.1f}× its noise floor — a systematic error the wheel model (a scale, a "
                       "heading drift per metre, a heading scale) does not describe, such as a body offset or a lever arm, or "
                       f"one that differs from {unit} to {unit} (the folds' estimates above); these recordings do not tell "
                       "which.")  # fmt: skip
    return "<ul>" + "".join(f"<li>{_e(x)}</li>" for x in out) + "</ul>"


def _models_section(res) -> str:
    out = []
    phys = res.models.get("physical")
    if phys is not None:
        rows = []
        for k, v in phys.estimate.items():
            se = phys.stderr.get(k, math.nan)
            lo, hi = phys.interval(k) if k in phys.stderr else (math.nan, math.nan)
            rows.append([k, _num(v), _num(se, ".2g"), f"{_num(lo)} … {_num(hi)}"])
        out.append("<p>The physical model (lever arm, scale, drift, per-metre noise; <code>jou_lib.models.physical</code>) "
                   "fitted to the corrected legs' groups, with its standard errors and normal 95 % intervals"
                   + (" (inflated by √(χ²/dof): the model does not explain the groups within their sampling error)"
                      if phys.inflated_mean or phys.inflated_cov else "") + ":</p>")  # fmt: skip
        out.append(_table(["parameter", "estimate", "SE", "95 % interval"], rows))
    q = res.models.get("quadratic")
    if q is not None:
        out.append(f"<p>The quadratic model in {'the curvature κ = vθ/vx' if res.variable == 'curvature' else 'vθ'}, "
                   f"sides: {', '.join(q.sides)} (eqs. 4.57–4.67).</p>")  # fmt: skip
    for m, why in res.why.items():
        out.append(f"<p class='note'>{_e(m)}: {_e(why)}</p>")
    return "\n".join(out)


def _nees_section(res) -> str:
    if res.nees is None:
        return "<p>No held-out comparison of the models.</p>"
    rows = []
    for r in res.nees.itertuples():
        ci = f"{r.lo:.2f} … {r.hi:.2f}" if math.isfinite(r.lo) else "—"
        det = getattr(r, "detectable", math.nan)
        det = "none (∞)" if det == math.inf else _num(det, ".3g")
        rows.append([r.model, int(r.n), int(r.trials), f"{int(r.failed)} ({int(r.failed_trials)} units)", _num(r.anees, ".3g"), ci,
                     _num(r.p_holm, ".2g"), det, r.verdict])  # fmt: skip
    cmp = res.comparison
    txt = ""
    if "difference" in cmp:
        test = (f"95 % interval {cmp['lo']:+.3g} … {cmp['hi']:+.3g}, p = {cmp['p']:.2g}" if math.isfinite(cmp["lo"]) else
                "no interval or test with fewer than 3 units")  # fmt: skip
        txt = (f"<p>Paired log score (physical − quadratic) over the {cmp['legs']} held-out legs where both have a valid Σ: "
               f"{cmp['difference']:+.3g} per leg, {test} ({cmp['clusters']} {res.unit}s as the clusters).</p>")  # fmt: skip
    chosen = f"<p><b>Written as MODEL.yaml: the {res.chosen} model</b> (a model with a valid Σ on every held-out leg over one without; of two, the higher held-out log score).</p>" if res.chosen else ""
    if getattr(res, "refused", ""):
        chosen = f"<p><b>No MODEL.yaml written</b>: {_e(res.refused)}.</p>"
    return ("<p>Each fold's models (fitted to the other units' legs, corrected by the fold's own correction) predict the "
            "held-out legs of the setup's groups: NEES rᵀΣ⁻¹r of r = e − µ at the leg's velocity and length; a leg where a model has no "
            "valid Σ is a failure of that model. The mean NEES is tested against 3 with the unit as the independent unit "
            "(CR2, t with Bell–McCaffrey degrees of freedom), Holm-adjusted over the models. 'rejectable above': the smallest "
            "ANEES these units could reject at their spread; where none could, the verdict is 'untestable here', not "
            "'not rejected'.</p>"
            + _table(["model", "legs", "units", "no valid Σ", "ANEES", "95 % interval", "p (Holm)", "rejectable above", "verdict"], rows)
            + txt + chosen)  # fmt: skip


def _offsets_section(res) -> str:
    b = res.cl.bags
    rows = []
    for r in b.itertuples():
        if r.clock in ("auto", "session latency"):  # estimated: per bag, or one latency per session
            clock = f"{r.clock_offset_s:+.4f} s ± {r.clock_precision_s * 1e3:.1f} ms"
            rate = f"{r.clock_ppm:+.0f} ± {r.clock_ppm_sd:.0f} ppm" if math.isfinite(r.clock_ppm_sd) else f"{r.clock_ppm:+.0f} ppm"
        elif r.clock == "setup":
            clock, rate = f"{r.clock_offset_s:+.4f} s (the setup's)", f"rate {r.clock_rate:g}"
        else:
            clock, rate = r.clock, ""
        if r.body == "auto":
            def comp(v, sd, f, u):
                return f"{v * f:+.1f} ± {sd * f:.1f} {u}" if math.isfinite(sd) else f"{v * f:+.1f} {u} (undetermined)"
            body = ", ".join([comp(r.body_x, r.body_sd_x, _MM, "mm"), comp(r.body_y, r.body_sd_y, _MM, "mm"),
                              comp(r.body_yaw, r.body_sd_yaw, 180 / math.pi, "°")])  # fmt: skip
        elif r.body == "auto (point)":  # a position reference's antenna or prism: no yaw
            body = f"point {r.body_x * _MM:+.1f} ± {r.body_sd_x * _MM:.1f} mm, {r.body_y * _MM:+.1f} ± {r.body_sd_y * _MM:.1f} mm"
        elif r.body == "setup":
            body = f"{r.body_x * _MM:+.1f} mm, {r.body_y * _MM:+.1f} mm, {math.degrees(r.body_yaw):+.2f}° (the setup's)"
        else:
            body = r.body
        rows.append([f"{r.session}: {r.bag}" if b["session"].nunique() > 1 else r.bag, int(r.legs), clock, rate, body])
    table = _table(["bag", "legs", "clock offset", "rate", "body in base_link (x, y, yaw)"], rows)
    return ("<p>The reference's clock offset per bag (at its first stamp; ± its jackknife precision) and rate, and the tracked "
            "body's pose in base_link (± its jackknife precision; a component the bag's motion does not determine is said). "
            "These hold by construction only as well as the motion fixes them: the calibration's position errors depend on "
            "the body offset through 2 sin(|Δθ|/2)·|δ| per leg.</p>"
            + _details(f"per bag ({len(rows)})", table, open_=len(rows) <= MAX_TICKS))  # fmt: skip


def _closing_sections(res, writer: str) -> list[str]:
    """The report's last parts, a wheel or a car calibration's: what the data cannot tell, the notes of the
    extraction and the fits (folded), and who wrote the page (``writer``: the workflow's module)."""
    parts = ["<h2>What the data cannot tell</h2>",
             "<ul>" + "".join(f"<li>{_e(x)}</li>" for x in res.limitations) + "</ul>" if res.limitations else "<p>Nothing flagged.</p>"]
    if res.notes or res.cl.notes:
        parts.append("<details><summary>Notes of the extraction and the fits</summary><ul>"
                     + "".join(f"<li>{_e(x)}</li>" for x in list(res.notes) + list(res.cl.notes)) + "</ul></details>")  # fmt: skip
    parts.append(f"<p class='note'>Written by jou calibrate ({writer}); every number above was computed from "
                 "the recordings given.</p></body></html>")
    return parts


def calibration_html(res, texts: dict, summary: str, *, figures: bool = True, reimport: str | None = None,
                     jobs: int | None = 1) -> str:  # fmt: skip
    """The report page (module docstring) as one HTML string; ``jobs``: worker processes drawing its figures
    (:func:`report_figures`; None: every CPU), the same page whatever their number."""
    uris = report_figures(res, jobs) if figures else {}
    setups = ", ".join(sorted({s.name for s in res.cl.setups.values()}))
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>jou calibrate: {_e(setups)}</title>"
             f"<style>{_CSS}</style></head><body>",
             f"<h1>jou calibrate: {_e(setups)}</h1>",
             f"<p class='summary'>{_e(summary)}</p>",
             _odometry_notes(res)]
    parts.append("<h2>The parameters to paste</h2>")
    for name in sorted(texts):
        parts.append(f"<p><code>{_e(name)}</code></p><pre>{_e(texts[name])}</pre>")
    if reimport:
        w = res.wheels
        parts.append(f"<p>The odometry was integrated from wheel ticks by <code>{_e(w.get('imported_by'))}</code>: import them again "
                     f"with the corrected wheels (radii {w['radii'][0]:.6f} / {w['radii'][1]:.6f} m, track {w['track']:.6f} m):</p>"
                     f"<pre>{_e(reimport)}</pre>")  # fmt: skip
    parts.append("<h2>The systematic calibration</h2>")
    parts.append(_systematic_section(res))
    if "calibration_folds" in uris:
        parts.append(_img(uris["calibration_folds"], "calibration_folds"))
    parts.append("<h2>Does the correction work? Held out, before and after</h2>")
    parts.append(_heldout_section(res))
    if "calibration_before_after" in uris:
        parts.append(_img(uris["calibration_before_after"], "calibration_before_after"))
    parts.append("<h2>The runs and legs</h2>")
    n_bags = len(res.cl.paths)
    parts.append(f"<p>{len(res.cl.legs)} legs of {n_bags} bag(s); legs in a velocity group filled, outside (turning on the spot, "
                 f"outside the bins) open{'; the first ' + str(MAX_PANELS) + ' bags shown' if n_bags > MAX_PANELS else ''}.</p>")  # fmt: skip
    if "calibration_map" in uris:
        parts.append(_img(uris["calibration_map"], "calibration_map"))
    parts.append("<h2>The noise model after the correction</h2>")
    if res.groups:
        rows = [[f"{g.trajectory}", f"{g.vx:+.3f}", f"{g.vtheta:+.3f}", g.n, g.n_outliers, f"{g.e_x * _MM:+.2f}", f"{g.e_y * _MM:+.2f}",
                 f"{g.e_theta * _MM:+.2f}", f"{math.sqrt(g.c_xx) * _MM:.2f}", f"{math.sqrt(g.c_yy) * _MM:.2f}",
                 f"{math.sqrt(g.c_thetatheta) * _MM:.2f}"] for g in res.groups]  # fmt: skip
        parts.append(f"<p>The corrected legs' groups, per {res.groups[0].d0:g} m leg (mm, mrad):</p>")
        parts.append(_table(["group", "vx", "vθ", "n", "outliers", "mean e_x", "mean e_y", "mean e_θ", "SD e_x", "SD e_y", "SD e_θ"], rows))
        if "calibration_ellipses" in uris:
            parts.append(_img(uris["calibration_ellipses"], "calibration_ellipses"))
            parts.append(_img(uris["calibration_fits"], "calibration_fits"))
    parts.append(_models_section(res))
    parts.append("<h2>The models held out</h2>")
    parts.append(_nees_section(res))
    if "calibration_nees" in uris:
        parts.append(_img(uris["calibration_nees"], "calibration_nees"))
    parts.append("<h2>Clock and body offsets found</h2>")
    parts.append(_offsets_section(res))
    parts += _closing_sections(res, "jou_lib.workflows.calibrate")
    return "\n".join(parts) + "\n"
