# paper-hardware with a 5 ms neuromuscular delay on the human (docs/estimated_force.md: falls at step 3)
human:
  rate_hz: 1000.0   # the delay line samples at the human's rate (paper-hardware's)
  delay_s: 0.005
