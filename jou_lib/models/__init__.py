"""Models of the odometry's error, pure math on top of :mod:`jou_lib.core`: the thesis's quadratic
velocity model (:mod:`.quadratic`, eqs. 4.57–4.68), the physical model (:mod:`.physical`: lever arm,
scale, drift, per-metre noise compounded on SE(2)), the lever-arm fits (:mod:`.lever_arm`), the §7
accumulator (:mod:`.accumulator`) and the model in ROS's covariance layout (:mod:`.ros_covariance`).
No I/O.
"""
