# The paper's simulation with the prosthesis controller (and its force
# estimator) at 50 kHz instead of 1 kHz: the "high enough frequency" at which
# ID-CLF-QP+F_est reproduces the paper's claims in this model (README, status).
#   drake-prosthesis simulate --scenario paper-sim --controller id-clf-qp-fest \
#       --steps 20 --config configs/paper_sim_50khz.yaml      # about 10 minutes
prosthesis:
  rate_hz: 50000.0
