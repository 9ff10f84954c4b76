"""A planar EKF fusing encoder odometry with the IMU gyro, as robot_pose_ekf does on the Jackal,
and the IMU integrations of thesis §6.2.

The thesis (§5.1.1, §6.2) observes that the EKF-fused odometry ``/odometry/filtered`` takes its
driven *distance* from the encoder odometry and its *heading* from the IMU gyroscope. This
module reproduces that filter for bags that lack ``/odometry/filtered``:

* state ``[x, y, θ]`` in the odometry frame; covariance ``P`` (3 × 3);
* **prediction** per encoder-odometry interval from the driven distance increment ``Δd`` and the
  encoder heading increment ``Δθ_enc`` (midpoint integration, as diff_drive_controller does);
* **update** with the gyro as a *relative* heading measurement, the way robot_pose_ekf fuses its
  sensors: ``z = θ⁺_{k−1} + Δθ_gyro`` (the gyro's heading change over the interval added to the
  previous estimate), so the innovation is ``Δθ_gyro − Δθ_enc``. The correlation of ``z`` with the
  state is ignored, as robot_pose_ekf ignores it. With the default noise (encoder heading on a
  skid-steer robot far worse than the gyro) the gain on θ is ≈ 1 and the fused pose equals the
  closed form :func:`fuse_closed_form` — distance from the encoders, heading from the gyro —
  to well under a millimetre / a hundredth of a degree per 100 m.

The gyro's yaw rate is taken about base_link's z axis: the IMU's angular velocity is rotated by
the mounting rotation ``T_base_imu`` (3 × 3 or 4 × 4, the pose of imu_link in base_link) first.
Its bias can be estimated from the samples at which the encoders report standstill.

For the comparison of §6.2 (Figs. 6.4–6.13), :func:`sensor_tracks` puts the encoder odometry,
the integrated IMU (with and without its lateral velocity) and the EKF on one time axis, each from
the null pose; :func:`track_errors` measures them against a true path, :func:`acceleration_bias`
splits the means (6.1) into motion and tilt, and :func:`navsat_to_enu` / :func:`compare_with_gnss`
use a GPS track (sensor_msgs/NavSatFix, via pyproj) as a coarse reference on real bags.

Everything here is pure (numpy/pandas, no I/O). Tables follow docs/CONTRACTS.md: Odometry tables
have ``stamp_ns, x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz``; IMU tables
``stamp_ns, qx, qy, qz, qw, wx, wy, wz, ax, ay, az``. Times are taken from ``stamp_ns``.

Modules: :mod:`.frames` (rotations, the IMU in base_link, the continuous yaw), :mod:`.inputs`
(encoder increments, standstill, the gyro's bias and heading), :mod:`.imu` (IMU integration),
:mod:`.fusion` (the filter and its closed form), :mod:`.tracks` (the sources side by side, their
errors, the tolerance rule) and :mod:`.gnss` (a GNSS track as a reference). Each name is imported
from its module when first used (:mod:`jou_lib.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .fusion import EkfNoise, ekf_fuse, fuse_closed_form, fuse_odometry
    from .frames import rotation_from_rpy, T_BASE_IMU_HUSKY_TEST1, imu_in_base, unwrap_yaw, imu_acceleration_means
    from .inputs import (
        odometry_increments, standstill_mask, standstill_at, estimate_gyro_bias, GyroBias,
        gyro_bias_uncertainty, gyro_heading
    )
    from .imu import integrate_imu
    from .tracks import (
        STANDARD_GRAVITY, TRACK_COLUMNS, SOURCES, odometry_track, imu_track, sensor_tracks, path_length,
        track_errors, THESIS_FINDINGS, KEEP_TOLERANCE, keeps_distance_and_heading, keeps_distance,
        tolerance_range, tilt_from_acceleration_bias, acceleration_bias
    )
    from .gnss import navsat_to_enu, gnss_windows, GnssComparison, compare_with_gnss

_EXPORTS = {
    "EkfNoise": ".fusion",
    "ekf_fuse": ".fusion",
    "fuse_closed_form": ".fusion",
    "fuse_odometry": ".fusion",
    "rotation_from_rpy": ".frames",
    "T_BASE_IMU_HUSKY_TEST1": ".frames",
    "imu_in_base": ".frames",
    "unwrap_yaw": ".frames",
    "imu_acceleration_means": ".frames",
    "ODOM_COLUMNS": ".frames",  # not public; importable from here as before the split
    "odometry_increments": ".inputs",
    "standstill_mask": ".inputs",
    "standstill_at": ".inputs",
    "estimate_gyro_bias": ".inputs",
    "GyroBias": ".inputs",
    "gyro_bias_uncertainty": ".inputs",
    "gyro_heading": ".inputs",
    "integrate_imu": ".imu",
    "STANDARD_GRAVITY": ".tracks",
    "TRACK_COLUMNS": ".tracks",
    "SOURCES": ".tracks",
    "odometry_track": ".tracks",
    "imu_track": ".tracks",
    "sensor_tracks": ".tracks",
    "path_length": ".tracks",
    "track_errors": ".tracks",
    "THESIS_FINDINGS": ".tracks",
    "KEEP_TOLERANCE": ".tracks",
    "keeps_distance_and_heading": ".tracks",
    "keeps_distance": ".tracks",
    "tolerance_range": ".tracks",
    "tilt_from_acceleration_bias": ".tracks",
    "acceleration_bias": ".tracks",
    "navsat_to_enu": ".gnss",
    "gnss_windows": ".gnss",
    "GnssComparison": ".gnss",
    "compare_with_gnss": ".gnss",
    "JouError": "...errors",  # not public; importable from here as before the split
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)

__all__ = [
    "EkfNoise",
    "rotation_from_rpy",
    "T_BASE_IMU_HUSKY_TEST1",
    "imu_in_base",
    "unwrap_yaw",
    "imu_acceleration_means",
    "odometry_increments",
    "standstill_mask",
    "standstill_at",
    "estimate_gyro_bias",
    "GyroBias",
    "gyro_bias_uncertainty",
    "gyro_heading",
    "integrate_imu",
    "ekf_fuse",
    "fuse_closed_form",
    "fuse_odometry",
    "STANDARD_GRAVITY",
    "TRACK_COLUMNS",
    "SOURCES",
    "odometry_track",
    "imu_track",
    "sensor_tracks",
    "path_length",
    "track_errors",
    "THESIS_FINDINGS",
    "KEEP_TOLERANCE",
    "keeps_distance_and_heading",
    "keeps_distance",
    "tolerance_range",
    "tilt_from_acceleration_bias",
    "acceleration_bias",
    "navsat_to_enu",
    "gnss_windows",
    "GnssComparison",
    "compare_with_gnss",
]
