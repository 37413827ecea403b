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


def bezier(alpha: np.ndarray, s: float) -> np.ndarray:
    """B(s) = Σ_k α_k C(M, k) s^k (1 − s)^(M−k); ``alpha`` is (outputs, M + 1)."""
    alpha = np.atleast_2d(alpha)
    return alpha @ bernstein(alpha.shape[1] - 1, s)


def bezier_derivative_coefficients(alpha: np.ndarray) -> np.ndarray:
    """Coefficients of dB/ds, a Bézier polynomial of degree M − 1."""
    alpha = np.atleast_2d(alpha)
    return (alpha.shape[1] - 1) * np.diff(alpha, axis=1)


class BezierCurves:
    """Bézier curves with their derivative coefficients computed once."""

    def __init__(self, alpha: np.ndarray):
        self.alpha = np.atleast_2d(np.asarray(alpha, dtype=float))
        self.d1 = bezier_derivative_coefficients(self.alpha)
        self.d2 = bezier_derivative_coefficients(self.d1)

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """B(s), B'(s), B''(s)."""
        return (self.alpha @ bernstein(self.alpha.shape[1] - 1, s),
                self.d1 @ bernstein(self.d1.shape[1] - 1, s),
                self.d2 @ bernstein(self.d2.shape[1] - 1, s))


def bezier_with_derivatives(alpha: np.ndarray | BezierCurves, s: float
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """B(s), B'(s), B''(s) of coefficients ``alpha`` (or of precomputed curves)."""
    curves = alpha if isinstance(alpha, BezierCurves) else BezierCurves(alpha)
    return curves.evaluate(s)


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
