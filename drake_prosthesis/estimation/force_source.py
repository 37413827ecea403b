"""The contract every stance force source keeps: the ports of the paper's estimator.

A force source (eq. 10-12's residual estimator, and beyond the paper the
generalized-momentum observer and the socket load cell) reads what the
prosthesis has — its state x̄ = (q̄, q̄̇), the last tick's torque u_s and the
QP's J̄_hᵀ λ̄_h, the domain — and gives the stance QP ``F_hat`` (the term of
eq. 9), ``net_force`` (D̄ q̈̄ + H̄ − B̄ u_s on the prosthesis's own model: the
physical J̄_hᵀ λ_h + J̄_fᵀ F_f that Fig. 4b compares) and ``count`` (0: no
estimate yet, the controller's fallback). The Prosthesis diagram wires any
of them the same way.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_prosthesis.plant.planar_model import PlanarModel


class ForceSource(LeafSystem):
    """Declares the inputs ``x_bar``, ``u_s``, ``Jh_T_lambda``, ``domain`` for ``model``;
    a subclass declares the outputs with ``_declare_outputs`` once its state exists."""

    def __init__(self, model: PlanarModel):
        super().__init__()
        nq, nv, nu = model.nq, model.nv, model.B.shape[1]
        self.nq, self.nv = nq, nv
        self.x_port = self.DeclareVectorInputPort("x_bar", nq + nv)
        self.u_port = self.DeclareVectorInputPort("u_s", nu)
        self.JtL_port = self.DeclareVectorInputPort("Jh_T_lambda", nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)

    def _declare_outputs(self, stacked: Callable[..., np.ndarray],
                         count: Callable[..., float]) -> None:
        """``F_hat`` and ``net_force`` from ``stacked(context)`` = [F_hat, net_force];
        ``count`` from ``count(context)``."""
        nv = self.nv
        self.DeclareVectorOutputPort("F_hat", nv, lambda c, o: o.SetFromVector(
            stacked(c)[:nv]))
        self.DeclareVectorOutputPort("net_force", nv, lambda c, o: o.SetFromVector(
            stacked(c)[nv:]))
        self.DeclareVectorOutputPort("count", 1, lambda c, o: o.SetFromVector([count(c)]))
