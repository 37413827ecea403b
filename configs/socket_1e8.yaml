# Issue 18: a compliant socket in the true plant (5000x the literature's stiffness).
# Translational stiffness 1e+08 N/m, rotational 1.75e+06 N m/rad (MyoLeg-OSL's ratio
# 350 N m/rad : 2e4 N/m kept), damping at MyoLeg-OSL's values, travel ±35 mm, ±35 mm, ±7 deg
# (plant/socket.py says which value is whose). docs/compliant_socket.md has the table:
#   drake-prosthesis simulate --scenario paper-sim --controller pd --steps 20 \
#       --config configs/socket_1e8.yaml
plant:
  socket:
    kind: compliant
    stiffness: [100000000.0, 100000000.0, 1750000.0]
    damping: [10000.0, 10000.0, 175.0]
integrator:
  # The socket link (1.1 kg) on a 1e4 N s/m damper is a fast mode (~1e4 1/s): RK3's
  # error control at 1e-5 took ~350 s CPU per simulated second; 1e-3 takes ~140.
  accuracy: 0.001
