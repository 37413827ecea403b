# paper-hardware with a 2 ms neuromuscular delay on the human (docs/stability.md: an unstable gait)
human:
  rate_hz: 1000.0   # the delay line samples at the human's rate (paper-hardware's)
  delay_s: 0.002
