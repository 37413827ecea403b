"""The physics of paper eq. 1-5: planar model, constraints, constrained dynamics, impact map,
the prosthesis subsystem and the two-domain hybrid plant."""
