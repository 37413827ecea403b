# the human's output gains lowered 100x in kp, 10x in kd (omega 2 rad/s, critically damped;
# default 400, 40): docs/stability.md, an unstable stride map
human:
  kp: 4.0
  kd: 4.0
