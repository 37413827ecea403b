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

import dataclasses as dc

import numpy as np

from drake_prosthesis.gait.gait_file import DomainGait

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


def offset_swing_knee_end(gait: DomainGait, offset_rad: float) -> DomainGait:
    """The swing gait with the knee's last two Bézier coefficients moved by
    ``offset_rad``: y_d + δ (b_{M−1} + b_M)(τ) = y_d + δ τ^{M−1} (M − (M − 1) τ), zero
    with zero slope through early swing (3.5 % of δ at τ = 0.5, 50 % at 0.8), δ at the
    strike, the strike's knee rate unchanged. Negative δ extends the knee in late
    swing: with the shank ahead of vertical there, that lifts the foot (≈ 0.16 m/rad on
    the default gait), a clearance against the grazing strike
    (``swing_knee_end_offset_deg``; 0 = the gait as designed, the reference)."""
    if offset_rad == 0.0 or "prosthesis_knee" not in gait.outputs:
        return gait
    rows = [list(r) for r in gait.bezier]
    knee = rows[gait.outputs.index("prosthesis_knee")]
    knee[-2] += offset_rad
    knee[-1] += offset_rad
    return dc.replace(gait, bezier=rows)
