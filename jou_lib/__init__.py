"""jou_lib: a calibrated, validated model of the uncertainty of a wheeled robot's odometry.

Modules by domain (the README's library map lists them all). Pure math: :mod:`geometry` (SE(2),
triplets, alignment), :mod:`statistics` (group statistics), :mod:`model` (the quadratic velocity
model), :mod:`physics` (the physical error model), :mod:`accumulator` (the §7 accumulator). Data:
:mod:`bags` (ROS bags in and out), :mod:`formats` (jou's files), :mod:`baglist`, :mod:`legs`
(recordings → legs), :mod:`groups` (legs → statistics). Figures: :mod:`plotting`. Only :mod:`bags`
imports rosbags; only :mod:`plotting` imports pyplot.
"""

from __future__ import annotations

from .errors import JouError

__version__ = "0.1.0"
__all__ = ["JouError", "__version__"]
