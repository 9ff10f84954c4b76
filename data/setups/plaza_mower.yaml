# CMU "Plaza" autonomous lawn mower against its RTK-GPS ground truth (SPEC §5).
# Bags: data/imported/plaza_mower/Plaza1.bag and Plaza2.bag, made by `make data` with
# `jou import plaza` from data/real/plaza_lawnmower_rtk/PlazaN.mat (see data/README.md).
# CAUTION: in both files the odometry is not independent of the ground truth (data/README.md):
# Plaza1's DR heading IS the GT heading and its distances are the GT step lengths; Plaza2's DR
# distances are the GT step lengths and its heading increments are exactly 0.985 x GT's - 6.97e-4
# rad per step. The legs' errors are therefore deterministic functions of the path, not the
# mower's odometry uncertainty: use these bags to exercise the pipeline on a real path with a known
# error law, not to characterise the mower.
name: plaza-mower
topics:
  odom_filtered: /odometry/filtered   # DR integrated from the null pose (encoders + gyro already fused)
  # no odom_raw: the files have no raw odometry, so the IMU-state rule cannot be applied
reference:
  kind: pose
  topic: /rtk/pose                    # GT, heading + init_heading_offset (pi for Plaza2)
  body_in_base: [0.0, 0.0, 0.0]       # GT is the robot's own pose (no separate tracked body)
  clock_offset: auto                  # GT is on DR's stamps already; the clock module finds 0.000 s
legs:
  split: distance
  # 10 m: Plaza1 (1859 m at a median 1.0 m/s) gives 183 legs of 10 s, Plaza2 (1354 m at 3.6 m/s)
  # 132 legs of 2.8 s; at 5 m Plaza2's legs last 1.4 s (14 samples).
  length: 10.0
groups:
  by: measured
  # vx: Plaza1 drives at 0.5-1.5 m/s (29 of its 10 m legs at 1.5-2.5), Plaza2 at 2.5-5 m/s.
  # vtheta: straight rows (|vθ| < 0.03 rad/s), gentle curves (0.03-0.1), turns (0.1-0.8).
  # 10 m legs per bin, Plaza1 at 0.5-1.5 m/s: 7 20 26 38 25 28; Plaza2 at 2.5-5 m/s: 21 24 30 41 1 14.
  vx_edges: [0.0, 0.5, 1.5, 2.5, 5.0]
  vtheta_edges: [-0.8, -0.3, -0.1, -0.03, 0.03, 0.1, 0.4]
