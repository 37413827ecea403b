"""The exact interaction force of the paper's ID-CLF-QP+F_f (§IV "Simulation Results").

"The ID-CLF-QP+F_f is implemented with the exact interaction force F_f
calculated with eq. 3, since F_f ∈ λ_h, based on a feedback linearizing
control law u": F_f is the interface multiplier of eq. 3 under the torque u
that feedback-linearizes *all* outputs — the human's (left hip, left knee,
right hip) and the prosthesis's (knee) — of the full-order model in the
current domain. With it, the subsystem QP's torque is the one the full model
would need, so the F_f it assumes is the F_f that torque produces.

This is an oracle of the simulation (it reads the full state and the human's
gains): only ``id-clf-qp-ff`` uses it, as in the paper.
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Mapping

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_prosthesis.control.human_controller import HumanController
from drake_prosthesis.control.res_clf import RESCLF
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.models.names import DOMAINS, is_prosthesis
from drake_prosthesis.plant.constraints import HolonomicConstraint
from drake_prosthesis.plant.dynamics import affine_in_torque
from drake_prosthesis.plant.planar_model import PlanarModel


class InteractionForceOracle(LeafSystem):
    """Inputs ``x``, ``domain``; output ``F_f`` under the full-order FL torque.

    ``model`` is this system's own full-order model; ``constraints`` the plant's
    per domain (``HumanProsthesisPlant.constraints_per_domain``); ``human``
    gives the human's output gains, ``clf`` the prosthesis's.
    """

    def __init__(self, model: PlanarModel,
                 constraints: Mapping[int, list[HolonomicConstraint]], gait: Gait,
                 human: HumanController, clf: RESCLF):
        super().__init__()
        self.model, self.constraints = model, dict(constraints)
        self.gaits = {i: gait.domain(name) for i, name in enumerate(DOMAINS)}
        self.human = human
        self.clf = clf
        nq, nv = self.model.nq, self.model.nv
        self.x_port = self.DeclareVectorInputPort("x", nq + nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self.DeclareVectorOutputPort("F_f", 3, self._calc)

    def feedback_linearizing_torque(self, q, v, domain: int) -> tuple[np.ndarray, np.ndarray]:
        """u of all actuators with ÿ = ν for every output; and F_f of eq. 3 under it."""
        g = self.gaits[domain]
        out = output_terms(self.model, q, v, g)
        r = affine_in_torque(self.model, self.constraints[domain], q, v)
        human = [i for i, j in enumerate(g.outputs) if not is_prosthesis(j)]
        prosthesis = [i for i, j in enumerate(g.outputs) if is_prosthesis(j)]
        nu = np.empty(len(g.outputs))
        nu[prosthesis] = self.clf.nu_pd(out.y[prosthesis], out.y_dot[prosthesis])
        human_out = dc.replace(out, y=out.y[human], y_dot=out.y_dot[human])
        nu[human] = self.human.output_acceleration(human_out)
        u = np.linalg.solve(out.J @ r.A, nu - out.J @ r.a - out.Jdot_v)
        lam = r.L @ u + r.l
        return u, lam[r.constraints.rows["F_f"]]

    def _calc(self, context, output: BasicVector) -> None:
        x = self.x_port.Eval(context)
        domain = int(round(self.domain_port.Eval(context)[0]))
        output.SetFromVector(self.feedback_linearizing_torque(
            x[:self.model.nq], x[self.model.nq:], domain)[1])
