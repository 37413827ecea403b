# Issue 18: the rigid socket (the default; the paper's q_f = 0), for the stiffness table.
plant:
  socket:
    kind: rigid
