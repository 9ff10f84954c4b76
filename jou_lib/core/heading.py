"""The heading of a robot whose reference gives positions only, from the odometry's shape.

A position reference (an RTK antenna, a prism) has no orientation. Over a short stretch of path the
odometry's track of the same point has the right shape — its error over the stretch is what a leg
measures, small against the stretch — but it lies in the odometry's frame, rotated against the
reference's frame by an angle φ that drifts slowly with the odometry's heading error. The best
rigid fit (rotation and translation, least squares: the 2-D case of Umeyama 1991, *IEEE PAMI* 13(4),
376–380, without scale) of the odometry's points onto the reference's over a window centred on a
sample gives φ there; the heading of base_link in the reference's frame is then the odometry's
heading plus φ.

For a window centred in path length on the sample, a heading error of the odometry that grows
linearly along the path biases φ by nothing to first order (the fit's rotation is the mean over the
window). The precision of φ is that of a rotation about the points' centroid: each point's noise
``σ`` across its lever ``|a − ā|`` gives ``σ_φ² = σ² / Σ|a − ā|²`` (the rotation's Fisher
information), with ``σ`` the larger of the fit's own residual scatter and the reference's stated
noise. Correlated noise (an RTK receiver's errors are correlated over seconds) makes it optimistic.

Pure numpy; no I/O.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["WindowFit", "reintegrate", "windowed_rotation"]

#: At most this many points of a window enter its fit (evenly spaced; the precision is scaled to the
#: window's full count): a 1 kHz tracker's window of 10⁴ samples costs what a 10 Hz receiver's does.
MAX_POINTS = 256
#: At most this many windows are fitted at once (memory: CHUNK × MAX_POINTS points), and at most
#: :data:`MAX_CENTRES` per record: beyond, the fit is made at every k-th sample and φ interpolated (it
#: follows the odometry's slowly growing heading error; a 1 h record at 1 kHz is fitted every 72 ms).
CHUNK = 4096
MAX_CENTRES = 50_000


def reintegrate(pose: NDArray[np.float64], scale: float = 0.0, gain: float = 0.0, drift: float = 0.0) -> NDArray[np.float64]:
    """An odometry's track ``[x, y, θ]`` (θ continuous) with a shape error taken out: the odometry that
    counts ``1 + scale`` times the distance driven and turns ``(1 + gain) Δθ + drift · d`` (drift in rad
    per metre) is re-integrated step by step from its first pose with each step's distance divided by
    ``1 + scale`` and its turn by ``(Δθ − drift · d) / (1 + gain)``, the step's direction relative to the
    heading at its start kept. With all three 0 it returns the track unchanged (to rounding)."""
    P = np.asarray(pose, float)
    if not (scale or gain or drift) or len(P) < 2:
        return P.copy()
    th = P[:, 2]
    dq = np.diff(P[:, :2], axis=0)
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    bx, by = c * dq[:, 0] + s * dq[:, 1], -s * dq[:, 0] + c * dq[:, 1]  # each step in the frame at its start
    d = np.hypot(bx, by) / (1.0 + scale)
    dth = (np.diff(th) - drift * d) / (1.0 + gain)
    th2 = th[0] + np.concatenate([[0.0], np.cumsum(dth)])
    c2, s2 = np.cos(th2[:-1]), np.sin(th2[:-1])
    k = 1.0 / (1.0 + scale)
    x = P[0, 0] + np.concatenate([[0.0], np.cumsum(k * (c2 * bx - s2 * by))])
    y = P[0, 1] + np.concatenate([[0.0], np.cumsum(k * (s2 * bx + c2 * by))])
    return np.column_stack([x, y, th2])


class WindowFit(NamedTuple):
    """Per sample: the rotation ``phi_rad`` of the odometry's frame into the reference's (rad, the
    odometry's heading plus it is the reference frame's heading), its 1σ ``sd_rad`` (inf where
    the window has no extent), and the window's sample count ``n``."""

    phi_rad: NDArray[np.float64]
    sd_rad: NDArray[np.float64]
    n: NDArray[np.int64]


