# the human kd lowered to 6 (kp 400): docs/stability.md, the kd family past |lambda| = 1
human:
  kp: 400.0
  kd: 6.0
