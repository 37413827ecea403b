"""The interaction term of eq. 4 from a socket load cell (beyond the paper).

The cell (``hardware.load_cell``) reads F_f. Into the QP of eq. 8 it goes as
the ``id-clf-qp-ff`` law takes the exact F_f: 𝓕 = J̄_fᵀ(q̄) F_f^meas on the
prosthesis's own model (``id-clf-qp-lc``). A reading holds over the tick, as
eq. 9 holds 𝓕^avg; but the measured F_f is the one the last torque produced,
with the human's inertial reaction to it (the human is joined rigidly at the
socket), so the loop is the time-delay-estimation iteration of the
``id-clf-qp-fest`` analysis (docs/estimated_force.md), factor 1 − a_react/a_m.

There is no reflected-inertia form: the residual of a model with the human
in it is not what the cell measures. Reconstructing it from the reading —
the prosthesis's own eq. 4-5 under last tick's torque and F_f^meas give q̈̄,
then eq. 11 on the reflected model — divides every force error by the light
prosthesis's inertia and multiplies it by the human's: tried, and it
diverges even without noise (docs/force_sources.md).

``net_force`` is J̄_hᵀ λ_h + J̄_fᵀ F_f^meas, λ_h from the prosthesis's eq. 4-5
under last tick's torque and the reading: the physical joint-space force on
the prosthesis the paper's Fig. 4b compares, from the cell and the model.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import ValueProducer

from drake_prosthesis.estimation.force_source import ForceSource
from drake_prosthesis.models.names import PS
from drake_prosthesis.plant.dynamics import solve_constrained
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem


class LoadCellForce(ForceSource):
    """Inputs ``x_bar``, ``u_s``, ``Jh_T_lambda``, ``domain`` (the estimators'),
    ``F_measured`` and ``samples`` (the load cell's); outputs ``F_hat``
    (J̄_fᵀ F_f^meas), ``net_force``, ``count`` (1 once the cell has sent a
    finite sample and x̄ is finite; 0: no estimate). ``model``: the prosthesis's.
    """

    def __init__(self, model: PlanarModel):
        super().__init__(model)
        self.sub = ProsthesisSubsystem(model)
        nv = self.nv
        self.F_port = self.DeclareVectorInputPort("F_measured", 3)
        self.samples_port = self.DeclareVectorInputPort("samples", 1)
        self._cache = self.DeclareCacheEntry("F_hat and net force", ValueProducer(
            allocate=lambda: AbstractValue.Make(np.zeros(2 * nv)),
            calc=lambda context, value: value.set_value(self._calc(context))))
        self._declare_outputs(self._cache.Eval, lambda c: float(self._available(c)))

    def _available(self, context) -> bool:
        return (self.samples_port.Eval(context)[0] >= 1
                and bool(np.all(np.isfinite(self.F_port.Eval(context))))
                and bool(np.all(np.isfinite(self.x_port.Eval(context)))))

    def _calc(self, context) -> np.ndarray:
        """J̄_fᵀ F_f^meas and the net force, stacked (module docstring)."""
        if not self._available(context):
            return np.zeros(2 * self.nv)
        x = self.x_port.Eval(context)
        q, v = x[:self.nq], x[self.nq:]
        JfT_F = self.sub.interaction_jacobian(q, v).T @ self.F_port.Eval(context)
        if self.domain_port.Eval(context)[0] != PS:
            return np.concatenate([JfT_F, JfT_F])
        sol = solve_constrained(self.sub.model, self.sub.stance_constraints(), q, v,
                                self.u_port.Eval(context), external=JfT_F)
        return np.concatenate([JfT_F, JfT_F + sol.constraints.J.T @ sol.lam])
