"""Ideal sensors (the paper's simulation): the prosthesis's state, exactly.

x̄ = T(x): the socket's pose and twist and the prosthesis joints, from the
plant's state (``subsystem.subsystem_state_from_full``); the domain from an
ideal foot switch; and the swing phase (τ, τ̇) of the pns domain, which on
hardware needs an IMU (the paper's future work) and here is read off the
full state.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.gait.phase_variable import phase
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import subsystem_state_from_full


class IdealSensors(LeafSystem):
    """Inputs ``x`` (plant state), ``domain``; outputs ``x_bar``, ``domain``, ``swing_phase``."""

    def __init__(self, full: PlanarModel, sub: PlanarModel, gait: Gait):
        super().__init__()
        self.full, self.sub = full, sub
        self.pns = gait.domain("pns")
        self.x_port = self.DeclareVectorInputPort("x", full.nq + full.nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self.DeclareVectorOutputPort("x_bar", sub.nq + sub.nv, self._x_bar)
        self.DeclareVectorOutputPort("domain", 1, self._domain)
        self.DeclareVectorOutputPort("swing_phase", 2, self._phase)

    def _qv(self, context):
        x = self.x_port.Eval(context)
        return x[:self.full.nq], x[self.full.nq:]

    def _x_bar(self, context, output: BasicVector) -> None:
        s = subsystem_state_from_full(self.full, self.sub, *self._qv(context))
        output.SetFromVector(np.concatenate([s.q, s.v]))

    def _domain(self, context, output: BasicVector) -> None:
        output.SetFromVector(self.domain_port.Eval(context))

    def _phase(self, context, output: BasicVector) -> None:
        q, v = self._qv(context)
        p = phase(self.full, q, v, self.pns.stance_foot, self.pns.theta_plus,
                  self.pns.theta_minus)
        output.SetFromVector([p.tau, p.tau_dot])
