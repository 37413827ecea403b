"""The state-based phase variable τ(q) ∈ [0, 1] of each domain (paper §IV).

θ is the angle of the line from the stance foot's sole to the socket,
measured from the vertical (positive with the socket ahead of the foot):

    θ(q) = atan2(x_socket − x_sole, z_socket − z_sole),   τ = (θ − θ⁺) / (θ⁻ − θ⁺),

with θ⁺ at the start of the domain and θ⁻ at its guard. In prosthesis
stance (ps) both points are on the prosthesis, so the prosthesis computes τ
from its own states q̄ (paper §IV "Simulation Results"); in pns the stance
foot is the human's.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from drake_prosthesis.models.names import SOCKET_FRAME
from drake_prosthesis.plant.planar_model import PlanarModel


@dc.dataclass
class PhaseTerms:
    """τ, τ̇, ∂τ/∂q and the bias J̇_τ q̇ (so that τ̈ = J_τ q̈ + J̇_τ q̇)."""

    tau: float
    tau_dot: float
    J: np.ndarray
    Jdot_v: float


def stance_leg_angle(model: PlanarModel, q: np.ndarray, v: np.ndarray, stance_sole: str
                     ) -> tuple[float, float, np.ndarray, float]:
    """θ, θ̇, ∂θ/∂q, J̇_θ q̇ at (q, q̇)."""
    p_socket, J_socket, b_socket = model.point_kinematics(q, v, SOCKET_FRAME)
    p_sole, J_sole, b_sole = model.point_kinematics(q, v, stance_sole)
    r, J_r, b_r = p_socket - p_sole, J_socket - J_sole, b_socket - b_sole
    rx, rz = float(r[0]), float(r[1])
    n2 = rx * rx + rz * rz
    theta = math.atan2(rx, rz)
    J = (rz * J_r[0] - rx * J_r[1]) / n2
    r_dot = J_r @ v
    theta_dot = float(J @ v)
    bias = (rz * b_r[0] - rx * b_r[1]) / n2 - 2.0 * (rx * r_dot[0] + rz * r_dot[1]) * theta_dot / n2
    return theta, theta_dot, J, float(bias)


def phase(model: PlanarModel, q: np.ndarray, v: np.ndarray, stance_sole: str,
          theta_plus: float, theta_minus: float) -> PhaseTerms:
    """τ and its derivatives at (q, q̇)."""
    theta, theta_dot, J, bias = stance_leg_angle(model, q, v, stance_sole)
    scale = 1.0 / (theta_minus - theta_plus)
    return PhaseTerms((theta - theta_plus) * scale, theta_dot * scale, J * scale, bias * scale)
