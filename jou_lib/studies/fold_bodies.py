"""Body offsets in a held-out test of ``jou calibrate``: each fold's reference motions in the frame of
the body in base_link its training units give, and one sentence saying where every held-out leg's
body came from (the setup's, the training units', or the held-out unit's own estimate).

The frames are :func:`jou_lib.pipeline.calibration_legs.heldout_body_frames`; the rest is bookkeeping.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..core.geometry import se2_inv
from ..models.kinematics import WheelLegs
from ..pipeline.calibration_legs import CalibrationLegs, heldout_body_frames

__all__ = ["fold_frame", "body_line"]

#: At most this many bags are named in one clause.
MAX_NAMED = 8


def fold_frame(cl: CalibrationLegs, wl: WheelLegs, held_out: NDArray[np.bool_]) -> tuple[WheelLegs, pd.DataFrame]:
    """A fold's legs with its reference motions in the frame of the training units' body
    (:func:`jou_lib.pipeline.calibration_legs.heldout_body_frames`), and the fold's bodies."""
    T_ref, bodies = heldout_body_frames(cl, held_out)
    if np.array_equal(T_ref, cl.T_ref):
        return wl, bodies
    out = copy.copy(wl)  # the odometry's increments shared; the reference motions only are the fold's
    out.T_ref_inv = se2_inv(T_ref)
    return out, bodies


def _named(items: Sequence[str]) -> str:
    items = list(dict.fromkeys(items))
    return ", ".join(items[:MAX_NAMED]) + (f" and {len(items) - MAX_NAMED} more" if len(items) > MAX_NAMED else "")


def body_line(bodies: pd.DataFrame, unit: str) -> str:
    """One sentence: which body offsets of the held-out legs were the setup's, estimated from the training
    units alone, or fitted on the held-out unit itself (``CalibrationResult.bodies``)."""
    parts = []
    setup = bodies[bodies["source"] == "setup"]
    if len(setup):
        parts.append(f"the body in base_link of {_named(setup['bags'])} is the setup's body_in_base, fixed (not estimated "
                     f"on the held-out {unit}; if it was estimated from these recordings, the held-out {unit}s shaped it)")  # fmt: skip
    train = bodies[bodies["source"] == "training units"]
    if len(train):
        dyaw = np.degrees(np.angle(np.exp(1j * (train["yaw"] - train["pooled_yaw"]))))
        dpos = np.hypot(train["x"] - train["pooled_x"], train["y"] - train["pooled_y"]) * 1e3
        parts.append(f"for the held-out legs of {_named(train['bags'])} the body (auto) is re-estimated in each fold from the "
                     f"training bags alone, the reference motions re-expressed with it: yaw {dyaw.min():+.2f} … {dyaw.max():+.2f}° "
                     f"and position {dpos.min():.1f} … {dpos.max():.1f} mm from the one pooled over every bag of their session")  # fmt: skip
    own = bodies[bodies["from_heldout"] != ""]
    for (what, why), g in own.groupby(["from_heldout", "why"], sort=False):
        parts.append(f"fitted on the held-out {unit} itself: {'the body' if what == 'x, y, yaw' else 'the body ' + what} of "
                     f"{_named(g['bags'])} ({why})")
    tri = bodies[bodies["source"] == "reflector layout"]
    if len(tri):
        parts.append(f"the triplet frame of {_named(tri['bags'])} is the setup's reflector layout")
    return "held-out body offsets: " + "; ".join(parts)


def clock_line(bags: pd.DataFrame, unit: str) -> str | None:
    """One sentence on the held-out units' clock offsets (``CalibrationLegs.bags``): with
    ``clock_offset: auto`` each bag's offset is fitted on its own motion — the held-out one's too (a bag's
    stamps can be aligned with nothing else) — and where its session shares one clock rate, that rate
    was estimated with the held-out bag among the others; with ``session.one_clock`` the one latency
    was pooled over the session's bags, the held-out one among them. None without estimated offsets."""
    auto, one = bags[bags["clock"] == "auto"], bags[bags["clock"] == "session latency"]
    parts = []
    if len(auto):
        parts.append(f"fitted on each held-out {unit}'s own motion (clock_offset: auto) for {_named(auto['bag'])}; a clock rate "
                     f"its session shares (clock_rate: auto) is estimated with the held-out {unit} among the others (then the "
                     "alignment's notes give how far leaving each bag out moves it)")  # fmt: skip
    if len(one):
        parts.append(f"one latency per session (session.one_clock) for {_named(one['bag'])}, pooled over the session's bags "
                     f"with the held-out {unit} among them (the alignment's notes give how far leaving each bag out moves it)")  # fmt: skip
    return "held-out clock offsets: " + "; ".join(parts) if parts else None
