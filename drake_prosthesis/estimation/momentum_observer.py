"""The generalized-momentum observer of the interaction force (beyond the paper).

De Luca & Mattone (ICRA 2003); Haddadin, De Luca & Albu-Schäffer (T-RO
2017). On the subsystem of eq. 4, in the form D̄ q̈̄ + H̄ = B̄ u_s + J̄_hᵀ λ̄_h + 𝓕,
the generalized momentum p = D̄(q̄) q̄̇ obeys

    ṗ = B̄ u_s + J̄_hᵀ λ̄_h + w(q̄, q̄̇) + 𝓕,    w = Ḋ̄ q̄̇ − H̄  (= Cᵀq̄̇ − g when
                                                   D̄ is symmetric, H̄ = C q̄̇ + g),

and the observer r = K_O (p − ∫(B̄ u_s + J̄_hᵀ λ̄_h + w + r) ds − p(0)) has
ṙ = K_O (𝓕 − r): a first-order low-pass of the residual 𝓕 with K_O = 2π f_c,
without the acceleration. 𝓕 is the quantity eq. 11 estimates (J̄_fᵀ F_f plus
what the model misses); the holonomic force J̄_hᵀ λ̄_h at the pinned foot is
the QP's of the last tick, as the eq. 10-12 estimator subtracts it.

Discrete form (Bledt et al., ICRA 2018), γ = exp(−2π f_c Δt),
β = (1 − γ)/(γ Δt):

    y_k = γ y_{k−1} + (1 − γ)(β p_k + B̄ u_{k−1} + J̄_hᵀ λ̄_{k−1} + w̃_k),   𝓕̂_k = β p_k − y_k.

Subtracting γ 𝓕̂_{k−1} = γ β p_{k−1} − γ y_{k−1} and using γβ = (1 − γ)/Δt:

    𝓕̂_k = γ 𝓕̂_{k−1} + (1 − γ) [(p_k − p_{k−1})/Δt − B̄ u_{k−1} − J̄_hᵀ λ̄_{k−1} − w̃_k],

which is what this system computes (it admits a varying Δt, after a skipped
faulty sample): the exact zero-order-hold discretization of ṙ = K_O(𝓕 − r)
driven by the residual of the momentum's change over the tick. The torque
and λ̄_h are last tick's (held over [t_{k−1}, t_k]); w̃_k is the trapezoid
½(w(x_{k−1}) + w(x_k)) over the same interval (Bledt et al. take w(x_k); both
tend to the continuous observer as Δt → 0, the trapezoid with second-order
error). Ḋ̄ q̄̇ is the derivative of D̄ along q̄̇ (a central difference of D̄: it
holds for the reflected-inertia models too, whose D̄ is not symmetric).

Start of a domain: an impact makes p jump, so, as the eq. 10-12 estimator
clears its average, the observer restarts at a domain switch (and after
``settle_samples`` more samples for encoder velocities that straddle the
impact). It starts as the running mean of the residuals it has, γ_n =
min(γ, (n − 1)/n) for the n-th residual, and is the exponential filter of
f_c from n ≥ 1/(1 − γ): an estimate from the first residual, not a slow rise
from zero.

Ports and outputs are the ``ForceEstimator``'s: ``F_hat`` (𝓕̂ on ``model``,
the QP's), ``net_force`` (the observer of D̄ q̈̄ + H̄ − B̄ u_s on
``socket_model``, the prosthesis's own eq. 4: the physical J̄_hᵀ λ_h + J̄_fᵀ F_f
that Fig. 4b compares; in swing and without a socket model, on ``model``)
and ``count`` (residuals in the current domain, 0: no estimate yet).
"""


import dataclasses as dc
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import ValueProducer

from drake_prosthesis.common.config_io import require_positive
from drake_prosthesis.estimation.force_source import ForceSource
from drake_prosthesis.models.names import PS
from drake_prosthesis.plant.planar_model import PlanarModel

#: The relative step of the central difference of D̄ along q̄̇ (in q̄ units).
_DIFF_STEP = 1e-5


@dc.dataclass
class MomentumObserverConfig:
    """The generalized-momentum observer (``id-clf-qp-mo``, ``id-clf-qp-mo-ri``)."""

    #: Cut-off frequency f_c of the observer's first-order response (Hz): K_O = 2π f_c.
    cutoff_hz: float = 20.0

    def validate(self, path: str) -> None:
        require_positive(path, "cutoff_hz", self.cutoff_hz)


