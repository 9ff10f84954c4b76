# A robot followed by a robotic total station or a laser tracker locked on one prism
# (geometry_msgs/PointStamped in the instrument's frame, recorded in the robot's bag).
name: prism robot
topics:
  odom_filtered: /odom
  odom_raw: /wheel_odom
  imu: /imu/data
reference:
  kind: position
  topic: /total_station/prism
  point_in_base: [0.12, 0.0]   # the prism in base_link (m); or auto
  clock_offset: auto
legs:
  split: distance
  length: 1.0
groups:
  by: measured
  vx_edges: [0.05, 0.3, 0.6]
  vtheta_edges: [-1.0, -0.05, 0.05, 1.0]
