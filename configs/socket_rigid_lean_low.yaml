# Issue 18: the rigid socket (the paper's) with the human's step-to-step speed regulation
# by torso lean (control/speed_regulation.py; docs/compliant_socket.md, "Speed regulation").
#   drake-prosthesis simulate --scenario paper-sim --controller id-clf-qp-ff --steps 20 \
#       --config configs/socket_rigid_lean_low.yaml
human:
  speed_regulation:
    kind: torso-lean
    kp: 0.3          # rad of lean per m/s of the last step's speed error (a lower-gain variant)
    ki: 0.1          # rad per m/s, summed over steps
    max_lean: 0.25   # rad
plant:
  socket:
    kind: rigid
