"""What ``jou calibrate`` writes as text, for a wheel and a car calibration alike: the numbers of the
files people paste, and the summary line's held-out part."""

from __future__ import annotations

import math

__all__ = ["DIGITS", "heldout_summary", "heldout_doc", "model_summary", "model_doc", "write_noise_model"]

#: Significant digits of the numbers in the files people paste (calibration.yaml, the multipliers).
DIGITS = 6


def _f(x) -> float | None:
    """A number for a pasted file: 6 significant digits, None where not finite."""
    x = float(x)
    return float(f"{x:.{DIGITS}g}") if math.isfinite(x) else None


def heldout_summary(res) -> str:
    """The summary line's part on the held-out test: the systematic error's factor nominal/corrected,
    heading and position, with its interval (a wheel or a car calibration's result)."""
    G = len(res.units)
    unit = res.unit if G == 1 else f"{res.unit}s"
    if res.systematic is None:
        return "no held-out test (one unit)"
    s = res.systematic.set_index("component")

    def fac(k: str) -> str:
        r = s.loc[k]
        if not math.isfinite(r.lo):
            return f"{r.factor:.2f} (no interval with {G} {unit})"
        return f"{r.factor:.2f} [{r.lo:.2f}, {r.hi:.2f}]" + ("" if r.lo > 1 else " (the interval holds 1)")

    return f"held out, systematic error nominal/corrected: heading {fac('theta')}, position {fac('position')}"


def model_summary(res) -> str:
    """The summary line's part on the noise model: the one written with its held-out ANEES and what these
    units could detect, or why none is (a wheel or a car calibration's result)."""
    G = len(res.units)
    unit = res.unit if G == 1 else f"{res.unit}s"
    if res.chosen:
        m = ""
        if res.nees is not None:
            r = res.nees.set_index("model").loc[res.chosen]
            m = f", held-out ANEES {r.anees:.2f}" + (f", no valid Σ on {int(r.failed)} of {int(r.n)} legs" if r.failed else "")
            if r.verdict == "not rejected":
                m += f" (not rejected; these {G} {unit} could reject only an ANEES above {r.detectable:.3g})"
            elif r.verdict in ("untestable here", "rejected"):
                m += f" ({r.verdict})"
        return f"MODEL.yaml: {res.chosen}{m}"
    if getattr(res, "refused", None):
        return f"MODEL.yaml not written: {res.refused}"
    return "no noise model"


def write_noise_model(tmp, res, odometry: str) -> dict:
    """MODEL.yaml in the folder ``tmp`` where a noise model was chosen (name → path; empty otherwise):
    the model of the corrected ``odometry``'s legs (base_link)."""
    from ..io.formats import write_model, write_physical_model

    if res.model is None:
        return {}
    comment = (f"jou calibrate: the {res.chosen} model of the corrected {odometry}'s legs (base_link), "
               f"fitted to {len(res.units)} {res.unit}(s); chosen on the held-out {res.unit}s (see index.html)")  # fmt: skip
    if res.chosen == "quadratic":
        write_model(res.model, tmp / "MODEL.yaml", comment=comment)
    else:
        write_physical_model(res.model, tmp / "MODEL.yaml", comment=comment)
    return {"MODEL.yaml": tmp / "MODEL.yaml"}


def heldout_doc(res) -> dict:
    """calibration.yaml's ``heldout``: the units and folds, and per component the systematic error before and
    after with its noise floors, the factor, its interval and its range with each unit left out (a wheel or a
    car calibration's result with a held-out test)."""
    return {"units": int(res.systematic["units"].iat[0]), "folds": int(len(res.folds)),
            "systematic_error": {r.component: {"before": _f(r.before), "after": _f(r.after), "noise_floor": _f(r.floor),
                                               "noise_floor_independent_legs": _f(r.floor_independent),
                                               "factor": _f(r.factor), "interval_95": [_f(r.lo), _f(r.hi)],
                                               "factor_one_unit_left_out": [_f(r.loo_lo), _f(r.loo_hi)]}
                                 for r in res.systematic.itertuples()}}  # fmt: skip


def model_doc(res) -> dict:
    """calibration.yaml's ``model``: the noise model written (None: none), why none where refused, and each
    model's held-out verdict."""
    doc: dict = {"written": res.chosen, "variable": res.variable if res.chosen == "quadratic" else None}
    if res.refused:
        doc["not_written"] = res.refused
    if res.nees is not None:
        doc["heldout_nees"] = {r.model: {"legs": int(r.n), "units": int(r.trials), "failed": int(r.failed),
                                         "anees": _f(r.anees), "p_holm": _f(r.p_holm), "verdict": r.verdict}
                               for r in res.nees.itertuples()}  # fmt: skip
    return doc
