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

from drake_prosthesis.gait.bezier import BezierCurves, desired_outputs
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


def output_terms(model: PlanarModel, q: np.ndarray, v: np.ndarray, joints: list[str],
                 alpha: np.ndarray | BezierCurves, stance_sole: str, theta_plus: float,
                 theta_minus: float) -> OutputTerms:
    """Outputs of the joints ``joints`` against Bézier coefficients ``alpha`` (an
    array, or ``BezierCurves`` with their derivatives precomputed)."""
    model.set_state(q, v)
    ph = model.memoized(("phase", stance_sole, theta_plus, theta_minus),
                        lambda: phase(model, stance_sole, theta_plus, theta_minus, v))
    yd, dyd, ddyd = desired_outputs(alpha, ph.tau)
    q_rows, v_rows = model.coordinate_indices(tuple(joints))
    ya = q[q_rows]
    J = np.outer(-dyd, ph.J)
    J[np.arange(len(joints)), v_rows] += 1.0         # ∂y_a/∂q: the joints' own rows
    y = ya - yd
    y_dot = J @ v
    Jdot_v = -ddyd * ph.tau_dot**2 - dyd * ph.Jdot_v
    return OutputTerms(y, y_dot, J, Jdot_v, yd, ph.tau, ph.tau_dot)
