"""Importers: other robots' logs turned into ROS1 bags with standard messages and a setup file (SPEC §5).

Each importer is the path a user would take with their own logs: readers of the native files
(which name the file and line of any bad input) kept apart from pure conversions, then
:func:`jou_lib.io.bags.write_bag` and a setup file that jou's commands read.

=====================  ==========================================================================
module                 what
=====================  ==========================================================================
:mod:`.ticks`          wheel-encoder ticks of any differential drive (CSV) → ``nav_msgs/Odometry``
:mod:`.motive`         OptiTrack Motive CSV exports (rigid bodies, Y up) → a motion-capture track
:mod:`.vicon`          Vicon CSV exports (Objects/Segments; helical or Euler XYZ) → ``PoseStamped``
:mod:`.tum_pair`       a pair of TUM files (odometry, reference) → bag
:mod:`.reference`      the reference of an import, its clock, the bag and the setup written together
:mod:`.kobuki`         Kobuki wheel ticks (uint16, wrapping) → differential-drive wheel odometry
:mod:`.navx`           navX IMU logs of a RoboRIO (deg/s, g, FPGA clock) → ``sensor_msgs/Imu``
:mod:`.turtlebot`      one PHIL TurtleBot 2 trial → bag (odom_raw, odom_filtered, imu, reference)
:mod:`.plaza`          CMU Plaza lawn-mower ``.mat`` files → bag (odom_filtered, reference)
:mod:`.setup_yaml`     the setup files written beside the bags
=====================  ==========================================================================

Shared: :mod:`._time` (what a time column means: stated, or refused), :mod:`._mocap` (a tracked
body and the Y-up → Z-up conversion), :mod:`._outputs` (both outputs checked before any work,
written all-or-nothing), :mod:`.arcs` (dead reckoning as exact arcs).

The command line: ``jou import KIND …`` with KIND ``turtlebot``, ``plaza``, ``ticks``,
``motive``, ``vicon`` or ``tum`` (docs/commands.md).
"""

from __future__ import annotations

__all__ = ["ticks", "motive", "vicon", "tum_pair", "reference", "kobuki", "navx", "turtlebot", "plaza", "setup_yaml"]
