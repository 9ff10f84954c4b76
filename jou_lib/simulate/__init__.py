"""Synthetic data of the thesis's three experiments, written as real ROS1 bags with a known truth.

:mod:`.uncertainty` — experiment 3 (§6.4): 3 m legs forward and back, the Leica measuring the
facing triplet before each start and after each stop, the odometry error drawn from a truth.
:mod:`.sensors` — experiment 1 (§6.2): loops around a lecture hall, encoders, IMU and the EKF.
:mod:`.vive_leica` — experiment 2 (§6.3): the Vive tracker against the Leica on a grid of stops.
"""

from __future__ import annotations

from .sensors import simulate_sensors
from .uncertainty import SimulationResult, simulate_uncertainty
from .vive_leica import simulate_vive_leica

__all__ = ["SimulationResult", "simulate_uncertainty", "simulate_sensors", "simulate_vive_leica"]
