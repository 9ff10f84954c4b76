"""The simulated robot's message rates (Hz), by topic role: those of the thesis's Jackal (SPEC §2)
and of its Vive tracker. The topic names come from the setup (:mod:`jou_lib.io.setup`)."""

from __future__ import annotations

__all__ = ["RATES_HZ"]

#: Role → rate (Hz). The EKF publishes each encoder update fused, so both odometries share a rate.
RATES_HZ = {"odom_raw": 50.0, "odom_filtered": 50.0, "imu": 76.0, "cmd_vel": 20.0, "vive": 50.0}
