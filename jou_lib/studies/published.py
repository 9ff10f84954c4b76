"""The thesis's published numbers (``data/thesis/``) and their check against a refit.

The published statistics and coefficients are rounded as printed. Their printed precision is
read from the files' own text (a value written ``10.540e-6`` is known to ±0.0005e-6), so every
comparison carries an exact rounding bound:

* coefficients are linear in the inputs, ``X = A⁺B``: ``|δX| ≤ |A⁺| h_B`` (+ the printed
  coefficient's own half unit);
* the square root of a residual is the norm of a projection of the inputs, hence 1-Lipschitz:
  ``|√r(B') − √r(B)| ≤ ‖h_B‖₂`` (+ the printed residual's own half unit).

A difference beyond its bound cannot come from rounding; :func:`diagnose` then weighs the
other explanations with the evidence the numbers give.
"""

from __future__ import annotations

import csv
import math
import os
from decimal import Decimal
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from ..errors import JouError
from ..models.quadratic import COMPONENTS, SIDES, coefficient_rounding_bound, design_matrix, fit_model
from ..models.quadratic import inputs_reproducing_fit, side_of
from ..io.formats import read_model
from ..core.statistics import COV_KEYS, GroupStats
from ..io.formats import read_stats

__all__ = [
    "DATA_DIR",
    "PUBLISHED_STATISTICS",
    "PUBLISHED_MODEL",
    "half_unit",
    "stats_half_units",
    "model_half_units",
    "compare_fit",
    "diagnose",
    "describe_diagnosis",
    "COMPONENT_NAMES",
]

#: The project's data folder (``data/`` beside the package).
DATA_DIR = Path(__file__).resolve().parents[2] / "data"
PUBLISHED_STATISTICS = DATA_DIR / "thesis" / "published_statistics.csv"
PUBLISHED_MODEL = DATA_DIR / "thesis" / "published_model.yaml"
TERMS = ("a", "b", "c")


def half_unit(text: str) -> float:
    """Half a unit of the last printed digit of a number written as text.

    >>> half_unit("0.0484"), half_unit("10.540e-6")
    (5e-05, 5e-10)
    """
    d = Decimal(str(text).strip())
    return 0.5 * 10.0 ** d.as_tuple().exponent


def _key(g: GroupStats) -> tuple:
    return (g.trajectory, g.vx, g.vtheta, g.imu_ok)


def stats_half_units(path: str | os.PathLike = PUBLISHED_STATISTICS) -> dict[tuple, np.ndarray]:
    """Rounding half-units of the nine components of every group of a STATS.csv, from its text.

    Keys are (trajectory, vx, vtheta, imu_ok); values have the order of :data:`COMPONENTS`.
    """
    groups = read_stats(path)  # validates the file first
    lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")]
    out = {}
    for g, rec in zip(groups, csv.DictReader(lines), strict=True):
        out[_key(g)] = np.array([half_unit(rec[c]) for c in COMPONENTS])
    return out


