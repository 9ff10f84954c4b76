"""TUM trajectory files (``timestamp tx ty tz qx qy qz qw``, one pose a line), planar poses."""

from __future__ import annotations

import decimal
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...errors import JouError
from ...core.geometry import QUATERNION_TOLERANCE, p, quaternion_from_yaw, unit_quaternions, yaw_from_quaternion
from ..common import atomic_write, read_text

__all__ = ["write_tum", "read_tum"]


def write_tum(path: str | os.PathLike, stamps_ns: ArrayLike, poses: ArrayLike, comment: str = "") -> None:
    """Write planar poses (n, 3) [x, y, θ] (or SE(2) matrices (n, 3, 3)) at int-ns stamps as TUM."""
    poses = np.asarray(poses, dtype=float)
    if poses.ndim == 3:
        poses = p(poses)
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    if poses.ndim != 2 or poses.shape[1] != 3 or len(stamps) != len(poses):
        raise ValueError(f"expected stamps (n,) and poses (n, 3), got {stamps.shape} and {poses.shape}")
    q = quaternion_from_yaw(poses[:, 2])
    lines = [f"# {ln}" for ln in comment.splitlines()] + ["# timestamp tx ty tz qx qy qz qw"]
    for t, (x, y, _), qq in zip(stamps.tolist(), poses, q):
        sec, ns = divmod(int(t), 1_000_000_000)
        vals = " ".join(repr(float(v)) for v in (x, y, 0.0, *qq))
        lines.append(f"{sec}.{ns:09d} {vals}")
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")


def stamp_ns(text: str) -> int:
    """A TUM timestamp (seconds, as written: ``1700000000.123456789``, ``1.7e9``, ``-0.5``) in int
    ns, exactly (decimal arithmetic: a float has 16 digits, a stamp in ns since 1970 has 19),
    rounded half to even at the nanosecond."""
    try:
        sec = decimal.Decimal(text)
    except decimal.InvalidOperation:
        raise ValueError(f"timestamp: not a number: {text!r}") from None
    if not sec.is_finite():
        raise ValueError(f"timestamp: not finite: {text!r}")
    ns = int((sec * 1_000_000_000).to_integral_value(rounding=decimal.ROUND_HALF_EVEN))
    if not -(2**63) <= ns < 2**63:
        raise ValueError(f"timestamp: {text} s is outside the int64 nanoseconds of a bag")
    return ns


def read_tum(path: str | os.PathLike, notes: list[str] | None = None) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Read a TUM file: int-ns stamps (n,) and planar poses (n, 3) (yaw of the quaternion), in time order.

    The quaternion is normalised when its norm is 1 within :data:`jou_lib.core.geometry.QUATERNION_TOLERANCE`;
    beyond it (scaled, all zeros) it is not a rotation and the file is refused, naming the line.
    A non-finite value gives a NaN pose (the caller drops it).

    A TUM file's stamps are its time (one clock: the format has no clock steps), so the poses are
    sorted by stamp, stably: the order of the lines cannot change a result, and lines with the same
    stamp keep the file's order (a reader of repeated stamps keeps the first). A file out of order
    is said in ``notes`` (when given), naming its first line out of order.
    """
    path = Path(path)
    stamps, rows, lines = [], [], []
    text = read_text(path)  # a regular UTF-8 file; errors name it
    for k, ln in enumerate(text.splitlines(), start=1):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        f = ln.split()
        if len(f) != 8:
            raise JouError(f"{path}:{k}", f"expected 8 fields (timestamp tx ty tz qx qy qz qw), got {len(f)}")
        try:
            stamps.append(stamp_ns(f[0]))
            v = [float(x) for x in f[1:]]
        except ValueError as err:
            raise JouError(f"{path}:{k}", str(err)) from None
        rows.append(v)
        lines.append(k)
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    v = np.array(rows, dtype=float)
    q, bad = unit_quaternions(v[:, 3:7])
    if len(bad):
        k = int(bad[0])
        raise JouError(f"{path}:{lines[k]}", f"the quaternion's norm is {np.linalg.norm(v[k, 3:7]):.6g}, not 1 within "
                                             f"{QUATERNION_TOLERANCE:g}: not a rotation ({len(bad)} such line(s))")  # fmt: skip
    yaw = yaw_from_quaternion(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    t = np.array(stamps, dtype=np.int64)
    pose = np.column_stack([v[:, 0], v[:, 1], yaw])
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back) == 0:
        return t, pose
    if notes is not None:
        k = int(back[0]) + 1
        notes.append(f"{path}:{lines[k]}: {len(back)} line(s) stamped before the line above them (the first: "
                     f"{_seconds(t[k])} s after {_seconds(t[k - 1])} s): the file's {len(t)} poses are sorted by stamp "
                     f"(stable: lines with the same stamp keep their order)")  # fmt: skip
    order = np.argsort(t, kind="stable")
    return t[order], pose[order]


def _seconds(ns: int) -> str:
    """Int ns as the seconds a TUM file writes (``1700000000.123456789``, ``-0.500000000``)."""
    if ns < 0:
        return "-" + _seconds(-int(ns))
    sec, frac = divmod(int(ns), 1_000_000_000)
    return f"{sec}.{frac:09d}"
