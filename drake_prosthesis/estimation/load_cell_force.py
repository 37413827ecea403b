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

**The torque-consistent reading (``id-clf-qp-lc-x``).** With a model of the
human (``reflected``, the -fest-ri model of ``control.reflected_inertia``) the
source also gives how F_f answers the torque. The human, joined at the socket
and reacting within the tick, makes F_f = F⁰(x) + G u_s (the -ffx variant's
F_f_affine, docs/estimated_force.md). On the reflected model, eq. 4-5 with the
human's inertia give q̈̄ = A u_s + a and λ_h = L u_s + l; the light prosthesis
under the same motion needs J̄_fᵀ F_f = D̄ q̈̄ + H̄ − B̄ u_s − J̄_hᵀ λ_h, so

    J̄_fᵀ Ĝ = D̄ A − B̄ − J̄_hᵀ L      (= (D̄ − D̄_aug) A: the human's reflected inertia)

(``F_per_u``, nv × nu row-major). The reading of tick k was made under u_{k−1};
the term the QP gets is J̄_fᵀ F_f^meas + J̄_fᵀ Ĝ (u_s − u_{k−1}), affine in its
own torque: ``F_hat`` = J̄_fᵀ F_f^meas − J̄_fᵀ Ĝ u_{k−1} (its value at u_s = 0)
and ``F_per_u``. With the true F_f = F⁰ + G u and a model ÿ = c + a_m u the
torque error then obeys u_k − u* = (1 − a_react / a_m')(u_{k−1} − u*), a_m'
the authority of the light model with Ĝ on its torque side, which is the
reflected model's a_ri: the factor of -fest-ri's with ideal sensors instead
of 1 − a_react / a_m ≈ 0.998.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import ValueProducer

from drake_prosthesis.estimation.force_source import ForceSource
from drake_prosthesis.models.names import PS
from drake_prosthesis.plant.dynamics import affine_in_torque, solve_constrained
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem


class LoadCellForce(ForceSource):
    """Inputs ``x_bar``, ``u_s``, ``Jh_T_lambda``, ``domain`` (the estimators'),
    ``F_measured`` and ``samples`` (the load cell's); outputs ``F_hat``
    (J̄_fᵀ F_f^meas), ``net_force``, ``count`` (1 once the cell has sent a
    finite sample and x̄ is finite; 0: no estimate). ``model``: the prosthesis's.
    """

    def __init__(self, model: PlanarModel, reflected: PlanarModel | None = None,
                 period_s: float = 0.0, step_deficit: float = 0.0):
        super().__init__(model)
        self.sub = ProsthesisSubsystem(model)
        self.reflected = ProsthesisSubsystem(reflected) if reflected is not None else None
        nv, nu = self.nv, model.B.shape[1]
        self.nu = nu
        self.F_port = self.DeclareVectorInputPort("F_measured", 3)
        self.samples_port = self.DeclareVectorInputPort("samples", 1)
        self._cache = self.DeclareCacheEntry("F_hat and net force", ValueProducer(
            allocate=lambda: AbstractValue.Make(np.zeros(2 * nv)),
            calc=lambda context, value: value.set_value(self._calc(context))))
        self._declare_outputs(self._cache.Eval, lambda c: float(self._available(c)))
        self.step_deficit = step_deficit
        if self.reflected is not None and step_deficit > 0:
            # u_{k−2}: the torque of the tick before last (the reading's deficit).
            self._u_before = self.DeclareDiscreteState(nu)
            self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._store_u)
        if self.reflected is not None:
            self._per_u = self.DeclareCacheEntry("J_f^T G", ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(nv * nu)),
                calc=lambda context, value: value.set_value(self._calc_per_u(context))))
            self.DeclareVectorOutputPort("F_per_u", nv * nu, lambda c, o: o.SetFromVector(
                self._per_u.Eval(c)))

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
        u_last = self.u_port.Eval(context)
        sol = solve_constrained(self.sub.model, self.sub.stance_constraints(), q, v,
                                u_last, external=JfT_F)
        net = JfT_F + sol.constraints.J.T @ sol.lam
        if self.reflected is not None:   # the term at u_s = 0 (module docstring)
            per_u = self._per_u.Eval(context).reshape(self.nv, self.nu)
            JfT_F = JfT_F - per_u @ u_last
            if self.step_deficit > 0:    # the part of the last step the reading lacks
                u_before = context.get_discrete_state(self._u_before).get_value()
                JfT_F = JfT_F + self.step_deficit * per_u @ (u_last - u_before)
        return np.concatenate([JfT_F, net])

    def _store_u(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector(self._u_before).SetFromVector(
            self.u_port.Eval(context))

    def _calc_per_u(self, context) -> np.ndarray:
        """J̄_fᵀ Ĝ = D̄ A − B̄ − J̄_hᵀ L (module docstring), flattened; zero outside
        stance or without a finite state."""
        x = self.x_port.Eval(context)
        if self.domain_port.Eval(context)[0] != PS or not np.all(np.isfinite(x)):
            return np.zeros(self.nv * self.nu)
        return reflected_force_per_torque(self.sub, self.reflected, x[:self.nq],
                                          x[self.nq:]).ravel()


def reflected_force_per_torque(sub: ProsthesisSubsystem, reflected: ProsthesisSubsystem,
                               q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """J̄_fᵀ Ĝ (nv × nu): the joint-space socket force on the light prosthesis per unit
    torque when it moves as the ``reflected`` model does, D̄ A − B̄ − J̄_hᵀ L (module
    docstring; A, L: the reflected model's eq. 4-5 responses to u_s)."""
    r = affine_in_torque(reflected.model, reflected.stance_constraints(), q, v)
    return sub.model.mass_matrix(q) @ r.A - sub.model.B - r.constraints.J.T @ r.L
