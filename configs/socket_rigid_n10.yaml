# Issue 18 item 2: the rigid socket (socket_rigid.yaml) with the force estimator's eq. 12
# average over N = 10 ticks: -fest-ri's baseline for socket_literature_n10 / socket_1e6_n10.
prosthesis:
  estimator_n: 10
plant:
  socket:
    kind: rigid
