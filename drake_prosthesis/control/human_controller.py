"""The human controller: the unknown human, as feedback linearization (paper §IV).

The human's outputs (left hip, left knee, right hip) track the gait's
desired outputs. With the full-order model in the current domain's
constraints (interface and stance foot), eq. 1-2 give

    q̈ = M₁ (B_r u_r + B_s u_s − H) − M₂ J̇_h q̇,     [M₁ M₂] = first rows of [D −J_hᵀ; J_h 0]⁻¹,

so ÿ = J_y q̈ + J̇_y q̇ = ν is linear in u_r, solved for u_r given the
prosthesis torque u_s the human feels. ν = −K_p y − K_d ẏ. The human
controller reads the full state: it stands for the human, whom the
prosthesis knows nothing about.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_prosthesis.constraints import stack
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.hybrid_plant import DOMAINS, HumanProsthesisPlant


@dc.dataclass
class HumanControlConfig:
    """Output PD gains of the human's feedback linearization (1/s², 1/s)."""

    kp: float = 400.0
    kd: float = 40.0


class HumanController(LeafSystem):
    """u_r from the full state and the prosthesis torque (continuous, feedthrough).

    Inputs: ``x`` (full state), ``u_s`` (prosthesis torque). Output: ``u_r``.
    The domain and stance anchor come from the plant's context through
    ``plant.hybrid`` — read from the ``domain`` input.
    """

    def __init__(self, plant: HumanProsthesisPlant, gait: Gait, config: HumanControlConfig):
        super().__init__()
        self.plant, self.model, self.config = plant, plant.model, config
        self.gaits = {i: gait.domain(name).human_part() for i, name in enumerate(DOMAINS)}
        names = self.model.actuator_names()
        self._r = [names.index(n) for n in plant.human_actuators]
        self._s = [names.index(n) for n in plant.prosthesis_actuators]
        self.x_port = self.DeclareVectorInputPort("x", self.model.nq + self.model.nv)
        self.u_s_port = self.DeclareVectorInputPort("u_s", len(self._s))
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self.DeclareVectorOutputPort("u_r", len(self._r), self._calc)

    def torque(self, q: np.ndarray, v: np.ndarray, u_s: np.ndarray, domain: int) -> np.ndarray:
        m, g = self.model, self.gaits[domain]
        out = output_terms(m, q, v, g.outputs, g.alpha, g.stance_foot, g.theta_plus,
                           g.theta_minus)
        D, H, B = m.mass_matrix(), m.bias(), m.B
        c = stack(m, self.plant.constraints(domain, (0.0, 0.0)), q, v)
        n, k = m.nv, c.J.shape[0]
        kkt = np.block([[D, -c.J.T], [c.J, np.zeros((k, k))]])
        rhs_cols = np.hstack([B[:, self._r], (B[:, self._s] @ u_s - H)[:, None]])
        sol = np.linalg.solve(kkt, np.vstack([
            np.hstack([rhs_cols, np.zeros((n, 1))]),
            np.hstack([np.zeros((k, len(self._r) + 1)), -c.Jdot_v[:, None]])]))
        qdd_per_u_r = sol[:n, :len(self._r)]
        qdd_drift = sol[:n, -2] + sol[:n, -1]
        nu = -self.config.kp * out.y - self.config.kd * out.y_dot
        A = out.J @ qdd_per_u_r
        return np.linalg.solve(A, nu - out.J @ qdd_drift - out.Jdot_v)

    def _calc(self, context, output: BasicVector) -> None:
        x = self.x_port.Eval(context)
        nq = self.model.nq
        domain = int(round(self.domain_port.Eval(context)[0]))
        output.SetFromVector(self.torque(x[:nq], x[nq:], self.u_s_port.Eval(context), domain))
