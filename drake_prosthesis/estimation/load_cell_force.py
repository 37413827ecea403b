"""The interaction term of eq. 4 from a socket load cell (beyond the paper).

The cell (``hardware.load_cell``) reads F_f. Into the QP of eq. 8 it goes as
the ``id-clf-qp-ff`` law takes the exact F_f: 𝓕 = J̄_fᵀ(q̄) F_f^meas on the
prosthesis's own model (``id-clf-qp-lc``). A reading holds over the tick, as
eq. 9 holds 𝓕^avg: the measured F_f is the one the last torque produced,
with the human's inertial reaction to it (the human is joined rigidly at the
socket), so the loop is the time-delay-estimation iteration the
``id-clf-qp-fest-ri`` writeup analyses (docs/estimated_force.md).

For a QP model with the human's reflected inertia (``id-clf-qp-lc-ri``) the
term the QP needs is the residual of *that* model, not F_f. It follows
from the reading without a derivative: the prosthesis's own eq. 4-5 under
last tick's torque and the measured F_f give q̈̄ and λ_h at the sample
(the load cell as an accelerometer through the known light prosthesis),

    [D̄ −J̄_hᵀ; J̄_h 0] [q̈̄; λ_h] = [B̄ u_{s,k−1} − H̄ + J̄_fᵀ F_f^meas; −J̄̇_h q̄̇],
    𝓕_aug = D̄_aug q̈̄ + H̄_aug − B̄ u_{s,k−1} − J̄_hᵀ λ̄_{h,k−1}      (eq. 11 on D̄_aug)

with λ̄_{h,k−1} the QP's, as the eq. 10-12 estimator subtracts it. In swing
(no contact) q̈̄ solves eq. 4 alone and 𝓕 = J̄_fᵀ F_f^meas. Held over the
tick, 𝓕_aug makes the loop the iteration u_{k+1} − u* = (1 − ρ)(u_k − u*),
ρ = a_react / a_m (the closed loop's torque authority over the model's),
which diverges where the model is more than twice too heavy (ρ > 2: the
``lumped`` form at the ends of a stance, ρ up to 3.3); ``filter_hz`` > 0
passes 𝓕_aug through the observer's first-order filter, γ = exp(−2π f Δt),
restarted at a domain switch (``momentum_observer``), making the factor
1 − (1 − γ) ρ: stable for ρ < 2 / (1 − γ).

``net_force`` is J̄_hᵀ λ_h + J̄_fᵀ F_f^meas with that λ_h: the physical
joint-space force on the prosthesis the paper's Fig. 4b compares.
"""

from __future__ import annotations

import numpy as np
import dataclasses as dc

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from drake_prosthesis.estimation.momentum_observer import filter_gain
from drake_prosthesis.models.names import PS
from drake_prosthesis.plant.dynamics import solve_constrained
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem


@dc.dataclass
class _Filtered:
    """The filter of 𝓕_aug: its domain, last time, residuals so far and value."""

    domain: float | None = None
    t: float = 0.0
    count: int = 0
    value: np.ndarray | None = None


