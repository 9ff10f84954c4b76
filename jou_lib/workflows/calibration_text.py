"""What ``jou calibrate`` writes as text, for a wheel and a car calibration alike: the numbers of the
files people paste, and the summary line's held-out part."""

from __future__ import annotations

import math

__all__ = ["DIGITS", "heldout_summary"]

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