def momentum_rate_terms(model: PlanarModel, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """w(q̄, q̄̇) = Ḋ̄ q̄̇ − H̄: ṗ − B̄ u_s − J̄_hᵀ λ̄_h − 𝓕 (module docstring).

    Ḋ̄ q̄̇ = (D̄(q̄ + h q̄̇) − D̄(q̄ − h q̄̇)) q̄̇ / (2h), h = ``_DIFF_STEP`` / ‖q̄̇‖
    (the subsystem's q̄̇ is its v: planar base joints and revolute joints).
    """
    speed = float(np.linalg.norm(v))
    w = -np.array(model.bias(q, v))
    if speed == 0.0:
        return w
    h = _DIFF_STEP / speed
    D_plus = np.array(model.mass_matrix(q + h * v))
    D_minus = np.array(model.mass_matrix(q - h * v))
    return w + (D_plus - D_minus) @ v / (2 * h)


def filter_gain(cutoff_hz: float, dt: float) -> float:
    """γ = exp(−2π f_c Δt): the exact ZOH discretization of ṙ = 2π f_c (𝓕 − r)."""
    return math.exp(-2 * math.pi * cutoff_hz * dt)


@dc.dataclass
class _Sample:
    """Per model: the momentum and w at the stored sample."""

    p: np.ndarray
    w: np.ndarray


@dc.dataclass
class _ObserverState:
    """The observer's memory: last sample, and the filtered residuals of the domain."""

    q: "np.ndarray | None" = None
    v: np.ndarray | None = None
    t: float | None = None
    domain: float | None = None
    #: Samples stored in the current domain (the stored one included).
    in_domain: int = 0
    #: Residuals filtered into ``estimate`` in the current domain.
    count: int = 0
    #: The stored sample's (p, w) on the QP's model and on the socket model.
    own: _Sample | None = None
    socket: _Sample | None = None
    #: 𝓕̂ and the net force, stacked (2 nv), after ``count`` residuals.
    estimate: np.ndarray | None = None


class MomentumObserver(ForceSource):
    """Generalized-momentum observer, updated at the controller's rate.

    Inputs: ``x_bar``, ``u_s`` and ``Jh_T_lambda`` of the controller's last
    tick, ``domain``. Outputs: ``F_hat``, ``net_force``, ``count`` (module
    docstring): at tick k they include the residual this tick's sample
    completes, so the controller's update at k reads 𝓕̂ through t_k, as it
    reads eq. 12's 𝓕^avg. A measurement that is not finite is skipped (the
    observer holds; the next good sample closes the longer interval).
    """

    def __init__(self, model: PlanarModel, period_s: float, cutoff_hz: float,
                 socket_model: PlanarModel | None = None, settle_samples: int = 0):
        if not cutoff_hz > 0:
            raise ValueError("cutoff_hz must be > 0")
        super().__init__(model)
        self.model, self.period, self.cutoff_hz = model, period_s, cutoff_hz
        self.socket_model = socket_model
        self.settle = settle_samples
        self._state = self.DeclareAbstractState(AbstractValue.Make(_ObserverState()))
        # This tick's observer state, computed once and shared by the outputs and the update.
        self._next_cache = self.DeclareCacheEntry(
            "observer state after this tick's sample", ValueProducer(
                allocate=lambda: AbstractValue.Make(_ObserverState()),
                calc=lambda context, value: value.set_value(self._next(context))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._update)
        self._declare_outputs(self._estimate, lambda c: self._next_cache.Eval(c).count)

    def _stored(self, context) -> _ObserverState:
        return context.get_abstract_state(int(self._state)).get_value()

    def _models(self, domain: float) -> tuple[PlanarModel, PlanarModel]:
        """(QP's model, socket model) in ``domain``: the augmented model is stance's only."""
        socket = self.socket_model or self.model
        return (self.model if domain == PS else socket), socket

    def _next(self, context) -> _ObserverState:
        """The observer state once this tick's sample is taken in."""
        old = self._stored(context)
        x = self.x_port.Eval(context)
        if not np.all(np.isfinite(x)):
            return old  # a faulty measurement: keep the observer as it is
        domain = self.domain_port.Eval(context)[0]
        q, v = x[:self.nq].copy(), x[self.nq:].copy()
        own_model, socket_model = self._models(domain)
        new = _ObserverState(q, v, context.get_time(), domain)
        new.own = _Sample(own_model.mass_matrix(q) @ v, momentum_rate_terms(own_model, q, v))
        new.socket = (new.own if socket_model is own_model else _Sample(
            socket_model.mass_matrix(q) @ v, momentum_rate_terms(socket_model, q, v)))
        same = old.domain == domain and old.q is not None
        if same and new.t <= old.t:
            return old  # this instant's sample is already in
        new.in_domain = old.in_domain + 1 if same else 1
        if not same or old.in_domain <= self.settle:
            return new
        dt = new.t - old.t
        u, JtL = self.u_port.Eval(context), self.JtL_port.Eval(context)
        Bu = own_model.B @ u
        residual = np.concatenate([
            (new.own.p - old.own.p) / dt - Bu - JtL - 0.5 * (old.own.w + new.own.w),
            (new.socket.p - old.socket.p) / dt - Bu - 0.5 * (old.socket.w + new.socket.w)])
        new.count = old.count + 1
        gamma = min(filter_gain(self.cutoff_hz, dt), (new.count - 1) / new.count)
        new.estimate = (residual if old.estimate is None
                        else gamma * old.estimate + (1 - gamma) * residual)
        return new

    def _estimate(self, context) -> np.ndarray:
        """𝓕̂ and the net force, stacked (zeros before the domain's first residual)."""
        state = self._next_cache.Eval(context)
        return np.zeros(2 * self.nv) if state.estimate is None else state.estimate

    def _update(self, context, state) -> None:
        state.get_mutable_abstract_state(int(self._state)).set_value(
            self._next_cache.Eval(context))
