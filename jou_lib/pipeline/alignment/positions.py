"""The alignment of a position reference (``kind: position``: a GNSS antenna, a prism): its clock on
the speed alone, and its point in base_link with the odometry's shape error (:mod:`jou_lib.pipeline.point_offset`).
Part of the third stage (:mod:`jou_lib.pipeline.alignment`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ...errors import JouError
from ...io.setup import Setup
from ..recording import PoseStreams
from . import (Alignment, odometry_times, leg_length_m, body_max_sd_m, _aligned_parts, BODY_MAX_SD_FRACTION, BODY_MAX_TURN)  # fmt: skip


# --- a position reference ---------------------------------------------------------------------------


def point_track(pose: NDArray[np.float64], point: tuple[float, float]) -> NDArray[np.float64]:
    """[x, y, θ] of a point at ``point`` (m, base_link) given base_link's [x, y, θ]."""
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    return np.column_stack([pose[:, 0] + c * point[0] - s * point[1], pose[:, 1] + s * point[0] + c * point[1], pose[:, 2]])


def heading_half_window_m(setup: Setup) -> float:
    """The half-window (m of path) over which a position reference's heading is reconstructed:
    ``reference.heading_window``, default half of the legs' length (two legs' windows then touch
    without overlapping: their headings' errors are independent)."""
    w = setup.reference.heading_window
    return float(w) if w is not None else 0.5 * leg_length_m(setup)


def align_positions(streams: PoseStreams, setup: Setup) -> Alignment:
    """A position reference's clock (on the speed alone: the point's speed by the reference against
    the same point's by the odometry) and its point in base_link (given, or ``point_in_base: auto``,
    :mod:`jou_lib.pipeline.point_offset`, after which the clock is fitted again on the point's motion)."""
    from ..clock import ClockSearch, estimate_clock, noise_sd, smoothing_for_noise
    from ..recording import median_period_ns

    ref, where = setup.reference, streams.where
    d0 = leg_length_m(setup)
    notes: list[str] = []
    parts = _aligned_parts(streams, setup, notes)
    o_t, o_pose, _ = streams.odometry["filtered"]

    def clocks_for(point: tuple[float, float], rate: float | None = ref.clock_rate) -> list:
        if ref.clock_offset is not None:
            return [None] * len(parts)
        label = (lambda k: where if len(parts) == 1 else f"{where} (part {k + 1} of {len(parts)})")
        odo_point = point_track(o_pose, point)
        out = []
        for k, (t, pos) in enumerate(parts):  # the speed's smoothing from the positions' noise
            smooth = smoothing_for_noise(math.hypot(noise_sd(pos[:, 0]), noise_sd(pos[:, 1])) / math.sqrt(2.0),
                                         median_period_ns(t) * 1e-9)  # fmt: skip
            out.append(estimate_clock(t, pos, o_t, odo_point, rate=rate, search_s=ref.clock_search, where=label(k),
                                      leg_length_m=d0, search=ClockSearch(smooth_s=smooth)))  # fmt: skip
        return out

    point, undetermined = ref.point_in_base, ()
    if point is None:  # a first clock on the axle's motion: the point's lever skews the speed in turns, which can
        try:           # look like a drift of the clock; then with the rate free
            clocks = clocks_for((0.0, 0.0))
        except JouError as err:
            try:
                clocks = clocks_for((0.0, 0.0), None)
            except JouError:
                raise err from None
        point, undetermined, fit = _point_auto(parts, clocks, streams, setup, notes)
    clocks = clocks_for(point)
    if ref.point_in_base is not None:  # the odometry's shape error, for the heading (jou_lib.pipeline.track)
        _, _, fit = _point_auto(parts, clocks, streams, setup, notes, point)
    for model in clocks:
        if model is not None:
            notes.append(model.summary())
    if ref.clock_offset is not None and (ref.clock_offset or ref.clock_rate != 1.0):
        rate = f", rate {ref.clock_rate:g}" if ref.clock_rate != 1.0 else ""
        notes.append(f"{where}: clock offset {ref.clock_offset:+.6f} s{rate} (from the setup)")
    return Alignment(parts, clocks, (float(point[0]), float(point[1]), 0.0), undetermined, fit, notes)


def _point_auto(parts: list, clocks: list, streams: PoseStreams, setup: Setup, notes: list[str],
                point: tuple[float, float] | None = None):
    """The point in base_link (``point_in_base: auto``; or the setup's ``point``) and the odometry's
    shape error for one bag: windows of twice the heading half-window of path, each with its own
    rotation (:func:`jou_lib.pipeline.point_offset.solve_point_in_base`), the point checked against
    the legs' limit (:func:`body_max_sd_m`) and noted."""
    from ..point_offset import solve_point_in_base

    where, d0 = streams.where, leg_length_m(setup)
    o_t, o_pose, _ = streams.odometry["filtered"]
    span = 2.0 * heading_half_window_m(setup)
    ts, xys, wins, first = [], [], [], 0
    for (t, pos), model in zip(parts, clocks):
        tm = odometry_times(model, t, setup, where)
        inside = (tm >= o_t[0]) & (tm <= o_t[-1])
        tm, xy = tm[inside], pos[inside, :2]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])  # the noise's path too: windows only
        cut = np.floor(s / span).astype(np.int64)
        ts.append(tm)
        xys.append(xy)
        wins.append(first + cut)
        first += int(cut.max()) + 1 if len(cut) else 0
    b = solve_point_in_base(o_t, o_pose, np.concatenate(ts), np.concatenate(xys), np.concatenate(wins), point)
    scale, gain, drift = b.shape
    shape = f"; the odometry's shape fitted with it: distance ×{1 + scale:.4f}, turning ×{1 + gain:.4f}, drift {drift * 1e3:+.2f} mrad/m"
    if point is not None:
        notes.append(f"{where}: point_in_base [{point[0]:g}, {point[1]:g}] (from the setup){shape}")
        return point, (), b
    max_sd = body_max_sd_m(d0)
    ok = {"x": b.sd_x <= max_sd, "y": b.sd_y <= max_sd}
    undetermined = tuple(c for c in ("x", "y") if not ok[c])

    def comp(name: str, v: float, sd: float) -> str:
        if ok[name]:
            return f"{name} {v * 1e3:+.1f} ± {sd * 1e3:.1f} mm"
        return (f"{name} undetermined by this bag's motion (±{sd * 1e3:.0f} mm, limit {100 * BODY_MAX_SD_FRACTION:g} % of a "
                f"{d0:g} m leg; it needs turns): 0 used")  # fmt: skip

    text = (f"{where}: point_in_base auto: {comp('x', b.x, b.sd_x)}, {comp('y', b.y, b.sd_y)} ({b.windows} turning windows of "
            f"{span:g} m, residual {b.sigma_m * 1e3:.1f} mm){shape}")  # fmt: skip
    if undetermined:
        text += (f"; an error δ in {' and '.join(undetermined)} changes a leg's error by 2 sin(|Δθ|/2)·|δ|: legs turning by more "
                 f"than {BODY_MAX_TURN:g} rad are skipped")  # fmt: skip
    notes.append(text)
    return (b.x if ok["x"] else 0.0, b.y if ok["y"] else 0.0), undetermined, b
