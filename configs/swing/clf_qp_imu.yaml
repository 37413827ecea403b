# paper-hardware with the socket IMU; the swing ID-CLF-QP on the IMU's base acceleration
# (docs/swing.md). The torque hold is the scenario's (swing_hold: midpoint). The swing
# RES-CLF's epsilon 0.025 and the knee 0.25 deg more extended at the strike (a late-swing
# clearance against the default gait's grazing strike) are the settings that walk 20 steps.
prosthesis:
  swing: clf-qp
  swing_force: imu
  swing_epsilon: 0.025
  swing_knee_end_offset_deg: -0.25
  hardware:
    imu:
      enabled: true
