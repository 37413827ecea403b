"""The discrete interaction-force estimator of paper §III-B (eq. 10-12).

At tick k, from the velocities of ticks k−1 and k and last tick's torque
u_{s,k−1} and constraint wrench λ̄_{h,k−1}:

    q̈̄^est_{k−1} = (q̄̇_k − q̄̇_{k−1}) / (t_k − t_{k−1})
    𝓕_{k−1} = D̄(q̄_{k−1}) (q̈̄^est_{k−1} − q̈̄^exp_{k−1})                   (11)
            = D̄ q̈̄^est + H̄ − B̄ u_{s,k−1} − J̄_hᵀ λ̄_{h,k−1}   (no D̄⁻¹: eq. 10 cancels)
    𝓕^avg_{k−1} = (1/N) Σ_{i=1..N} 𝓕_{k−i}                                 (12)

𝓕 is the interaction force projected into the subsystem's joint space,
J̄_fᵀ F_f, plus whatever the model misses (the residual dynamics).
"""

from __future__ import annotations

import collections

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_prosthesis.plant.planar_model import PlanarModel


def residual_dynamics(model: PlanarModel, q_prev: np.ndarray, v_prev: np.ndarray,
                      v_now: np.ndarray, dt: float, u_prev: np.ndarray,
                      Jh_T_lam_prev: np.ndarray) -> np.ndarray:
    """𝓕_{k−1} of eq. 11, written without inverting D̄."""
    qdd_est = (v_now - v_prev) / dt
    return (model.mass_matrix(q_prev) @ qdd_est + model.bias(q_prev, v_prev)
            - model.B @ u_prev - Jh_T_lam_prev)


class _History:
    """The estimator's memory: last tick's sample and the last N residuals."""

    def __init__(self, n: int):
        self.q = None
        self.v = None
        self.t = None
        self.domain = None
        self.residuals: collections.deque = collections.deque(maxlen=n)


class ForceEstimator(LeafSystem):
    """Residual-dynamics estimator, updated at the controller's rate.

    Inputs: ``x_bar`` (q̄, q̄̇ as the prosthesis measures them), ``u_s`` and
    ``Jh_T_lambda`` (J̄_hᵀ λ̄_h) of the controller's last tick, ``domain``.
    Output: ``F_hat`` = 𝓕^avg, the average of the last N residuals, including
    the one this tick's sample completes: the controller's update at tick k
    reads 𝓕^avg_{k−1}, as in eq. 9. A domain switch (an impact between
    ticks) clears the history: a velocity difference across an impact is not
    an acceleration. A measurement that is not finite (a sensor fault) is
    skipped: the history holds, and the next good sample is differenced
    against the last good one, over the time between them.
    """

    def __init__(self, model: PlanarModel, period_s: float, n_average: int):
        super().__init__()
        if n_average < 1:
            raise ValueError("n_average must be >= 1")
        self.model, self.period, self.n = model, period_s, n_average
        nq, nv, nu = model.nq, model.nv, model.B.shape[1]
        self.nq, self.nv = nq, nv
        self.x_port = self.DeclareVectorInputPort("x_bar", nq + nv)
        self.u_port = self.DeclareVectorInputPort("u_s", nu)
        self.JtL_port = self.DeclareVectorInputPort("Jh_T_lambda", nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self._history = self.DeclareAbstractState(AbstractValue.Make(_History(n_average)))
        # 𝓕_{k−1}, computed once per tick and shared by the output and the update.
        self._newest_cache = self.DeclareCacheEntry(
            "newest residual (eq. 11)", ValueProducer(
                allocate=lambda: AbstractValue.Make(None),
                calc=lambda context, value: value.set_value(self._newest(context))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._update)
        self.DeclareVectorOutputPort("F_hat", nv, self._output)

    def _history_of(self, context) -> _History:
        return context.get_abstract_state(int(self._history)).get_value()

    def _newest(self, context) -> np.ndarray | None:
        """𝓕_{k−1} from this tick's sample and the stored one (None if unavailable)."""
        history = self._history_of(context)
        x = self.x_port.Eval(context)
        domain = self.domain_port.Eval(context)[0]
        if history.v is None or domain != history.domain or not np.all(np.isfinite(x)):
            return None
        dt = context.get_time() - history.t
        if dt <= 0.0:
            return None
        return residual_dynamics(self.model, history.q, history.v, x[self.nq:], dt,
                                 self.u_port.Eval(context), self.JtL_port.Eval(context))

    def _output(self, context, output: BasicVector) -> None:
        residuals = list(self._history_of(context).residuals)
        newest = self._newest_cache.Eval(context)
        if newest is not None:
            residuals = (residuals + [newest])[-self.n:]
        output.SetFromVector(np.mean(residuals, axis=0) if residuals else np.zeros(self.nv))

    def _update(self, context, state) -> None:
        x = self.x_port.Eval(context)
        if not np.all(np.isfinite(x)):
            return  # a faulty measurement: keep the history as it is
        old = self._history_of(context)
        newest = self._newest_cache.Eval(context)
        new = _History(self.n)
        domain = self.domain_port.Eval(context)[0]
        if old.domain == domain:
            new.residuals.extend(old.residuals)
        if newest is not None:
            new.residuals.append(newest)
        new.q, new.v = x[:self.nq].copy(), x[self.nq:].copy()
        new.t, new.domain = context.get_time(), domain
        state.get_mutable_abstract_state(int(self._history)).set_value(new)
