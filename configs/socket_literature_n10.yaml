# Issue 18 item 2: socket_literature.yaml with the force estimator's eq. 12 average over N = 10
# ticks (10 ms at 1 kHz): does id-clf-qp-fest-ri's estimate, averaged, still take in the
# socket's fast mode? docs/compliant_socket.md (the estimator's diagnosis).
prosthesis:
  estimator_n: 10
plant:
  socket:
    kind: compliant
    stiffness: [20000.0, 20000.0, 350.0]
    damping: [10000.0, 10000.0, 175.0]
integrator:
  # The socket link (1.1 kg) on a 1e4 N s/m damper is a fast mode (~1e4 1/s): RK3's
  # error control at 1e-5 took ~350 s CPU per simulated second; 1e-3 takes ~140.
  accuracy: 0.001
