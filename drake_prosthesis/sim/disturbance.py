"""A push on the torso in mid-stance: the disturbance of the robustness study.

``TorsoPush`` waits for the configured prosthesis stance (the plant's step
count) and, when that stance's phase variable τ reaches ``at_phase``,
applies a horizontal force at the shoulder (the top of the torso) for
``duration_s``. Its output is the generalized force Jᵀ F (J the shoulder
point's translational Jacobian), for the plant's ``external_force`` input.
Neither controller is told: to both it is an unknown disturbance.
"""


import dataclasses as dc
import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.gait.phase_variable import phase
from drake_prosthesis.plant.hybrid_plant import PS
from drake_prosthesis.plant.planar_model import PlanarModel

#: Where the push acts: the shoulder point at the top of the torso.
PUSH_FRAME = "shoulder"
#: How often the push checks whether to start (s).
_CHECK_PERIOD = 1e-3


@dc.dataclass
class PushConfig:
    """A horizontal push at the shoulder; force 0 = no push."""

    #: Force along world +x (forward, N); negative pushes backward.
    force_n: float = 0.0
    duration_s: float = 0.1
    #: The push comes in the prosthesis stance that starts after this many
    #: steps (impacts): 0, 2, 4, ... for a walk that starts in ps.
    step: int = 4
    #: ... when that stance's phase τ reaches this value (0.5 = mid-stance).
    at_phase: float = 0.5

    def validate(self, path: str) -> None:
        if not math.isfinite(self.force_n):
            raise UserError(f"{path}force_n must be a finite number, got {self.force_n}")
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise UserError(f"{path}duration_s must be positive, got {self.duration_s}")
        if self.step < 0:
            raise UserError(f"{path}step must be >= 0, got {self.step}")
        if not 0.0 <= self.at_phase < 1.0:
            raise UserError(f"{path}at_phase must lie in [0, 1), got {self.at_phase}")

    @property
    def active(self) -> bool:
        return self.force_n != 0.0


class TorsoPush(LeafSystem):
    """Inputs ``x`` (plant state), ``domain``, ``steps``; output ``external_force``.

    A discrete state holds the push's start time (−1 before it starts); a
    periodic check starts it once, in the configured stance at τ ≥ ``at_phase``.
    """

    def __init__(self, model: PlanarModel, gait: Gait, config: PushConfig):
        super().__init__()
        self.model, self.config = model, config
        self.ps = gait.domain("ps")
        self.x_port = self.DeclareVectorInputPort("x", model.nq + model.nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self.steps_port = self.DeclareVectorInputPort("steps", 1)
        self._start = self.DeclareDiscreteState(np.array([-1.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(_CHECK_PERIOD, 0.0, self._check)
        self.DeclareVectorOutputPort("external_force", model.nv, self._force)

    def start_time(self, context) -> float:
        return float(context.get_discrete_state(self._start).GetAtIndex(0))

    def _check(self, context, discrete_state) -> None:
        if self.start_time(context) >= 0.0:
            return
        in_stance = (round(self.domain_port.Eval(context)[0]) == PS
                     and round(self.steps_port.Eval(context)[0]) == self.config.step)
        if not in_stance:
            return
        x = self.x_port.Eval(context)
        q, v = x[:self.model.nq], x[self.model.nq:]
        tau = phase(self.model, q, v, self.ps.stance_foot, self.ps.theta_plus,
                    self.ps.theta_minus).tau
        if tau >= self.config.at_phase:
            discrete_state.get_mutable_vector(self._start).SetAtIndex(0, context.get_time())

    def _force(self, context, output: BasicVector) -> None:
        t0 = self.start_time(context)
        t = context.get_time()
        if t0 < 0.0 or not t0 <= t < t0 + self.config.duration_s:
            output.SetFromVector(np.zeros(self.model.nv))
            return
        x = self.x_port.Eval(context)
        J = self.model.point_jacobian(x[:self.model.nq], PUSH_FRAME, "xz")
        output.SetFromVector(J.T @ np.array([self.config.force_n, 0.0]))
