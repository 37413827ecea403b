"""Outputs y = y_a(q) − y_d(τ(q), α) and the terms of eq. "yddot" (paper §III-A).

The actual outputs are joint angles; the desired ones are Bézier polynomials
in τ. For position-modulating outputs ÿ = J_y q̈ + J̇_y q̇ with

    J_y = ∂y_a/∂q − y_d'(τ) J_τ,
    J̇_y q̇ = −y_d''(τ) τ̇² − y_d'(τ) J̇_τ q̇.

Outside [0, 1] (τ overshoots its end before the foot-strike guard fires) the
desired outputs continue along the tangent at the nearer end
(``bezier.desired_outputs``), so y and ẏ have no jump at τ = 1. (Holding
y_d constant there made ẏ jump by the joint's whole velocity: V jumped 10⁴×
and the QP saturated the knee on the ticks between τ = 1 and the strike,
measured at a 50 kHz controller.)
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_prosthesis.gait.bezier import desired_outputs
from drake_prosthesis.gait.gait_file import DomainGait
from drake_prosthesis.gait.phase_variable import phase
from drake_prosthesis.plant.planar_model import PlanarModel


@dc.dataclass
class OutputTerms:
    """y, ẏ, J_y, J̇_y q̇ and the desired values, at one state."""

    y: np.ndarray
    y_dot: np.ndarray
    J: np.ndarray
    Jdot_v: np.ndarray
    y_desired: np.ndarray
    tau: float
    tau_dot: float = 0.0


def output_terms(model: PlanarModel, q: np.ndarray, v: np.ndarray, domain: DomainGait
                 ) -> OutputTerms:
    """The outputs of ``domain`` (its joints against its Bézier curves, in its phase
    variable) at (q, q̇)."""
    key = ("phase", domain.stance_foot, domain.theta_plus, domain.theta_minus)
    ph = model.memoized(key, lambda: phase(model, q, v, domain.stance_foot, domain.theta_plus,
                                           domain.theta_minus), q, v)
    yd, dyd, ddyd = desired_outputs(domain.curves, ph.tau)
    q_rows, v_rows = model.coordinate_indices(tuple(domain.outputs))
    ya = q[q_rows]
    J = np.outer(-dyd, ph.J)
    J[np.arange(len(domain.outputs)), v_rows] += 1.0   # ∂y_a/∂q: the joints' own rows
    y = ya - yd
    y_dot = J @ v
    Jdot_v = -ddyd * ph.tau_dot**2 - dyd * ph.Jdot_v
    return OutputTerms(y, y_dot, J, Jdot_v, yd, ph.tau, ph.tau_dot)
