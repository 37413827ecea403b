# paper-hardware with the socket IMU; the swing feedback linearization on the IMU's base
# acceleration (docs/swing.md).
prosthesis:
  swing: feedback-linearization
  swing_force: imu
  hardware:
    imu:
      enabled: true
