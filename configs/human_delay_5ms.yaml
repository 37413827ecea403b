# paper-hardware with a 5 ms neuromuscular delay on the human (docs/estimated_force.md: falls at step 3)
human:
  delay_s: 0.005