class LoadCellForce(LeafSystem):
    """Inputs ``x_bar``, ``u_s``, ``Jh_T_lambda``, ``domain`` (the estimators'),
    ``F_measured`` and ``samples`` (the load cell's); outputs ``F_hat``,
    ``net_force``, ``count`` (1 once the cell has sent a finite sample).

    ``model``: the QP's (the prosthesis, or for -lc-ri with the human's
    reflected inertia); ``socket_model``: the prosthesis alone (needed with a
    reflected ``model``; default ``model``). ``filter_hz`` (with a reflected
    model; 0: none): the first-order filter of 𝓕_aug, updated every ``period_s``.
    """

    def __init__(self, model: PlanarModel, socket_model: PlanarModel | None = None,
                 filter_hz: float = 0.0, period_s: float = 0.0):
        super().__init__()
        self.filter_hz = filter_hz if socket_model is not None else 0.0
        self.model = model
        self.socket = ProsthesisSubsystem(socket_model or model)
        self.reflected = socket_model is not None
        nq, nv, nu = model.nq, model.nv, model.B.shape[1]
        self.nq, self.nv = nq, nv
        self.x_port = self.DeclareVectorInputPort("x_bar", nq + nv)
        self.u_port = self.DeclareVectorInputPort("u_s", nu)
        self.JtL_port = self.DeclareVectorInputPort("Jh_T_lambda", nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self.F_port = self.DeclareVectorInputPort("F_measured", 3)
        self.samples_port = self.DeclareVectorInputPort("samples", 1)
        self._cache = self.DeclareCacheEntry("F_hat and net force", ValueProducer(
            allocate=lambda: AbstractValue.Make(np.zeros(2 * nv)),
            calc=lambda context, value: value.set_value(self._calc(context))))
        self._filtered = self.DeclareAbstractState(AbstractValue.Make(_Filtered()))
        self._filter_cache = self.DeclareCacheEntry("filtered F_hat", ValueProducer(
            allocate=lambda: AbstractValue.Make(_Filtered()),
            calc=lambda context, value: value.set_value(self._filter(context))))
        if self.filter_hz > 0:
            self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._update)
        self.DeclareVectorOutputPort("F_hat", nv, lambda c, o: o.SetFromVector(
            self._F_hat(c)))
        self.DeclareVectorOutputPort("net_force", nv, lambda c, o: o.SetFromVector(
            self._cache.Eval(c)[nv:]))
        self.DeclareVectorOutputPort("count", 1, lambda c, o: o.SetFromVector(
            [float(self._available(c))]))

    def _available(self, context) -> bool:
        return (self.samples_port.Eval(context)[0] >= 1
                and bool(np.all(np.isfinite(self.F_port.Eval(context))))
                and bool(np.all(np.isfinite(self.x_port.Eval(context)))))

    def _F_hat(self, context) -> np.ndarray:
        if self.filter_hz <= 0:
            return self._cache.Eval(context)[:self.nv]
        value = self._filter_cache.Eval(context).value
        return np.zeros(self.nv) if value is None else value

    def _filter(self, context) -> _Filtered:
        """The filter once this tick's 𝓕_aug is in (a running mean at first, as
        the momentum observer starts)."""
        old = context.get_abstract_state(int(self._filtered)).get_value()
        t, domain = context.get_time(), self.domain_port.Eval(context)[0]
        if not self._available(context):
            return old
        if old.domain == domain and t <= old.t and old.count:
            return old
        residual = self._cache.Eval(context)[:self.nv]
        if old.domain != domain or old.value is None:
            return _Filtered(domain, t, 1, residual)
        count = old.count + 1
        gamma = min(filter_gain(self.filter_hz, t - old.t), (count - 1) / count)
        return _Filtered(domain, t, count, gamma * old.value + (1 - gamma) * residual)

    def _update(self, context, state) -> None:
        state.get_mutable_abstract_state(int(self._filtered)).set_value(
            self._filter_cache.Eval(context))

    def _calc(self, context) -> np.ndarray:
        """𝓕 for the QP and the net force, stacked (module docstring)."""
        if not self._available(context):
            return np.zeros(2 * self.nv)
        x = self.x_port.Eval(context)
        q, v = x[:self.nq], x[self.nq:]
        F = self.F_port.Eval(context)
        JfT_F = self.socket.interaction_jacobian(q, v).T @ F
        stance = self.domain_port.Eval(context)[0] == PS
        u = self.u_port.Eval(context)
        model = self.socket.model
        contacts = self.socket.stance_constraints() if stance else []
        sol = solve_constrained(model, contacts, q, v, u, external=JfT_F)
        net = JfT_F + (sol.constraints.J.T @ sol.lam if stance else 0.0)
        if not (self.reflected and stance):
            return np.concatenate([JfT_F, net])
        m = self.model
        residual = (m.mass_matrix(q) @ sol.vdot + m.bias(q, v) - m.B @ u
                    - self.JtL_port.Eval(context))
        return np.concatenate([residual, net])
