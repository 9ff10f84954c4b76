# The thesis's published quadratic model (§6.4.3): X(0.5 m/s) of eq. (6.31) with its residuals (6.32),
# X(-0.5 m/s) of eq. (6.33) with its residuals (6.34). Transcribed digit for digit as printed,
# misprints included (they are examined in notebooks/04_quadratic_fit.ipynb; see data/README.md).
# Y = a*vtheta**2 + b*vtheta + c per d0 = 3 m; units: e_x, e_y in m, e_theta in rad, c_* in m^2, m*rad, rad^2
# (a per (rad/s)^2, b per rad/s). Residuals (4.67): sums of squared errors (m^2, rad^2; m^4, m^2 rad^2, rad^4).
d0: 3.0
source: "thesis eqs. (6.31)-(6.34)"
forward:     # vx = +0.5 m/s
  coefficients:
    e_x: [-1.4798, -0.0983, 0.0512]
    e_y: [-0.1538, -0.8210, -0.0114]
    e_theta: [-0.1099, -0.0311, -0.0101]
    c_xx: [345.325e-6, 62.251e-6, 5.593e-6]
    c_xy: [177.028e-6, 33.620e-6, -0.867e-6]
    c_xtheta: [197.523e-6, 20.892e-6, -2.125e-6]
    c_yy: [-173.266e-6, 33.546e-6, 28.874e-6]
    c_ytheta: [-171.513e-6, 8.618e-6, 14.279e-6]
    c_thetatheta: [-899.730e-6, 3.848e-6, 29.987e-6]
  residuals:
    e_x: 24.128e-6
    e_y: 24.367e-6
    e_theta: 28.067e-6
    c_xx: 74.785e-12
    c_xy: 2.719e-12
    c_xtheta: 2.226e-12
    c_yy: 1.338e-12
    c_ytheta: 3.801e-12
    c_thetatheta: 321.006e-12
  vtheta: [0.0, 0.1, 0.2, -0.2]
backward:    # vx = -0.5 m/s
  coefficients:
    e_x: [-3.6423, 0.0483, -0.0466]
    e_y: [0.0036, -0.7654, -0.0166]
    e_theta: [-0.0816, 0.0154, -0.0096]
    c_xx: [184.040e-6, -22.959e-6, 12.971e-6]
    c_xy: [-22.473e-6, 32.546e-6, -2.264e-6]
    c_xtheta: [-312.181e-6, -13.624e-6, 8.403e-6]
    c_yy: [312.538e-6, -1.896e-6, 13.125e-6]
    c_ytheta: [13.634e-6, -7.166e-6, -9.074e-6]
    c_thetatheta: [77.413e-6, 3.734e-6, 24.129e-6]
  residuals:
    e_x: 22.608e-6
    e_y: 347.429e-6
    e_theta: 40.689e-6
    c_xx: 7.454e-12
    c_xy: 4.543e-12
    c_xtheta: 19.788e-12
    c_yy: 0.016e-12
    c_ytheta: 8.110e-12
    c_thetatheta: 73.170e-12
  vtheta: [0.0, -0.1, -0.2, 0.2]
