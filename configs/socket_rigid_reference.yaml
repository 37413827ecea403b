# Issue 18: the rigid socket on the reference KKT path at the compliant runs' integrator
# accuracy (isolates the socket's compliance from the path and the accuracy).
plant:
  dynamics: reference
  socket:
    kind: rigid
integrator:
  accuracy: 0.001
