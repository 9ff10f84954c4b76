"""Synthetic data of the thesis's three experiments, written as real ROS1 bags with a known truth.

:mod:`.uncertainty` — experiment 3 (§6.4): 3 m legs forward and back, the Leica measuring the
facing triplet before each start and after each stop, the odometry error drawn from a truth.
:mod:`.sensors` — experiment 1 (§6.2): loops around a lecture hall, encoders, IMU and the EKF.
:mod:`.vive_leica` — experiment 2 (§6.3): the Vive tracker against the Leica on a grid of stops.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .sensors import simulate_sensors
from .uncertainty import SimulationResult, simulate_uncertainty
from .vive_leica import simulate_vive_leica

__all__ = ["SimulationResult", "simulate_uncertainty", "simulate_sensors", "simulate_vive_leica", "source_fingerprint"]

_PACKAGE = Path(__file__).resolve().parents[1]
#: Parts of jou_lib that cannot change what a simulator or an importer writes.
_NOT_DATA = ("plotting/", "report.py", "fpenv.py", "cli/", "__main__.py", "entry.py")


def source_fingerprint() -> str:
    """A hash of the library code that makes the datasets (every ``jou_lib`` module but the plotting,
    report and command-line ones) and of the data files it reads (``data/setups``, ``data/thesis``).

    A dataset made once and reused (``make data``'s folders, notebook 05's physics-mode simulation)
    records it and is made anew when it changes, so data written by an older simulator is never
    mistaken for this one's.
    """
    h = hashlib.sha256()
    files = sorted(f for f in _PACKAGE.rglob("*.py") if not f.relative_to(_PACKAGE).as_posix().startswith(_NOT_DATA))
    data = _PACKAGE.parent / "data"
    files += sorted(f for sub in ("setups", "thesis") for f in (data / sub).glob("*") if f.is_file())
    for f in files:
        rel = f.relative_to(_PACKAGE.parent).as_posix()
        h.update(rel.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]
