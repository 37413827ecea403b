"""The true joint-space force on the prosthesis, for judging the estimator (Fig. 4b).

J̄_hᵀ λ_g + J̄_fᵀ F_f of the full model, projected into the subsystem's joint
space at the prosthesis's true state: what the estimator's J̄_hᵀ λ̄_h + 𝓕
should equal (paper §IV "Simulation Results"). In swing λ_g acts on the
human's foot, not the prosthesis's, and only J̄_fᵀ F_f remains. An
evaluation tap, not a sensor: no controller reads it.
"""

from __future__ import annotations

from pydrake.systems.framework import BasicVector, LeafSystem

from drake_prosthesis.plant.hybrid_plant import PS
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem


class ForceTruth(LeafSystem):
    """Inputs ``x_bar``, ``domain``, ``F_f``, ``lambda_g``; output ``joint_space_force``."""

    def __init__(self, sub: PlanarModel):
        super().__init__()
        self.sub = ProsthesisSubsystem(sub)
        self.nq, self.nv = sub.nq, sub.nv
        self.x_port = self.DeclareVectorInputPort("x_bar", sub.nq + sub.nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self.F_f_port = self.DeclareVectorInputPort("F_f", 3)
        self.lam_port = self.DeclareVectorInputPort("lambda_g", 2)
        self.DeclareVectorOutputPort("joint_space_force", sub.nv, self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        x = self.x_port.Eval(context)
        q, v = x[:self.nq], x[self.nq:]
        force = self.sub.interaction_jacobian(q, v).T @ self.F_f_port.Eval(context)
        if int(round(self.domain_port.Eval(context)[0])) == PS:
            J = self.sub.model.point_jacobian(q, "prosthesis_sole")
            force = force + J.T @ self.lam_port.Eval(context)
        output.SetFromVector(force)
