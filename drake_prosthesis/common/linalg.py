"""A small dense solve without NumPy's per-call overhead, for the in-loop systems.

``np.linalg.solve`` on a 3 × 3 to 17 × 17 system costs ~10-20 µs of Python and ufunc
machinery around a LAPACK call of well under a microsecond (NumPy 2: error-state and
gufunc dispatch); the plant's continuous human law solves two such systems in every
derivative evaluation. ``solve`` calls LAPACK's ``dgesv`` (LU with partial pivoting,
the routine NumPy uses) through SciPy's thin wrapper (SciPy is already required by
the osqp package the controller uses): the same answer, ~3-5 µs.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

_GESV = lapack.dgesv


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with a x = b (a square, b a vector or columns); ``LinAlgError`` when a is
    singular, as ``np.linalg.solve``."""
    _, _, x, info = _GESV(a, b)
    if info > 0:
        raise np.linalg.LinAlgError("Singular matrix")
    if info < 0:
        raise ValueError(f"dgesv: argument {-info} is invalid")
    return x
