# paper-hardware (no IMU); the swing ID-CLF-QP with the exact F_f of the oracle
# (simulation-only: the reference for model-based swing with a perfect force; docs/swing.md).
prosthesis:
  swing: clf-qp
  swing_force: exact
