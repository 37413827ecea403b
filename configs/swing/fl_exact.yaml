# paper-hardware (no IMU), or paper-sim; the swing feedback linearization with the exact
# F_f of the oracle (simulation-only; docs/swing.md).
prosthesis:
  swing: feedback-linearization
  swing_force: exact
