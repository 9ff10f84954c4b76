"""Reading TUM trajectory files (``timestamp tx ty tz qx qy qz qw``) as motion-capture tracks.

The time in seconds (read exactly as a decimal, exponents included, to integer ns; ``time_unit``
for a file written in another unit), the position in m, the orientation a unit quaternion, scalar
last; ``#`` lines are comments, commas count as spaces. A quaternion within 1 % of unit norm is
normalised, one further off is refused (a scaled or zero quaternion turns every heading).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import JouError
from ..io.common import read_text
from ._mocap import MocapTrack, unit_quaternions
from ._time import UNIT_NS, decimal_ns, parse_decimal

__all__ = ["read_tum_track"]

#: A stamp at or above this many seconds is not a Unix time in s: a file written in ms, µs or ns.
_MAX_S = 2**32


def read_tum_track(path: str | os.PathLike, time_unit: str = "s", up: str = "z") -> MocapTrack:
    """The poses of a TUM file.

    Returns
    -------
    MocapTrack
        ``own_zero`` False: whether it shares the odometry's clock is decided by whether their
        stamps overlap (:func:`jou_lib.importers.reference.write_import`).

    Raises
    ------
    JouError
        ``FILE:LINE``: not 8 fields, a field that is not a number, a stamp not after the previous
        line's, a quaternion that is not a unit vector; ``FILE``: fewer than 2 poses, stamps too
        large for seconds (naming ``--time-unit``).
    """
    if time_unit not in UNIT_NS:
        raise JouError("--time-unit", f"expected one of {', '.join(UNIT_NS)}, got {time_unit!r}")
    where = os.fspath(path)
    stamps, vals, lines, rows = [], [], [], []
    for k, ln in enumerate(read_text(Path(path)).splitlines(), start=1):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        w = f"{where}:{k}"
        f = ln.replace(",", " ").split()
        if len(f) != 8:
            raise JouError(w, f"expected 8 fields (timestamp tx ty tz qx qy qz qw), got {len(f)}")
        try:
            t = parse_decimal(f[0])
        except ValueError:
            raise JouError(w, f"timestamp is not a number ({f[0]!r})") from None
        v = []
        for name, x in zip(("tx", "ty", "tz", "qx", "qy", "qz", "qw"), f[1:], strict=True):
            try:
                v.append(float(parse_decimal(x)))
            except ValueError:
                raise JouError(w, f"{name} is not a number ({x!r})") from None
        if stamps and t <= stamps[-1]:
            raise JouError(w, f"timestamp {f[0]} is not after the previous line's {stamps[-1]}")
        stamps.append(t)
        vals.append(v)
        lines.append(k)
        rows.append(w)
    if len(stamps) < 2:
        raise JouError(where, f"{len(stamps)} pose(s); a trajectory needs at least 2")
    ns = UNIT_NS[time_unit]
    if time_unit == "s" and float(stamps[-1]) >= _MAX_S:
        raise JouError(where, f"timestamp {stamps[-1]} is beyond 2**32 s as seconds: written in ms, us or ns? give --time-unit")
    t_ns = [decimal_ns(t, ns) for t in stamps]
    if not (0 <= t_ns[0] and t_ns[-1] < _MAX_S * 1_000_000_000):
        raise JouError(where, "timestamps outside the ROS1 time range [0, 2**32 s)")
    a = np.asarray(vals, dtype=float)
    q = unit_quaternions(a[:, 3:7], rows, "TUM pose")
    name = Path(where).name
    from_zero = float(stamps[0]) * ns * 1e-9 < 1e8
    note = (
        f"{name}: {len(a)} poses; time: seconds (the TUM format)" if time_unit == "s" else f"{name}: {len(a)} poses; time: {time_unit} (--time-unit)"
    ) + (", from its own zero (not a Unix time)" if from_zero else "")
    return MocapTrack(
        path=where, object=name, t_ns=np.asarray(t_ns, dtype=np.int64), position_m=a[:, :3], rotation=Rotation.from_quat(q),
        up=up, own_zero=False, missing=0, notes=[note], lines=np.asarray(lines, dtype=np.int64),
    )  # fmt: skip
