"""Pure math every layer uses: SE(2)/SE(3) geometry and the triplet pose (:mod:`.geometry`), group
statistics (:mod:`.statistics`), linear algebra with the same bits on every machine (:mod:`.detlinalg`),
the standard error of autocorrelated samples (:mod:`.timeseries`) and the robot_pose_ekf-like fusion
of encoders and gyro (:mod:`.ekf`). No I/O; imports nothing else of jou_lib but :mod:`jou_lib.errors`.
"""
