# paper-hardware with a 2 ms neuromuscular delay on the human (docs/stability.md: an unstable gait)
human:
  delay_s: 0.002
