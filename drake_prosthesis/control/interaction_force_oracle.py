"""The exact interaction force of the paper's ID-CLF-QP+F_f (§IV "Simulation Results").

"The ID-CLF-QP+F_f is implemented with the exact interaction force F_f
calculated with eq. 3, since F_f ∈ λ_h, based on a feedback linearizing
control law u": F_f is the interface multiplier of eq. 3 under the torque u
that feedback-linearizes *all* outputs — the human's (left hip, left knee,
right hip) and the prosthesis's (knee) — of the full-order model in the
current domain. With it, the subsystem QP's torque is the one the full model
would need, so the F_f it assumes is the F_f that torque produces.

This is an oracle of the simulation (it reads the full state and the human's
gains): ``id-clf-qp-ff`` uses it, as in the paper.

Beyond the paper, ``F_f_affine`` gives the exact F_f as the function of the
prosthesis torque it is at the current state (``id-clf-qp-ffx``): under the
human's feedback-linearizing law, itself affine in the u_s it feels
(``HumanController.torque_response``), eq. 3's λ_h = L u + l makes

    F_f(u_s) = F⁰ + G u_s,

so a QP with J̄_fᵀ(F⁰ + G u_s) in eq. 4 uses the F_f its own torque produces
(the human reacting within the tick, as a continuous human does).
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Mapping

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_prosthesis.common.linalg import solve
from drake_prosthesis.control.human_controller import HumanController
from drake_prosthesis.control.res_clf import RESCLF
from drake_prosthesis.control.speed_regulation import LEAN_SIZE, apply_lean
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.models.names import DOMAINS, is_prosthesis
from drake_prosthesis.plant.constraints import HolonomicConstraint
from drake_prosthesis.plant.dynamics import affine_in_torque
from drake_prosthesis.plant.planar_model import PlanarModel


@dc.dataclass(frozen=True)
class AffineForce:
    """F_f(u_s) = F0 + G u_s at one state (F0: 3, G: 3 × n_s), and its vector layout
    on the ``F_f_affine`` port: F0, then G row by row."""

    F0: np.ndarray
    G: np.ndarray

    def at(self, u_s: np.ndarray) -> np.ndarray:
        return self.F0 + self.G @ u_s

    def to_vector(self) -> np.ndarray:
        return np.concatenate([self.F0, self.G.ravel()])

    @classmethod
    def from_vector(cls, x: np.ndarray) -> AffineForce:
        x = np.asarray(x, float)
        return cls(x[:3], x[3:].reshape(3, -1))

    @staticmethod
    def size(n_s: int) -> int:
        return 3 * (1 + n_s)


class InteractionForceOracle(LeafSystem):
    """Inputs ``x``, ``domain``; outputs ``F_f`` under the full-order FL torque and
    ``F_f_affine`` (``AffineForce``), F_f as a function of u_s under the human's law.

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
        self._lean = human.HasInputPort("lean")
        if self._lean:   # the human's speed regulation: its outputs' lean
            self.lean_port = self.DeclareVectorInputPort("lean", LEAN_SIZE)
        self.DeclareVectorOutputPort("F_f", 3, self._calc)
        self._r, self._s = model.actuator_split()
        self.DeclareVectorOutputPort("F_f_affine", AffineForce.size(len(self._s)),
                                     self._calc_affine)

    def feedback_linearizing_torque(self, q, v, domain: int, lean: np.ndarray | None = None
                                    ) -> tuple[np.ndarray, np.ndarray]:
        """u of all actuators with ÿ = ν for every output; and F_f of eq. 3 under it
        (``lean``: the human's speed regulator's, on the hips' desired angles)."""
        g = self.gaits[domain]
        out = output_terms(self.model, q, v, g)
        if lean is not None:
            out = apply_lean(self.model, q, v, g, out, lean, domain,
                             self.human.config.speed_regulation.blend)
        r = affine_in_torque(self.model, self.constraints[domain], q, v)
        human = [i for i, j in enumerate(g.outputs) if not is_prosthesis(j)]
        prosthesis = [i for i, j in enumerate(g.outputs) if is_prosthesis(j)]
        nu = np.empty(len(g.outputs))
        nu[prosthesis] = self.clf.nu_pd(out.y[prosthesis], out.y_dot[prosthesis])
        human_out = dc.replace(out, y=out.y[human], y_dot=out.y_dot[human])
        nu[human] = self.human.output_acceleration(human_out)
        u = solve(out.J @ r.A, nu - out.J @ r.a - out.Jdot_v)
        lam = r.L @ u + r.l
        return u, lam[r.constraints.rows["F_f"]]

    def force_response(self, q, v, domain: int, lean: np.ndarray | None = None
                       ) -> AffineForce:
        """F_f(u_s) = F0 + G u_s: eq. 3's multiplier under u = (u_r(u_s), u_s), u_r the
        human's law (``HumanController.torque_response``: u_r = K u_s + k)."""
        r = affine_in_torque(self.model, self.constraints[domain], q, v)
        K, k = self.human.torque_response(q, v, domain, lean)
        rows = r.constraints.rows["F_f"]
        L_r, L_s = r.L[rows][:, self._r], r.L[rows][:, self._s]
        return AffineForce(L_r @ k + r.l[rows], L_r @ K + L_s)

    def _qv_domain(self, context):
        x = self.x_port.Eval(context)
        domain = int(round(self.domain_port.Eval(context)[0]))
        lean = self.lean_port.Eval(context) if self._lean else None
        return x[:self.model.nq], x[self.model.nq:], domain, lean

    def _calc_affine(self, context, output: BasicVector) -> None:
        output.SetFromVector(self.force_response(*self._qv_domain(context)).to_vector())

    def _calc(self, context, output: BasicVector) -> None:
        output.SetFromVector(self.feedback_linearizing_torque(*self._qv_domain(context))[1])
