"""The rapidly exponentially stabilizing CLF of paper §III-A (Ames et al. 2014).

On the feedback-linearized output dynamics ξ̇ = F ξ + G ν, ξ = (y, ẏ),
P solves the CARE  Fᵀ P + P F − P G Gᵀ P + Q = 0, and

    V_ε(ξ) = ξᵀ P_ε ξ,   P_ε = diag(I/ε, I) P diag(I/ε, I),
    V̇_ε = L_F V + L_G V ν ≤ −(γ/ε) V,   γ = λ_min(Q) / λ_max(P),
    L_F V = ξᵀ (Fᵀ P_ε + P_ε F) ξ,   L_G V = 2 ξᵀ P_ε G,

with the bounds of eq. 6: c̄₁ ‖ξ‖² ≤ V_ε ≤ (c̄₂/ε²) ‖ξ‖², c̄₁ = λ_min(P),
c̄₂ = λ_max(P), c̄₃ = γ. The matching PD law ν_pd = −(K_p/ε²) y − (K_d/ε) ẏ
with (K_p, K_d) = Gᵀ P meets the condition with equality margin.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import ContinuousAlgebraicRiccatiEquation


class RESCLF:
    """RES-CLF for ``n`` outputs with weight ``Q`` (2n × 2n) and rate parameter ε."""

    def __init__(self, n: int, epsilon: float, Q: np.ndarray | None = None):
        if not 0.0 < epsilon < 1.0:
            raise ValueError(f"epsilon must lie in (0, 1), got {epsilon}")
        self.n, self.epsilon = n, epsilon
        I, Z = np.eye(n), np.zeros((n, n))
        self.F = np.block([[Z, I], [Z, Z]])
        self.G = np.vstack([Z, I])
        self.Q = np.eye(2 * n) if Q is None else np.asarray(Q, float)
        self.P = ContinuousAlgebraicRiccatiEquation(self.F, self.G, self.Q, np.eye(n))
        scale = np.diag(np.concatenate([np.full(n, 1.0 / epsilon), np.ones(n)]))
        self.P_eps = scale @ self.P @ scale
        eig_P = np.linalg.eigvalsh(self.P)
        self.c1, self.c2 = float(eig_P[0]), float(eig_P[-1])
        self.gamma = float(np.linalg.eigvalsh(self.Q)[0] / self.c2)
        K = self.G.T @ self.P
        self.Kp = K[:, :n] / epsilon**2
        self.Kd = K[:, n:] / epsilon
        self._LF = self.F.T @ self.P_eps + self.P_eps @ self.F

    @property
    def rate(self) -> float:
        """γ/ε, the exponential rate the CLF condition asks of V."""
        return self.gamma / self.epsilon

    def care_residual(self) -> float:
        P, F, G, Q = self.P, self.F, self.G, self.Q
        return float(np.abs(F.T @ P + P @ F - P @ G @ G.T @ P + Q).max())

    def V(self, xi: np.ndarray) -> float:
        return float(xi @ self.P_eps @ xi)

    def LfV(self, xi: np.ndarray) -> float:
        return float(xi @ self._LF @ xi)

    def LgV(self, xi: np.ndarray) -> np.ndarray:
        return 2.0 * xi @ self.P_eps @ self.G

    def terms(self, xi: np.ndarray) -> tuple[float, float, np.ndarray]:
        """V, L_F V and L_G V at ξ (one pass: P_ε ξ computed once)."""
        P_xi = self.P_eps @ xi
        return float(xi @ P_xi), float(xi @ self._LF @ xi), 2.0 * (self.G.T @ P_xi)

    def nu_pd(self, y: np.ndarray, y_dot: np.ndarray) -> np.ndarray:
        """ν_pd = −(K_p/ε²) y − (K_d/ε) ẏ."""
        return -self.Kp @ y - self.Kd @ y_dot
