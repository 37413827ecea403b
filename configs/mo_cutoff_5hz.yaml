# The momentum observer at f_c = 5 Hz (paper-hardware's -mo-ri: docs/stability.md, session 6).
prosthesis:
  momentum_observer:
    cutoff_hz: 5
