"""The true joint-space force on the prosthesis, for judging the estimator (Fig. 4b).

J̄_hᵀ λ_g + J̄_fᵀ F_f of the full model, projected into the subsystem's joint
space at the prosthesis's true state: what the estimator's J̄_hᵀ λ̄_h + 𝓕
should equal (paper §IV "Simulation Results"). In swing λ_g acts on the
human's foot, not the prosthesis's, and only J̄_fᵀ F_f remains. An
evaluation tap, not a sensor: no controller reads it.

With the prosthesis's tick T it also samples that force in the middle of
every tick, at t_k + T/2, and holds it (``tick_mid_force``): the estimator's
eq. 10 difference (q̄̇_{k+1} − q̄̇_k)/T is exactly the mean acceleration over
the tick, so eq. 11 measures the force averaged over [t_k, t_{k+1}] (up to
the change of D̄, H̄ within the tick), which the midpoint sample gives to
second order in T (``sim.metrics.tick_mean_nrmse`` pairs the rows).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_prosthesis.plant.hybrid_plant import PS
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem


class ForceTruth(LeafSystem):
    """Inputs ``x_bar``, ``domain``, ``F_f``, ``lambda_g``; output ``joint_space_force``."""

    def __init__(self, sub: PlanarModel, period_s: float | None = None):
        super().__init__()
        self.sub = ProsthesisSubsystem(sub)
        self.nq, self.nv = sub.nq, sub.nv
        self.x_port = self.DeclareVectorInputPort("x_bar", sub.nq + sub.nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self.F_f_port = self.DeclareVectorInputPort("F_f", 3)
        self.lam_port = self.DeclareVectorInputPort("lambda_g", 2)
        self.DeclareVectorOutputPort("joint_space_force", sub.nv, self._calc)
        if period_s is not None:
            mid = self.DeclareDiscreteState(sub.nv)
            self.DeclarePeriodicDiscreteUpdateEvent(period_s, period_s / 2, self._sample_mid)
            self.DeclareStateOutputPort("tick_mid_force", mid)

    def _sample_mid(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector(0).SetFromVector(self.force(context))

    def _calc(self, context, output: BasicVector) -> None:
        output.SetFromVector(self.force(context))

    def force(self, context) -> np.ndarray:
        """J̄_hᵀ λ_g (in ps) + J̄_fᵀ F_f at the context's time."""
        x = self.x_port.Eval(context)
        q, v = x[:self.nq], x[self.nq:]
        force = self.sub.interaction_jacobian(q, v).T @ self.F_f_port.Eval(context)
        if int(round(self.domain_port.Eval(context)[0])) == PS:
            J = self.sub.model.point_jacobian(q, "prosthesis_sole")
            force = force + J.T @ self.lam_port.Eval(context)
        return force
