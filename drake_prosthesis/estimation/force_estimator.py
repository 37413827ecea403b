"""The discrete interaction-force estimator of paper §III-B (eq. 10-12).

At tick k, from the velocities of ticks k−1 and k and last tick's torque
u_{s,k−1} and constraint wrench λ̄_{h,k−1}:

    q̈̄^est_{k−1} = (q̄̇_k − q̄̇_{k−1}) / (t_k − t_{k−1})
    𝓕_{k−1} = D̄(q̄_{k−1}) (q̈̄^est_{k−1} − q̈̄^exp_{k−1})                   (11)
            = D̄ q̈̄^est + H̄ − B̄ u_{s,k−1} − J̄_hᵀ λ̄_{h,k−1}   (no D̄⁻¹: eq. 10 cancels)
    𝓕^avg_{k−1} = (1/N) Σ_{i=1..N} 𝓕_{k−i}                                 (12)

𝓕 is the interaction force projected into the subsystem's joint space,
J̄_fᵀ F_f, plus whatever the model misses (the residual dynamics).

With a ``socket_model`` (beyond the paper: ``id-clf-qp-fest-ri``, whose model
includes the human's reflected inertia) the estimator computes eq. 11 on
both models from the same samples: ``F_hat`` on the QP's model (the
residual the QP assumes) and ``net_force`` on the prosthesis's own model of
eq. 4: D̄ q̈̄^est + H̄ − B̄ u_s, the physical J̄_hᵀ λ_h + J̄_fᵀ F_f on the
prosthesis that the paper's Fig. 4b compares (the QP's λ̄_h cancels: the
augmented QP's ground reaction carries the human's weight). The augmented
model describes stance only; in swing both use the socket model.
"""

from __future__ import annotations

import collections

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import ValueProducer

from drake_prosthesis.estimation.force_source import ForceSource
from drake_prosthesis.models.names import PS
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
        #: Samples stored in the current domain (the stored one included).
        self.in_domain = 0
        self.residuals: collections.deque = collections.deque(maxlen=n)


class ForceEstimator(ForceSource):
    """Residual-dynamics estimator, updated at the controller's rate.

    Inputs: ``x_bar`` (q̄, q̄̇ as the prosthesis measures them), ``u_s`` and
    ``Jh_T_lambda`` (J̄_hᵀ λ̄_h) of the controller's last tick, ``domain``.
    Output: ``F_hat`` = 𝓕^avg, the average of the last N residuals, including
    the one this tick's sample completes: the controller's update at tick k
    reads 𝓕^avg_{k−1}, as in eq. 9. ``net_force``: the average of D̄ q̈̄^est + H̄ −
    B̄ u_s on ``socket_model`` (on ``model`` when there is none). ``count``: how
    many residuals the average holds (0: no estimate yet). A domain switch (an
    impact between ticks) clears the history: a velocity difference across an
    impact is not an acceleration. With ``settle_samples`` = 1 (velocities that
    are themselves differences of positions, as the hardware's encoders give:
    the first velocity after an impact straddles it) the first sample of a
    domain is not differenced either. A measurement that is not finite (a sensor fault) is
    skipped: the history holds, and the next good sample is differenced
    against the last good one, over the time between them.
    """

    def __init__(self, model: PlanarModel, period_s: float, n_average: int,
                 socket_model: PlanarModel | None = None, settle_samples: int = 0):
        if n_average < 1:
            raise ValueError("n_average must be >= 1")
        super().__init__(model)
        self.model, self.period, self.n = model, period_s, n_average
        self.settle = settle_samples
        self.socket_model = socket_model
        self._history = self.DeclareAbstractState(AbstractValue.Make(_History(n_average)))
        # 𝓕_{k−1}, computed once per tick and shared by the output and the update.
        self._newest_cache = self.DeclareCacheEntry(
            "newest residual (eq. 11)", ValueProducer(
                allocate=lambda: AbstractValue.Make(None),
                calc=lambda context, value: value.set_value(self._newest(context))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._update)
        self._declare_outputs(self._average, lambda c: len(self._current_residuals(c)))

    def _history_of(self, context) -> _History:
        return context.get_abstract_state(int(self._history)).get_value()

    def _newest(self, context) -> np.ndarray | None:
        """𝓕_{k−1} from this tick's sample and the stored one, and the net force
        D̄ q̈̄^est + H̄ − B̄ u_s on the socket model, stacked (None if unavailable)."""
        history = self._history_of(context)
        x = self.x_port.Eval(context)
        domain = self.domain_port.Eval(context)[0]
        if (history.v is None or domain != history.domain or not np.all(np.isfinite(x))
                or history.in_domain <= self.settle):
            return None
        dt = context.get_time() - history.t
        if dt <= 0.0:
            return None
        args = (history.q, history.v, x[self.nq:], dt, self.u_port.Eval(context),
                self.JtL_port.Eval(context))
        socket = residual_dynamics(self.socket_model or self.model, *args)
        # Eq. 11 on the QP's own model differs only with a socket model, in stance.
        own = (residual_dynamics(self.model, *args)
               if self.socket_model is not None and domain == PS else socket)
        return np.concatenate([own, socket + args[-1]])

    def _current_residuals(self, context) -> list[np.ndarray]:
        """The last N residuals of the current domain, this tick's newest included."""
        history = self._history_of(context)
        same = history.domain == self.domain_port.Eval(context)[0]
        residuals = list(history.residuals) if same else []
        newest = self._newest_cache.Eval(context)
        if newest is not None:
            residuals = (residuals + [newest])[-self.n:]
        return residuals

    def _average(self, context) -> np.ndarray:
        """𝓕^avg of eq. 12 and the average net force, stacked."""
        residuals = self._current_residuals(context)
        if not residuals:
            return np.zeros(2 * self.nv)
        return np.mean(residuals, axis=0)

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
            new.in_domain = old.in_domain
        if newest is not None:
            new.residuals.append(newest)
        new.q, new.v = x[:self.nq].copy(), x[self.nq:].copy()
        new.t, new.domain = context.get_time(), domain
        new.in_domain += 1
        state.get_mutable_abstract_state(int(self._history)).set_value(new)
