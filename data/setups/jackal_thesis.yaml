# The thesis's Clearpath Jackal in the Leica lab (SPEC §5): the default setup of every jou command.
# Topic names: the thesis (§3.1.3, §5.1); the Vive, guidance and Leica topics and their message types
# are the project's choice (the thesis does not name them; see data/README.md).
name: jackal-thesis
topics:
  odom_filtered: /odometry/filtered               # nav_msgs/Odometry, ≈ 50 Hz (robot_pose_ekf: encoders + IMU gyro)
  odom_raw: /jackal_velocity_controller/odom      # nav_msgs/Odometry, ≈ 50 Hz (diff_drive_controller)
  imu: /imu/data                                  # sensor_msgs/Imu, ≈ 76 Hz
  cmd_vel: /cmd_vel                               # geometry_msgs/Twist, as commanded
  vive: /vive/pose                                # geometry_msgs/PoseStamped: T_V_T, the tracker in the Vive frame
  guidance: /guidance/reflectors                  # geometry_msgs/PoseArray: the six estimated reflectors in L (4.44)
reference:
  kind: triplets
  topic: /leica/reflectors                        # geometry_msgs/PoseArray: the facing triplet measured in L
  # base_link (x forward, y left, z up; origin at the centre of rotation on the floor), m.
  # Per side: front, rear (the vector rear -> front is the heading, 4.49) and the position reflector (4.47);
  # the position reflector is not at the centre of rotation: that is the lever arm notebook 05 studies.
  reflectors:
    LEFT:  [[0.20, 0.22, 0.30], [-0.20, 0.22, 0.30], [-0.10, 0.22, 0.36]]
    RIGHT: [[0.20, -0.22, 0.30], [-0.20, -0.22, 0.30], [-0.10, -0.22, 0.36]]
  layout_tolerance: 0.005                         # m: a measured triplet must match this layout
legs:
  split: events                                   # a leg runs from one Leica measurement to the next
  length: 3.0                                     # m: d0, the leg length of experiment 3
groups:
  by: command                                     # the leg's median cmd_vel, rounded to 1e-3
vive:
  tracker_in_base: [0.0, 0.0, 0.45, 0.0, 0.0, 0.0]  # x y z (m) roll pitch yaw (rad): on a mast above the centre
