# the human's output gains lowered: omega 8 rad/s, critically damped (default 400, 40 = omega 20)
human:
  kp: 64.0
  kd: 16.0
