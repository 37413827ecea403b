"""Model-independent PD and the swing-phase knee laws (paper §IV, §V).

* ``pd_torque``: u = −K_p y − K_d ẏ on the output error (the paper's
  hardware baseline in stance, and its swing controller on hardware).
* ``swing_feedback_linearization``: the knee's acceleration set to
  ÿ_d − K_p y − K_d ẏ through the swing-phase subsystem dynamics
  D̄ q̈̄ + H̄ = B̄ u_s + F (no contact), the paper's simulated swing law.
  ÿ_d = y_d''(τ) τ̇² neglects τ̈, which the prosthesis cannot know in swing.
"""

from __future__ import annotations

import numpy as np

from drake_prosthesis.gait.bezier import desired_outputs
from drake_prosthesis.plant.planar_model import PlanarModel


def pd_torque(y: np.ndarray, y_dot: np.ndarray, kp: float, kd: float) -> np.ndarray:
    return -kp * np.asarray(y) - kd * np.asarray(y_dot)


def swing_outputs(q_joint: np.ndarray, v_joint: np.ndarray, alpha: np.ndarray, tau: float,
                  tau_dot: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y, ẏ and ÿ_d (= y_d'' τ̇²) of joint outputs against Bézier curves in τ."""
    yd, dyd, ddyd = desired_outputs(alpha, tau)
    return q_joint - yd, v_joint - dyd * tau_dot, ddyd * tau_dot**2


def swing_feedback_linearization(model: PlanarModel, q: np.ndarray, v: np.ndarray,
                                 joint_v_indices: list[int], qdd_desired: np.ndarray,
                                 force: np.ndarray) -> np.ndarray:
    """u_s giving the joints ``qdd_desired`` under D̄ q̈̄ + H̄ = B̄ u + F."""
    D, H, B = model.mass_matrix(q), model.bias(q, v), model.B
    S = np.zeros((len(joint_v_indices), model.nv))
    S[np.arange(len(joint_v_indices)), joint_v_indices] = 1.0
    A = S @ np.linalg.solve(D, B)
    c = S @ np.linalg.solve(D, force - H)
    return np.linalg.solve(A, qdd_desired - c)
