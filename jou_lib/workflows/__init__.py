"""Whole workflows, one call each, for the command line and notebooks: :mod:`.calibrate` (``jou
calibrate``: a robot's recordings → its wheel calibration, noise model, ROS parameters and a report)
and :mod:`.inspect` (``jou inspect``: what bags hold, and a draft setup for them; import it as
``from jou_lib.workflows.inspect import inspect``: the function shares the module's name).
The top layer under the command line: it may use every layer below (the pipeline, the studies and
the report's figures) and holds no analysis of its own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .calibrate import Calibration, calibrate

_EXPORTS = {"Calibration": ".calibrate", "calibrate": ".calibrate"}

__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)

__all__ = ["Calibration", "calibrate"]
