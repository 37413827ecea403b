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
from drake_prosthesis.plant.dynamics import solve_kkt
from drake_prosthesis.plant.planar_model import PlanarModel


@dc.dataclass
class ImpactResult:
    v_plus: np.ndarray
    impulse: np.ndarray
    rows: dict[str, slice]


def impact_map(model: PlanarModel, constraints_after: list[HolonomicConstraint],
               q: np.ndarray, v_minus: np.ndarray) -> ImpactResult:
    """Post-impact velocity and impulse for the constraints active after impact."""
    D = model.mass_matrix(q)
    c = stack(model, constraints_after, q, v_minus)
    v_plus, impulse = solve_kkt(D, c.J, D @ v_minus, np.zeros(c.J.shape[0]))
    return ImpactResult(v_plus, impulse, c.rows)
