"""Constrained Euler-Lagrange dynamics of the paper's eq. 1-3.

    D(q) q̈ + H(q, q̇) = B u + J_hᵀ(q) λ_h          (1)
    J_h(q) q̈ + J̇_h(q, q̇) q̇ = 0                    (2)
    λ_h = (J_h D⁻¹ J_hᵀ)⁻¹ (J_h D⁻¹ (H − B u) − J̇_h q̇)   (3)

``solve_constrained`` solves (1)-(2) together as one KKT system (the same
solution as eq. 3, without forming D⁻¹), optionally with Baumgarte terms
that pull position and velocity residuals back to zero:
J_h q̈ = −J̇_h q̇ − 2α J_h q̇ − α² h.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_prosthesis.common.linalg import solve
from drake_prosthesis.plant.constraints import HolonomicConstraint, StackedConstraints, stack
from drake_prosthesis.plant.planar_model import PlanarModel


@dc.dataclass
class DynamicsTerms:
    """D, H, B at one state (eq. 1)."""

    D: np.ndarray
    H: np.ndarray
    B: np.ndarray


@dc.dataclass
class ConstrainedSolution:
    """q̈ and λ_h of eq. 1-3, with λ_h split by constraint name (F_f, λ_g, ...)."""

    vdot: np.ndarray
    lam: np.ndarray
    constraints: StackedConstraints

    def multiplier(self, name: str) -> np.ndarray:
        s = self.constraints.rows.get(name)
        return self.lam[s] if s is not None else np.zeros(0)


def dynamics_terms(model: PlanarModel, q: np.ndarray, v: np.ndarray) -> DynamicsTerms:
    return DynamicsTerms(model.mass_matrix(q), model.bias(q, v), model.B)


def solve_kkt(D: np.ndarray, J: np.ndarray, top: np.ndarray, bottom: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """(x, λ) with [D −Jᵀ; J 0][x; λ] = [top; bottom]: eq. 1-2 solved together for
    (q̈, λ_h), and the impact map's (q̇⁺, Λ). ``top``/``bottom`` may have columns
    (several right-hand sides at once)."""
    n, m = D.shape[0], J.shape[0]
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = D
    kkt[:n, n:] = -J.T
    kkt[n:, :n] = J
    sol = solve(kkt, np.concatenate([top, bottom]))
    return sol[:n], sol[n:]


def solve_constrained(model: PlanarModel, constraints: list[HolonomicConstraint],
                      q: np.ndarray, v: np.ndarray, u: np.ndarray,
                      baumgarte_rate: float = 0.0, external: np.ndarray | None = None
                      ) -> ConstrainedSolution:
    """q̈ and λ_h from [D −J_hᵀ; J_h 0][q̈; λ_h] = [B u − H + τ_ext; −J̇_h q̇ − stab]."""
    terms = dynamics_terms(model, q, v)
    c = stack(model, constraints, q, v)
    rhs_c = -c.Jdot_v
    if baumgarte_rate > 0.0 and c.J.shape[0]:
        a = baumgarte_rate
        rhs_c = rhs_c - 2.0 * a * (c.J @ v) - a * a * c.h
    generalized = terms.B @ u - terms.H
    if external is not None:
        generalized = generalized + external
    return ConstrainedSolution(*solve_kkt(terms.D, c.J, generalized, rhs_c), c)


def constraint_force_eq3(terms: DynamicsTerms, c: StackedConstraints, u: np.ndarray
                         ) -> np.ndarray:
    """λ_h by the paper's eq. 3 literally (for checking ``solve_constrained``)."""
    Dinv_JT = np.linalg.solve(terms.D, c.J.T)
    Dinv_rhs = np.linalg.solve(terms.D, terms.H - terms.B @ u)
    return np.linalg.solve(c.J @ Dinv_JT, c.J @ Dinv_rhs - c.Jdot_v)


@dc.dataclass
class AffineResponse:
    """q̈ = A u + a and λ_h = L u + l under the constraints (eq. 1-3): what
    feedback linearization through the constrained dynamics needs."""

    A: np.ndarray
    a: np.ndarray
    L: np.ndarray
    l: np.ndarray
    constraints: StackedConstraints


def affine_in_torque(model: PlanarModel, constraints: list[HolonomicConstraint],
                     q: np.ndarray, v: np.ndarray) -> AffineResponse:
    """The constrained accelerations and multipliers as affine functions of u.

    Computed once per state and constraint set (the human controller and the F_f
    oracle both need it at the same tick); the arrays are read-only.
    """
    return model.memoized(("affine_in_torque", tuple(constraints)),
                          lambda: _affine_in_torque(model, constraints, q, v), q, v)


def _affine_in_torque(model: PlanarModel, constraints: list[HolonomicConstraint],
                      q: np.ndarray, v: np.ndarray) -> AffineResponse:
    terms = dynamics_terms(model, q, v)
    c = stack(model, constraints, q, v)
    m, nu = c.J.shape[0], terms.B.shape[1]
    top = np.column_stack([terms.B, -terms.H])       # columns: per u, then the drift
    bottom = np.zeros((m, nu + 1))
    bottom[:, -1] = -c.Jdot_v
    x, lam = solve_kkt(terms.D, c.J, top, bottom)
    x.flags.writeable = lam.flags.writeable = False  # shared by the callers at this state
    return AffineResponse(x[:, :-1], x[:, -1], lam[:, :-1], lam[:, -1], c)
