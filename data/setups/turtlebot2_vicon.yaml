# PHIL TurtleBot 2 (Kobuki base) against a Vicon motion-capture reference (SPEC §5).
# Bags: data/imported/turtlebot2_vicon/trial_N.bag (N = 0, 1, 2, 3, 6, 8), made by `make data` with
# `jou import turtlebot` from data/real/phil_turtlebot2_vicon/trial_N (see data/README.md).
name: turtlebot2-vicon
topics:
  odom_filtered: /odometry/filtered   # jou_lib.ekf.fuse_odometry of /odom and the navX gyro, made at import
  odom_raw: /odom                     # wheel odometry from the Kobuki ticks, nominal kinematics
  imu: /imu/data                      # the navX, its clock aligned to the Kobuki's at import
  # no cmd_vel: the PHIL logs have no commands (groups are by measured velocity)
reference:
  kind: pose
  topic: /vicon/phil_turtlebot        # geometry_msgs/PoseStamped, on the mocap's own clock (frame / 100 s
                                      # from the first Kobuki stamp): not aligned in the bag
  # The Vicon object's pose in base_link, estimated from the motion (jou_lib.body_offset: the axle
  # midpoint has no lateral velocity; the wheel speed gives y), pooled over the six trials:
  # x -6.6 ± 1.7 mm, y +3.7 ± 0.8 mm, yaw -103.65 ± 0.38 deg (jackknife). Per trial the yaw ranges
  # from -105.6 to -101.5 deg (sd 1.4 deg over trials; trials 1, 2, 3, 6 within -104.6 … -104.1):
  # 1 deg of yaw error turns a 1 m leg by 17 mm sideways. dot-offsets-from-centroid.csv of the data
  # is about the AprilTags (phil_tag_*), not the robot's marker body, so it cannot state this.
  body_in_base: [-0.0066, 0.0037, -1.8090]
  clock_offset: auto                  # at import the clock module finds -0.174 … +0.038 s (data/README.md)
legs:
  split: distance
  # 0.5 m: the six trials have 36.6 m of wheel path in all, so 0.5 m legs give 68 legs, 1 m legs 32,
  # 1.5 m legs 22. At 0.5 m four groups below hold 12-13 legs and three more 4-6; at 1 m only four
  # groups hold 4 or more (4, 5, 5, 11).
  # Notebook 06 can hold out 1 m and 1.5 m legs for the distance-scaling (NEES) comparison.
  length: 0.5
groups:
  by: measured
  # vx: the robot drives at 0.2-0.3 m/s forward (trial 3 backward at about 0.2 m/s) and turns on the
  # spot (legs with |vx| < 0.1 m/s: a turn on the spot adds time, not path). vtheta: straight
  # (|vθ| < 0.1), arcs (0.1-0.45 rad/s, the circles of trials 0 and 1), turns on the spot (0.45-1).
  # Counts of 0.5 m legs per bin (rows vx, columns vtheta): forward 6 1 13 13 12, slow 0 4 1 5 0,
  # backward 0 0 13 0 0.
  vx_edges: [-0.5, -0.1, 0.1, 0.5]
  vtheta_edges: [-1.0, -0.45, -0.1, 0.1, 0.45, 1.0]
# The wheel odometry's nominal kinematics (/odom is integrated from the Kobuki ticks at import with
# kobuki_core's constants, jou_lib.importers.kobuki.KOBUKI): jou calibrate's multipliers refer to
# them, and corrected ones can be imported again (jou import turtlebot --radii L R --track M).
wheels:
  track: 0.230
  radii: [0.035, 0.035]
  ticks_per_rev: 2578.33
  imported_by: jou import turtlebot
