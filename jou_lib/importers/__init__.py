"""Importers: other robots' logs turned into ROS1 bags with standard messages and a setup file (SPEC §5).

Each importer is the path a user would take with their own logs: readers of the native files
(which name the file and line of any bad input) kept apart from pure conversions, then
:func:`jou_lib.io.bags.write_bag` and a setup file that jou's commands read.

=====================  ==========================================================================
module                 what
=====================  ==========================================================================
:mod:`.kobuki`         Kobuki wheel ticks (uint16, wrapping) → differential-drive wheel odometry
:mod:`.navx`           navX IMU logs of a RoboRIO (deg/s, g, FPGA clock) → ``sensor_msgs/Imu``
:mod:`.vicon`          Vicon CSV exports (helical angles, mm, frame numbers) → ``PoseStamped``
:mod:`.turtlebot`      one PHIL TurtleBot 2 trial → bag (odom_raw, odom_filtered, imu, reference)
:mod:`.plaza`          CMU Plaza lawn-mower ``.mat`` files → bag (odom_filtered, reference)
:mod:`.setup_yaml`     the setup files written beside the bags
=====================  ==========================================================================

The command line: ``jou import turtlebot TRIAL_DIR --out BAG [--setup-out SETUP.yaml]`` and
``jou import plaza FILE.mat --out BAG [--setup-out SETUP.yaml]``.
"""

from __future__ import annotations

__all__ = ["kobuki", "navx", "vicon", "turtlebot", "plaza", "setup_yaml"]
