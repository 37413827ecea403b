# Issue 18: the compliant socket (MyoLeg-OSL's values) with the human's step-to-step speed regulation
# by torso lean (control/speed_regulation.py; docs/compliant_socket.md, "Speed regulation").
#   drake-prosthesis simulate --scenario paper-sim --controller id-clf-qp-ff --steps 20 \
#       --config configs/socket_literature_lean.yaml
human:
  speed_regulation:
    kind: torso-lean
    kp: 0.5          # rad of lean per m/s of the last step's speed error
    ki: 0.25         # rad per m/s, summed over steps
    max_lean: 0.25   # rad
plant:
  socket:
    kind: compliant
    stiffness: [20000.0, 20000.0, 350.0]
    damping: [10000.0, 10000.0, 175.0]
integrator:
  # The socket link's fast mode (docs/compliant_socket.md, "The cost of a compliant run").
  accuracy: 0.001
