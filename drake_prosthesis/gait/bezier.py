"""Bézier polynomials of the desired outputs y_d(τ, α), τ ∈ [0, 1] (Westervelt et al.)."""

from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np


@lru_cache(maxsize=32)
def _binomials(degree: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(degree + 1)
    return np.array([comb(degree, int(i)) for i in k], dtype=float), k


def bernstein(degree: int, s: float) -> np.ndarray:
    """The degree+1 Bernstein basis values at s."""
    binom, k = _binomials(degree)
    return binom * s**k * (1.0 - s) ** (degree - k)


def bernstein_derivatives(degree: int, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Bernstein basis at s and its first two s-derivatives (degree ≥ 2), so that
    B = α b, B' = α b', B'' = α b'' (linear in α: what the gait optimization needs)."""
    b1 = np.zeros(degree + 1)
    b2 = np.zeros(degree + 1)
    low = degree * bernstein(degree - 1, s)
    b1[:-1] -= low
    b1[1:] += low
    low2 = degree * (degree - 1) * bernstein(degree - 2, s)
    b2[:-2] += low2
    b2[1:-1] -= 2 * low2
    b2[2:] += low2
    return bernstein(degree, s), b1, b2


def bezier(alpha: np.ndarray, s: float) -> np.ndarray:
    """B(s) = Σ_k α_k C(M, k) s^k (1 − s)^(M−k); ``alpha`` is (outputs, M + 1)."""
    alpha = np.atleast_2d(alpha)
    return alpha @ bernstein(alpha.shape[1] - 1, s)


def bezier_derivative_coefficients(alpha: np.ndarray) -> np.ndarray:
    """Coefficients of dB/ds, a Bézier polynomial of degree M − 1."""
    alpha = np.atleast_2d(alpha)
    return (alpha.shape[1] - 1) * np.diff(alpha, axis=1)


def bernstein_to_monomial(degree: int) -> np.ndarray:
    """M with Bernstein_k(s) = Σ_j M[k, j] s^j, so that B(s) = α M (1, s, …, s^degree)."""
    M = np.zeros((degree + 1, degree + 1))
    for k in range(degree + 1):
        for j in range(k, degree + 1):
            M[k, j] = comb(degree, k) * comb(degree - k, j - k) * (-1.0) ** (j - k)
    return M


class BezierCurves:
    """Bézier curves with their derivative coefficients computed once.

    ``evaluate`` uses the same polynomials in the power basis: B, B', B'' as
    one (3 · outputs) × (M + 1) matrix against (1, s, …, s^M), so one call is
    one power vector and one matrix product.
    """

    def __init__(self, alpha: np.ndarray):
        self.alpha = np.atleast_2d(np.asarray(alpha, dtype=float))
        self.d1 = bezier_derivative_coefficients(self.alpha)
        self.d2 = bezier_derivative_coefficients(self.d1)
        degree = self.alpha.shape[1] - 1
        c0 = self.alpha @ bernstein_to_monomial(degree)
        j = np.arange(degree + 1, dtype=float)
        c1 = np.zeros_like(c0)
        c1[:, :-1] = c0[:, 1:] * j[1:]       # d/ds Σ c_j s^j
        c2 = np.zeros_like(c0)
        c2[:, :-1] = c1[:, 1:] * j[1:]
        self._powers = np.arange(degree + 1)
        self._stacked = np.vstack([c0, c1, c2])
        self._n = self.alpha.shape[0]

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """B(s), B'(s), B''(s)."""
        values = self._stacked @ (float(s) ** self._powers)
        n = self._n
        return values[:n], values[n:2 * n], values[2 * n:]

    def evaluate_bernstein(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """B(s), B'(s), B''(s) in the Bernstein basis (the reference for ``evaluate``)."""
        return (self.alpha @ bernstein(self.alpha.shape[1] - 1, s),
                self.d1 @ bernstein(self.d1.shape[1] - 1, s),
                self.d2 @ bernstein(self.d2.shape[1] - 1, s))


def bezier_with_derivatives(alpha: np.ndarray | BezierCurves, s: float
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """B(s), B'(s), B''(s) of coefficients ``alpha`` (or of precomputed curves)."""
    curves = alpha if isinstance(alpha, BezierCurves) else BezierCurves(alpha)
    return curves.evaluate(s)


def desired_outputs(alpha: np.ndarray | BezierCurves, tau: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y_d(τ) and its first two τ-derivatives, with τ outside [0, 1] (the phase
    overshooting its ends before the guard fires) continued along the tangent
    of the nearer end: y_d and y_d' stay continuous there, y_d'' is zero, and
    the curve does not run off as the polynomial would."""
    s = min(max(tau, 0.0), 1.0)
    yd, dyd, ddyd = bezier_with_derivatives(alpha, s)
    if s != tau:
        yd, ddyd = yd + dyd * (tau - s), np.zeros_like(ddyd)
    return yd, dyd, ddyd


def fit_bezier(s: np.ndarray, y: np.ndarray, degree: int,
               fix_ends: bool = False) -> np.ndarray:
    """Least-squares Bézier coefficients (outputs, degree + 1) through samples y(s).

    ``y`` is (samples, outputs). With ``fix_ends`` the first and last
    coefficients equal the first and last samples (B(0), B(1) interpolate).
    """
    s = np.asarray(s, float)
    y = np.asarray(y, float).reshape(len(s), -1)
    A = np.array([bernstein(degree, si) for si in s])
    if not fix_ends:
        return np.linalg.lstsq(A, y, rcond=None)[0].T
    inner = A[:, 1:-1]
    rhs = y - np.outer(A[:, 0], y[0]) - np.outer(A[:, -1], y[-1])
    mid = np.linalg.lstsq(inner, rhs, rcond=None)[0]
    return np.vstack([y[0], mid, y[-1]]).T
