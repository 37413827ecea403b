"""The prosthesis subsystem model of eq. 4-5 and the map T(x) = 𝒳 into it.

    D̄(q̄) q̈̄ + H̄(q̄, q̄̇) = B̄ u_s + J̄_hᵀ(q̄) λ̄_h + J̄_fᵀ(q̄) F_f      (4)
    J̄_h q̈̄ + J̄̇_h q̄̇ = 0                                              (5)

q̄ = (q̄_B, q_s): the socket's world x, z and pitch, then the prosthesis
joints. F_f enters through J̄_f, the Jacobian of the socket frame's twist
expressed in the socket frame, so that F_f = (F_x, F_z, M_y) is the
wrench the human applies to the prosthesis at the socket in the socket
frame: the same numbers as the full model's interface multiplier.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_prosthesis.models.names import (
    BASE_JOINTS,
    PROSTHESIS_JOINTS,
    PROSTHESIS_SOLE,
    SOCKET_FRAME,
)
from drake_prosthesis.plant.constraints import PointContact, stack
from drake_prosthesis.plant.flat_foot import FOOT_MODELS, flat_foot_contact
from drake_prosthesis.plant.planar_model import PlanarModel


@dc.dataclass
class SubsystemState:
    """q̄, q̄̇ (and q̈̄ when known) of the prosthesis subsystem."""

    q: np.ndarray
    v: np.ndarray
    vdot: np.ndarray | None = None


class ProsthesisSubsystem:
    """Eq. 4-5 on the generated ``prosthesis`` model (floating base at the socket).

    ``foot``: the stance foot of eq. 5, "point" (its sole pinned, the paper's
    simulation) or "flat" (heel and toe held, the hardware's; ``plant.flat_foot``;
    a model with the ankle).
    """

    def __init__(self, model: PlanarModel, foot: str = "point"):
        self.model = model
        self.joints = [j for j in PROSTHESIS_JOINTS if model.has_joint(j)]
        self.q_order = [model.q_index(j) for j in (*BASE_JOINTS, *self.joints)]
        if foot not in FOOT_MODELS:
            raise ValueError(f"foot must be one of {FOOT_MODELS}, not {foot!r}")
        self.foot = foot
        self._flat = flat_foot_contact(model, "prosthesis") if foot == "flat" else None

    def interaction_jacobian(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """J̄_f(q̄): 3 × η̄, rows (F_x, F_z, M_y) in the socket frame."""
        return self.model.frame_twist_jacobian(q, SOCKET_FRAME, expressed_in=SOCKET_FRAME)

    def stance_constraints(self, anchor=(0.0, 0.0), point: str = PROSTHESIS_SOLE):
        """The stance foot's holonomic constraint of eq. 5 (ps domain)."""
        if self._flat is not None:
            return [dc.replace(self._flat, anchor=(float(anchor[0]), float(anchor[1])))]
        return [PointContact(point, anchor)]

    def dynamics_residual(self, s: SubsystemState, u_s: np.ndarray, lam_h: np.ndarray,
                          F_f: np.ndarray, stance: bool) -> np.ndarray:
        """D̄ q̈̄ + H̄ − B̄ u_s − J̄_hᵀ λ̄_h − J̄_fᵀ F_f (zero when eq. 4 holds)."""
        m = self.model
        r = m.mass_matrix(s.q) @ s.vdot + m.bias(s.q, s.v) - m.B @ u_s
        if stance:
            c = stack(m, self.stance_constraints(), s.q, s.v)
            r -= c.J.T @ lam_h
        return r - self.interaction_jacobian(s.q, s.v).T @ F_f


def subsystem_state_from_full(full: PlanarModel, sub: PlanarModel, q: np.ndarray,
                              v: np.ndarray, vdot: np.ndarray | None = None
                              ) -> SubsystemState:
    """T(x): the subsystem's q̄, q̄̇ (and q̈̄) from a full-model state.

    The base is the socket frame's world pose and twist; the prosthesis
    joints are copied. This is the map the paper's eq. 4-5 are equivalent
    under; a prosthesis obtains the same numbers from its own sensors.
    """
    qb = np.zeros(sub.nq)
    vb = np.zeros(sub.nv)
    p = full.point_position(q, SOCKET_FRAME)
    J = full.frame_twist_jacobian(q, SOCKET_FRAME)
    base_q = [p[0], p[1], full.frame_pitch(q, SOCKET_FRAME)]
    base_v = J @ v
    for i, joint in enumerate(BASE_JOINTS):
        qb[sub.q_index(joint)] = base_q[i]
        vb[sub.v_index(joint)] = base_v[i]
    joints = [j for j in PROSTHESIS_JOINTS if sub.has_joint(j)]
    for joint in joints:
        qb[sub.q_index(joint)] = q[full.q_index(joint)]
        vb[sub.v_index(joint)] = v[full.v_index(joint)]
    ab = None
    if vdot is not None:
        ab = np.zeros(sub.nv)
        base_a = J @ vdot + full.frame_bias_acceleration(q, v, SOCKET_FRAME)
        for i, joint in enumerate(BASE_JOINTS):
            ab[sub.v_index(joint)] = base_a[i]
        for joint in joints:
            ab[sub.v_index(joint)] = vdot[full.v_index(joint)]
    return SubsystemState(qb, vb, ab)
