# An outdoor robot with wheel or EKF odometry and an RTK-GNSS receiver recorded in the same bag
# (sensor_msgs/NavSatFix; for nmea_navsat_driver's nmea_msgs/Sentence give its topic instead).
# Both stamped by the robot's clock: only a read latency to find (clock_offset: auto).
name: rtk robot
topics:
  odom_filtered: /odometry/filtered
reference:
  kind: position
  topic: /gps/fix
  point_in_base: auto      # the antenna in base_link, from the turns; or [x, y] in m
  clock_offset: auto       # the receiver's read latency
  fix: rtk_fixed           # NMEA: RTK fixed only (float: also RTK float)
  max_sigma: 0.05          # m: drop fixes whose stated horizontal 1 sigma is larger
session:
  one_clock: true          # the receiver is read by the robot's computer: one latency for all bags of a session
legs:
  split: distance
  length: 4.0              # m: centimetre RTK noise needs legs of metres
groups:
  by: measured
  vx_edges: [0.05, 0.3, 0.6, 1.0]
  vtheta_edges: [-0.5, -0.05, 0.05, 0.5]
