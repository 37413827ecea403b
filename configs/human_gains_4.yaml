# the human's output gains lowered 25x in kp, 5x in kd (omega 4 rad/s, critically damped;
# default 400, 40): docs/stability.md
human:
  kp: 16.0
  kd: 8.0