def model_half_units(path: str | os.PathLike = PUBLISHED_MODEL) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Rounding half-units of a MODEL.yaml's printed coefficients (3 × 9) and residuals (9,)."""
    try:
        root = yaml.compose(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise JouError(str(path), f"cannot read YAML: {err}") from None

    def child(node, key):
        for k, v in node.value:
            if k.value == key:
                return v
        raise JouError(f"{path}: {key}", "missing")

    out = {}
    for side in SIDES:
        sec = child(root, side)
        coef, res = child(sec, "coefficients"), child(sec, "residuals")
        hc = np.array([[half_unit(x.value) for x in child(coef, k).value] for k in COMPONENTS]).T
        hr = np.array([half_unit(child(res, k).value) for k in COMPONENTS])
        out[side] = (hc, hr)
    return out


def _side_inputs(groups: list[GroupStats], side: str) -> list[GroupStats]:
    return [g for g in groups if g.imu_ok and side_of(g.vx) == side]


def compare_fit(
    stats_path: str | os.PathLike = PUBLISHED_STATISTICS, model_path: str | os.PathLike = PUBLISHED_MODEL
) -> pd.DataFrame:
    """Refit the published statistics and compare every coefficient and residual with the published ones.

    Returns
    -------
    DataFrame
        One row per (side, component, term) with term in a, b, c, residual: ``published``,
        ``refit``, ``difference``, ``bound`` (the largest difference rounding can explain) and
        ``explained`` (|difference| ≤ bound).
    """
    groups = read_stats(stats_path)
    h_in = stats_half_units(stats_path)
    h_pub = model_half_units(model_path)
    pub = read_model(model_path)
    refit = fit_model(groups, source=str(stats_path))
    rows = []
    for side in SIDES:
        used = _side_inputs(groups, side)
        v = np.array([g.vtheta for g in used])
        H = np.array([h_in[_key(g)] for g in used])  # (N, 9)
        bound_X = coefficient_rounding_bound(v, H) + h_pub[side][0]
        f_pub, f_new = getattr(pub, side), getattr(refit, side)
        for i, comp in enumerate(COMPONENTS):
            for t, term in enumerate(TERMS):
                P, R = f_pub.coefficients[t, i], f_new.coefficients[t, i]
                rows.append((side, comp, term, P, R, R - P, bound_X[t, i]))
            # residual: bound through √r (1-Lipschitz in the inputs), widened by the printed rounding
            r_pub, r_new, hr = f_pub.residuals[i], f_new.residuals[i], h_pub[side][1][i]
            s_lo = math.sqrt(max(r_new, 0.0)) - np.linalg.norm(H[:, i])
            s_hi = math.sqrt(max(r_new, 0.0)) + np.linalg.norm(H[:, i])
            lo, hi = max(s_lo, 0.0) ** 2 - hr, s_hi**2 + hr
            rows.append((side, comp, "residual", r_pub, r_new, r_new - r_pub, max(r_new - lo, hi - r_new)))
    df = pd.DataFrame(rows, columns=["side", "component", "term", "published", "refit", "difference", "bound"])
    df["explained"] = df["difference"].abs() <= df["bound"]
    return df


def diagnose(
    stats_path: str | os.PathLike = PUBLISHED_STATISTICS, model_path: str | os.PathLike = PUBLISHED_MODEL
) -> pd.DataFrame:
    """For each component whose published fit rounding cannot explain: the most likely cause, with evidence.

    Evidence weighed, per (side, component):

    * *residual agrees* — the published residual is within rounding of the refit's. A different
      input would in general change the residual too; one coefficient off with the residual and
      the other coefficients right points to a **misprint of that coefficient** (and a sign
      misprint when its negative agrees with the refit).
    * *implied inputs* — with four groups, the inputs that reproduce the published coefficients
      *and* residual exactly are unique up to one sign (:func:`jou_lib.models.quadratic.inputs_reproducing_fit`).
      When the residual disagrees, the implied inputs show which printed statistic the fit
      cannot have used: a **different input** (a misprinted statistic, or another data set).

    Returns
    -------
    DataFrame
        Columns side, component, terms_off, residual_agrees, cause, evidence.
    """
    cmp = compare_fit(stats_path, model_path)
    groups = read_stats(stats_path)
    h_in = stats_half_units(stats_path)
    h_pub = model_half_units(model_path)
    pub = read_model(model_path)
    out = []
    for (side, comp), sub in cmp.groupby(["side", "component"], sort=False):
        off = sub[~sub["explained"]]
        if off.empty:
            continue
        i = COMPONENTS.index(comp)
        res_row = sub[sub["term"] == "residual"].iloc[0]
        residual_agrees = bool(res_row["explained"])
        terms_off = [t for t in off["term"] if t != "residual"]
        used = _side_inputs(groups, side)
        v = np.array([g.vtheta for g in used])
        y = np.array([g.b_row[i] for g in used])
        fmt = _formatter(comp)
        if residual_agrees and len(terms_off) == 1:
            t = terms_off[0]
            r = sub[sub["term"] == t].iloc[0]
            sign = abs(r["refit"] + r["published"]) <= r["bound"]
            cause = "sign misprint of the published coefficient" if sign else "misprint of the published coefficient"
            evidence = (
                f"{t}_{comp} printed {fmt(r['published'])}, refit {fmt(r['refit'])} (rounding explains ±{fmt(r['bound'])}); "
                f"the other two coefficients and the residual ({_sci(res_row['published'])} printed, "
                f"{_sci(res_row['refit'])} refit) agree within rounding, so the inputs were the printed ones"
            )
        else:
            f_pub = getattr(pub, side)
            cands = inputs_reproducing_fit(v, f_pub.coefficients[:, i], f_pub.residuals[i])
            implied = cands[np.argmin(np.abs(cands - y).sum(axis=1))]
            # how far the implied inputs are uncertain: published coefficient rounding through A,
            # plus the residual's rounding through its unit normal, plus the printed input's rounding
            A = design_matrix(v)
            n = np.abs(np.linalg.svd(A.T)[2][-1])
            r = max(f_pub.residuals[i], 1e-300)
            tol = np.abs(A) @ h_pub[side][0][:, i] + n * h_pub[side][1][i] / (2 * math.sqrt(r))
            tol = tol + np.array([h_in[_key(g)][i] for g in used])
            changed = [
                f"vθ = {g.vtheta:+.1f} ({g.source.replace('thesis ', '')}): printed {fmt(y[j])}, the fit used {fmt(implied[j])}"
                for j, g in enumerate(used)
                if abs(implied[j] - y[j]) > tol[j]
            ]
            cause = "different input: the fit did not use the printed statistic" + ("s" if len(changed) > 1 else "")
            evidence = (
                f"residual printed {_sci(res_row['published'])}, refit {_sci(res_row['refit'])}"
                f" ({'agrees' if residual_agrees else 'beyond rounding'}); the inputs that reproduce the published "
                f"a, b, c and residual exactly differ from the printed ones at " + ("; ".join(changed) or "no group")
            )
        out.append((side, comp, ", ".join(terms_off + ([] if residual_agrees else ["residual"])), residual_agrees, cause, evidence))
    return pd.DataFrame(out, columns=["side", "component", "terms_off", "residual_agrees", "cause", "evidence"])


#: Short names of the model's components in prose (the thesis's symbols): ``c_θθ``, ``e_y``, …
COMPONENT_NAMES = {
    "e_x": "e_x", "e_y": "e_y", "e_theta": "e_θ", "c_xx": "c_xx", "c_xy": "c_xy", "c_xtheta": "c_xθ",
    "c_yy": "c_yy", "c_ytheta": "c_yθ", "c_thetatheta": "c_θθ",
}  # fmt: skip


def _coefficient_name(term: str, component: str) -> str:
    """``a_θθ`` for term a of c_thetatheta, ``c_ey`` for term c of e_y (subscripts run together)."""
    name = COMPONENT_NAMES[component]
    sub = name[2:] if name.startswith("c_") else name.replace("_", "")
    return f"{term}_{sub}"


def describe_diagnosis(diagnosis: pd.DataFrame, comparison: pd.DataFrame) -> tuple[list[str], list[str]]:
    """:func:`diagnose`'s verdicts in words, for the report's findings.

    Returns the misprinted coefficients (``"a lost sign in c_ey backward"``, or ``"a_θθ forward
    printed 10.0× its refit"``) and the components fitted to other inputs (``"c_yθ forward"``), each in
    the diagnosis's order. ``comparison`` is :func:`compare_fit`'s table (for the printed and refit
    values of a misprinted coefficient).
    """
    values = comparison.set_index(["side", "component", "term"])
    misprints, inputs = [], []
    for r in diagnosis.itertuples():
        if "misprint" in r.cause:
            name = f"{_coefficient_name(r.terms_off, r.component)} {r.side}"
            if "sign" in r.cause:
                misprints.append(f"a lost sign in {name}")
            else:
                v = values.loc[(r.side, r.component, r.terms_off)]
                misprints.append(f"{name} printed {v.published / v.refit:.1f}× its refit")
        else:
            inputs.append(f"{COMPONENT_NAMES[r.component]} {r.side}")
    return misprints, inputs


def _sci(x: float) -> str:
    return f"{x:.4g}"


def _formatter(comp: str):
    """Numbers in the thesis's own style: means to 4 decimals, covariances as N.NNN·10⁻⁶."""
    if comp in COV_KEYS:
        return lambda x: f"{x * 1e6:.3f}e-6"
    return lambda x: f"{x:.4f}"
