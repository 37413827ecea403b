"""The rigid impact map at foot strike (paper §IV; Grizzle et al., "Models").

With J the Jacobian of every constraint active after the impact (interface
and new stance foot),

    [D  −Jᵀ] [q̇⁺]   [D q̇⁻]
    [J   0 ] [Λ ] = [  0  ],

so the new stance foot stops, the interface stays rigid, and Λ is the
impulse. Positions do not change.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_prosthesis.plant.constraints import HolonomicConstraint, stack
from drake_prosthesis.plant.planar_model import PlanarModel


@dc.dataclass
class ImpactResult:
    v_plus: np.ndarray
    impulse: np.ndarray
    rows: dict[str, slice]


def impact_map(model: PlanarModel, constraints_after: list[HolonomicConstraint],
               q: np.ndarray, v_minus: np.ndarray) -> ImpactResult:
    """Post-impact velocity and impulse for the constraints active after impact."""
    model.set_state(q, v_minus)
    D = model.mass_matrix()
    c = stack(model, constraints_after, q, v_minus)
    n, m = model.nv, c.J.shape[0]
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = D
    kkt[:n, n:] = -c.J.T
    kkt[n:, :n] = c.J
    sol = np.linalg.solve(kkt, np.concatenate([D @ v_minus, np.zeros(m)]))
    return ImpactResult(sol[:n], sol[n:], c.rows)
