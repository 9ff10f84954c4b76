"""The report of ``jou calibrate`` for a car-like robot (:mod:`jou_lib.workflows.car_calibrate`): one
self-contained HTML page — the parameters to paste, the bicycle model's estimates with their intervals,
the held-out systematic error before and after, what the data cannot tell — and its figure."""

from __future__ import annotations

import numpy as np

from .calibration import _CSS, _e, _img, _models_section, _nees_section, _num, _table, _closing_sections
from .core import style

__all__ = ["car_calibration_html", "plot_car_heldout"]

_MM = 1e3


def plot_car_heldout(res, ax=None):
    """Each held-out leg's heading error (mrad) with the nominal and the corrected odometry against
    its curvature (the reference's heading change per metre, rad/m): a steering offset shifts every
    leg, a wrong steering factor tilts the line."""
    if ax is None:
        from matplotlib.figure import Figure

        ax = Figure(figsize=(6.0, 3.2), layout="constrained").subplots()
    h = res.heldout
    legs = res.cl.legs.reset_index(drop=True)
    key = dict(zip(zip(legs["session"].astype(str), legs["bag"].astype(str), legs["leg"]), range(len(legs))))
    idx = np.array([key[(str(s), str(b), lg)] for s, b, lg in zip(h["session"], h["bag"], h["leg"])], dtype=int)
    with np.errstate(divide="ignore", invalid="ignore"):
        curv = (legs["vtheta_ref"] / legs["vx_ref"]).to_numpy(float)[idx]
    ax.plot(curv, h["before_theta"] * _MM, "o", ms=3, mfc="none", label="nominal")
    ax.plot(curv, h["after_theta"] * _MM, "o", ms=3, label="corrected (held out)")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("curvature of the leg (rad/m)")
    ax.set_ylabel("heading error per leg (mrad)")
    ax.legend(fontsize="small")
    return ax


def _estimates_table(res) -> str:
    rows = []
    for r in res.inference.itertuples():
        f, u = {"steering_offset": (1e3, "mrad"), "slip": (1e3, "mrad per m/s²")}.get(r.parameter, (1.0, ""))
        rows.append([r.parameter, _num(r.estimate * f, ".6g"), u, _num(r.se * f), f"[{_num(r.lo * f, '.6g')}, {_num(r.hi * f, '.6g')}]",
                     _num(r.dof, ".3g"), _num(r.se_cr1 * f), _num(r.se_jackknife * f), r.method])  # fmt: skip
    return _table(["parameter", "estimate", "unit", "SE", "95 % interval", "dof", "SE CR1", "SE jackknife", "method"], rows)


def _systematic_table(res) -> str:
    if res.systematic is None:
        return "<p>No held-out comparison (one unit).</p>"
    rows = []
    for r in res.systematic.itertuples():
        f, u = (_MM, "mrad") if r.component == "theta" else (_MM, "mm")
        rows.append([r.component, f"{r.before * f:.3f}", f"{r.after * f:.3f}", f"{r.floor * f:.3f}", u, f"{r.factor:.3g}",
                     f"[{_num(r.lo, '.3g')}, {_num(r.hi, '.3g')}]"])  # fmt: skip
    return (f"<p>Each {_e(res.unit)} held out in turn, the bicycle model fitted to the others and applied to it: the RMS over the "
            "held-out legs of their class mean error, with the nominal and the corrected odometry, beside its noise floor; the "
            "factor nominal/corrected with a cluster bootstrap's 95 % interval.</p>"
            + _table(["component", "nominal", "corrected", "noise floor", "unit", "factor", "95 % interval"], rows))  # fmt: skip


def car_calibration_html(res, texts: dict, summary: str, *, figures: bool = True) -> str:
    """The report page (module docstring) as one HTML string."""
    setups = ", ".join(sorted({s.name for s in res.cl.setups.values()}))
    k = res.kinematics
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>jou calibrate: {_e(setups)}</title>"
             f"<style>{_CSS}</style></head><body>", f"<h1>jou calibrate: {_e(setups)} (car-like)</h1>",
             f"<p class='summary'>{_e(summary)}</p>",
             f"<p>The odometry is a bicycle model's (wheelbase {k['wheelbase']:g} m, fixed: beside the steering scale a "
             "wheelbase is not identifiable from these data, and a wrong one is corrected as the steering factor): its speed "
             "scale, steering scale and steering offset are fitted to every leg by re-integrating the odometry, and the slip "
             "(the rear axle's sideslip per unit lateral acceleration) where the legs turn at speed. A differential drive's "
             "multipliers are not written: a car is steered by its road-wheel angle, not by a difference of wheel speeds.</p>",
             "<h2>The parameters to paste</h2>"]  # fmt: skip
    for name in sorted(texts):
        parts.append(f"<p><code>{_e(name)}</code></p><pre>{_e(texts[name])}</pre>")
    parts += ["<h2>The bicycle model's estimates</h2>", _estimates_table(res),
              "<h2>Does the correction work? Held out, before and after</h2>", _systematic_table(res)]
    if figures and len(res.heldout):
        with style():
            parts.append(_img(plot_car_heldout(res).figure, "car_calibration_heldout"))
    parts += ["<h2>The noise model of the corrected odometry</h2>", _models_section(res), _nees_section(res)]
    parts += _closing_sections(res, "jou_lib.workflows.car_calibrate")
    return "\n".join(parts) + "\n"