def windowed_rotation(
    path_m: NDArray[np.float64],
    odo_xy: NDArray[np.float64],
    ref_xy: NDArray[np.float64],
    half_window_m: float,
    noise_m: float = 0.0,
) -> WindowFit:
    """The rotation φ that best maps the odometry's points onto the reference's over the samples
    within ``half_window_m`` of path either side of each sample (module docstring).

    Parameters
    ----------
    path_m : array (n,)
        Path length along the reference's track at each sample (non-decreasing, m).
    odo_xy, ref_xy : arrays (n, 2)
        The same point (the antenna, the prism) by the odometry (its frame) and by the reference
        (its frame) at the same instants (m).
    half_window_m : float
        Half the window's length in path (m).
    noise_m : float
        The reference's position noise (1σ per axis, m): a floor for the residual scatter.

    Returns
    -------
    WindowFit
    """
    s = np.asarray(path_m, float)
    a = np.asarray(odo_xy, float)
    b = np.asarray(ref_xy, float)
    n = len(s)
    stride = max(1, -(-n // MAX_CENTRES))
    if stride > 1:  # a long, fast record: the fit at every stride-th sample, φ and its 1σ interpolated between
        at = np.unique(np.append(np.arange(0, n, stride), n - 1))
        part = _fits(s, a, b, half_window_m, noise_m, at)
        k = np.arange(n)
        sd = np.interp(k, at, np.minimum(part.sd_rad, 1e9))  # inf (a window without extent) through the interpolation
        return WindowFit(np.interp(k, at, np.unwrap(part.phi_rad)), np.where(sd >= 1e9, np.inf, sd),
                         np.rint(np.interp(k, at, part.n)).astype(np.int64))  # fmt: skip
    return _fits(s, a, b, half_window_m, noise_m, np.arange(n))


def _fits(s: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64], half_window_m: float, noise_m: float,
          at: NDArray[np.int64]) -> WindowFit:  # fmt: skip
    """:func:`windowed_rotation` at the samples ``at``, in chunks of :data:`CHUNK` (bounded memory)."""
    out = [_fit_chunk(s, a, b, half_window_m, noise_m, at[i : i + CHUNK]) for i in range(0, len(at), CHUNK)]
    if not out:
        return WindowFit(np.zeros(0), np.zeros(0), np.zeros(0, np.int64))
    return WindowFit(*(np.concatenate(v) for v in zip(*out)))


def _fit_chunk(s: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64], half_window_m: float, noise_m: float,
               at: NDArray[np.int64]) -> WindowFit:  # fmt: skip
    lo = np.searchsorted(s, s[at] - half_window_m, side="left")
    hi = np.searchsorted(s, s[at] + half_window_m, side="right")  # window: [lo, hi)
    count = hi - lo
    n = len(at)
    m = int(min(MAX_POINTS, max(int(count.max()) if n else 1, 1)))
    frac = (np.arange(m) + 0.5) / m
    idx = np.minimum(lo[:, None] + np.floor(frac[None, :] * count[:, None]).astype(np.int64), hi[:, None] - 1)
    A, B = a[idx], b[idx]  # (n, m, 2): duplicates in a small window weigh its points equally
    A = A - A.mean(axis=1, keepdims=True)
    B = B - B.mean(axis=1, keepdims=True)
    dot = np.sum(A[..., 0] * B[..., 0] + A[..., 1] * B[..., 1], axis=1)
    cross = np.sum(A[..., 0] * B[..., 1] - A[..., 1] * B[..., 0], axis=1)
    phi = np.arctan2(cross, dot)
    saa = np.sum(A * A, axis=(1, 2))
    sbb = np.sum(B * B, axis=(1, 2))
    resid = np.maximum(saa + sbb - 2.0 * np.hypot(dot, cross), 0.0)  # Σ|b − R a|² at the optimum
    with np.errstate(divide="ignore", invalid="ignore"):
        dof = np.maximum(2.0 * count - 3.0, 1.0)
        sigma2 = np.maximum(resid / m * count / dof, noise_m**2)  # per axis
        sd = np.sqrt(sigma2 / (saa / m * count))
    sd = np.where((count >= 3) & (saa > 0), sd, np.inf)
    return WindowFit(phi, sd, count.astype(np.int64))
