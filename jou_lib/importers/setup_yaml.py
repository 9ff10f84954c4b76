"""Writing setup files (SPEC §5) for imported recordings.

Only the keys of the SPEC §5 contract are written; the loader (``jou_lib.io.setup``) validates them.
A header of ``#`` comments says where the file came from and why its numbers are what they are.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import yaml

from ..io.common import atomic_write

__all__ = ["pose_setup", "setup_text", "write_setup"]


def pose_setup(
    name: str,
    topics: dict[str, str],
    reference_topic: str,
    body_in_base: Sequence[float] | str,
    clock_offset: float | str,
    leg_length_m: float,
    vx_edges: Sequence[float],
    vtheta_edges: Sequence[float],
    clock_search: float | None = None,
    wheels: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A setup with a pose reference, legs split by distance and groups by measured velocity.

    Parameters
    ----------
    name : str
    topics : dict
        Role → topic (``odom_filtered`` required; ``odom_raw``, ``imu``, ``cmd_vel`` optional).
    reference_topic : str
        The geometry_msgs/PoseStamped topic of the reference.
    body_in_base : (3,) or ``'auto'``
        ``[x, y, yaw]`` (m, m, rad) of the tracked body in base_link, or ``'auto'`` (estimated per
        bag from the motion).
    clock_offset : float or ``'auto'``
        Seconds added to the reference's stamps, or ``'auto'``.
    clock_search : float, optional
        ``reference.clock_search`` (s): how far ``auto`` searches either side (written only if given).
    leg_length_m : float
        ``legs.length`` (m), d0 of the model.
    vx_edges, vtheta_edges : sequences of float
        Bin edges of the measured mean vx (m/s) and vθ (rad/s).
    wheels : dict, optional
        The wheel odometry's nominal kinematics (``track``, ``radii``, ``ticks_per_rev``,
        ``imported_by``: :mod:`jou_lib.io.setup`), for ``jou calibrate``.
    """
    reference: dict[str, Any] = {
        "kind": "pose",
        "topic": reference_topic,
        "body_in_base": body_in_base if isinstance(body_in_base, str) else [round(float(v), 6) for v in body_in_base],
        "clock_offset": clock_offset if isinstance(clock_offset, str) else float(clock_offset),
    }
    if clock_search is not None:
        reference["clock_search"] = float(clock_search)
    out = {
        "name": name,
        "topics": dict(topics),
        "reference": reference,
        "legs": {"split": "distance", "length": float(leg_length_m)},
        "groups": {
            "by": "measured",
            "vx_edges": [float(v) for v in vx_edges],
            "vtheta_edges": [float(v) for v in vtheta_edges],
        },
    }
    if wheels is not None:
        w: dict[str, Any] = {"track": float(wheels["track"])}
        if "radii" in wheels:
            w["radii"] = [float(r) for r in wheels["radii"]]
        if wheels.get("ticks_per_rev") is not None:
            w["ticks_per_rev"] = float(wheels["ticks_per_rev"])
        if wheels.get("imported_by"):
            w["imported_by"] = str(wheels["imported_by"])
        out["wheels"] = w
    return out


def setup_text(setup: dict[str, Any], header: str = "") -> str:
    """A setup as YAML text (keys in contract order), ``header`` lines as ``#`` comments first."""
    text = yaml.safe_dump(setup, sort_keys=False, default_flow_style=None, allow_unicode=True)
    comment = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines()) if header else ""
    return comment + text


def write_setup(path: str | os.PathLike, setup: dict[str, Any], header: str = "") -> None:
    """Write a setup as YAML (:func:`setup_text`), atomically."""
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(setup_text(setup, header))
