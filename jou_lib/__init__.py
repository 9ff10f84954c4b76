"""jou_lib: a calibrated, validated model of the uncertainty of a wheeled robot's odometry.

Modules by domain: :mod:`geometry` (SE(2), triplets, alignment), :mod:`statistics` (group
statistics, STATS.csv), :mod:`model` (the quadratic velocity model, MODEL.yaml),
:mod:`accumulator` (the §7 accumulator), :mod:`plotting` (figures). Only :mod:`bags` imports
rosbags; only :mod:`plotting` imports pyplot.
"""

from __future__ import annotations

from .errors import JouError

__version__ = "0.1.0"
__all__ = ["JouError", "__version__"]
