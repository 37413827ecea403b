"""The torque a model-based swing law holds over a tick (beyond the paper; issue 17).

A model-based swing law (the swing feedback linearization, the swing ID-CLF-QP)
computes at the tick t_k the torque that gives the knee q̈ = ÿ_d − K_p y − K_d ẏ
*at t_k*, and the motor holds it until t_{k+1} = t_k + T (a zero-order hold;
T = 5 ms at the paper's 200 Hz, §V). The continuous law's torque u(t) keeps
changing over the hold (in late swing on the default gait by ≈ −170 Nm/s); the
held u(t_k) is the continuous law's torque T/2 late on average, a torque error
of ≈ −(T/2) u̇ that the output PD only answers with an error: measured on
paper-sim with only the swing torque held 5 ms, the knee runs 0.1° too flexed at
the end of the swing (docs/swing.md). The default gait's foot reaches the
ground grazing (0.4 mm above it over the last 1.5 % of τ), so that 0.1° lowers
the foot 0.3 mm, the strike comes at τ ≈ 0.985 instead of ≈ 1, the next stance
starts behind its θ⁺ (τ ≈ −0.008), and the gait slows stride after stride.

``swing_hold`` chooses the torque held:

* ``tick`` (the reference; the law as the paper's continuous simulation writes
  it): u(t_k).
* ``midpoint``: the law's torque extrapolated to the middle of the hold,
  u(t_k + T/2) ≈ u_k + ½ (u_k − u_{k−1}) from this tick's and the last tick's
  law torques (the law's own, before this compensation and the clip): the mean
  of a linearly changing torque over the hold, i.e. the ZOH's half-tick delay
  removed to first order. On a swing's first tick (no last torque of the law) it
  is u_k. As T → 0 both are the continuous law.
"""

from __future__ import annotations

import numpy as np

#: The torques a held swing law can hold (see the module docstring).
SWING_HOLDS = ("tick", "midpoint")


def held_swing_torque(u_now: np.ndarray, u_last: np.ndarray | None, hold: str) -> np.ndarray:
    """The torque to hold for a tick: the law's ``u_now`` (``hold = "tick"``, or no
    ``u_last``: the swing's first tick) or it extrapolated half a tick ahead from
    the last tick's law torque ``u_last`` ("midpoint")."""
    if hold not in SWING_HOLDS:
        raise ValueError(f"unknown swing hold '{hold}' (valid: {', '.join(SWING_HOLDS)})")
    u_now = np.asarray(u_now, dtype=float)
    if hold == "tick" or u_last is None:
        return u_now
    return u_now + 0.5 * (u_now - np.asarray(u_last, dtype=float))
