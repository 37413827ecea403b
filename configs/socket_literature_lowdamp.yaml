# Issue 18 item 2 (diagnosis): MyoLeg-OSL's socket stiffness with a tenth of its damping
# (1e3 N s/m, 1e3 N s/m, 17.5 N m s/rad). At the literature's damping PD and -ff fall at
# steps 3 and 5 with the socket's dampers taking 19-53 J per prosthesis stance; does the
# walk last longer when they take less? docs/compliant_socket.md (20 steps):
#   drake-prosthesis simulate --scenario paper-sim --controller id-clf-qp-ff --steps 20 \
#       --config configs/socket_literature_lowdamp.yaml
plant:
  socket:
    kind: compliant
    stiffness: [20000.0, 20000.0, 350.0]
    damping: [1000.0, 1000.0, 17.5]
integrator:
  accuracy: 0.001
