"""The generalized-momentum observer on the prosthesis subsystem, driven by Drake's
own integration of eq. 4 with a known external torque (issue 16, item 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from drake_prosthesis.estimation.momentum_observer import (
    MomentumObserver,
    filter_gain,
    momentum_rate_terms,
)
from drake_prosthesis.models.names import PNS

CUTOFF_HZ = 20.0


class _ExternalTorque(LeafSystem):
    """τ_ext(t) = τ_0 + a sin(ω t) (a = 0: constant), into the plant's generalized force."""

    def __init__(self, tau0, amplitude, omega):
        super().__init__()
        self.tau0, self.a, self.omega = np.asarray(tau0, float), np.asarray(amplitude, float), omega
        self.DeclareVectorOutputPort("tau", len(self.tau0), self._calc)

    def value(self, t: float) -> np.ndarray:
        return self.tau0 + self.a * math.sin(self.omega * t)

    def _calc(self, context, out: BasicVector) -> None:
        out.SetFromVector(self.value(context.get_time()))


class _ContinuousObserver(LeafSystem):
    """r = K_O (p − ∫(B u + w + r) ds − p(0)) integrated as a continuous state z =
    ∫(B u + w + r) ds (De Luca & Mattone): the observer the discrete one approximates."""

    def __init__(self, model, u, K_O):
        super().__init__()
        self.model, self.Bu, self.K = model, model.B @ u, K_O
        n = model.nv
        self.x_port = self.DeclareVectorInputPort("x", 2 * n)
        self.DeclareContinuousState(n)
        self.p0 = None
        self.DeclareVectorOutputPort("r", n, self._r,
                                     prerequisites_of_calc={self.all_sources_ticket()})

    def p(self, context) -> np.ndarray:
        x = self.x_port.Eval(context)
        n = self.model.nv
        return np.array(self.model.mass_matrix(x[:n])) @ x[n:]

    def r(self, context) -> np.ndarray:
        z = context.get_continuous_state_vector().CopyToVector()
        return self.K * (self.p(context) - z - self.p0)

    def _r(self, context, out) -> None:
        out.SetFromVector(self.r(context))

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        x = self.x_port.Eval(context)
        n = self.model.nv
        w = momentum_rate_terms(self.model, x[:n], x[n:])
        derivatives.get_mutable_vector().SetFromVector(self.Bu + w + self.r(context))


def _gravity_hold(model, q) -> np.ndarray:
    """The generalized force that holds the subsystem at rest at q (−H at q̇ = 0)."""
    return np.array(model.bias(q, np.zeros(model.nv)))


def _rig(model, period, tau0, amplitude=None, omega=0.0, continuous=False):
    """Drake's MultibodyPlant of the prosthesis subsystem (free, as in swing), a
    constant knee torque u, the external torque, the observer on the exact state."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    Parser(plant).AddModels(str(model.urdf))
    plant.Finalize()
    n = model.nv
    u = np.array([3.0])
    builder.Connect(builder.AddSystem(ConstantVectorSource(u)).get_output_port(),
                    plant.get_actuation_input_port())
    torque = builder.AddSystem(_ExternalTorque(tau0, np.zeros(n) if amplitude is None
                                               else amplitude, omega))
    builder.Connect(torque.get_output_port(), plant.get_applied_generalized_force_input_port())
    observer = builder.AddSystem(MomentumObserver(model, period, CUTOFF_HZ))
    builder.Connect(plant.get_state_output_port(), observer.GetInputPort("x_bar"))
    for port, value in (("u_s", u), ("Jh_T_lambda", np.zeros(n)), ("domain", [PNS])):
        builder.Connect(builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
                        .get_output_port(), observer.GetInputPort(port))
    cont = None
    if continuous:
        cont = builder.AddSystem(_ContinuousObserver(model, u, 2 * math.pi * CUTOFF_HZ))
        builder.Connect(plant.get_state_output_port(), cont.GetInputPort("x"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    root.SetAccuracy(1e-11)
    pc = plant.GetMyMutableContextFromRoot(root)
    q0 = np.zeros(n)
    q0[model.q_index("base_z")] = 0.9
    q0[model.q_index("prosthesis_knee")] = 0.3
    plant.SetPositions(pc, q0)
    plant.SetVelocities(pc, np.array([0.1, -0.05, 0.2, -0.3])[:n])
    if cont is not None:
        cont.p0 = np.array(model.mass_matrix(q0)) @ plant.GetVelocities(pc)
    return sim, observer, torque, cont, q0


def _estimate(sim, observer):
    return observer.GetOutputPort("F_hat").Eval(
        observer.GetMyContextFromRoot(sim.get_context())).copy()


def test_recovers_a_constant_external_torque(sub_sim):
    """Steady state: 𝓕̂ = τ_ext to 1e-6 (of the largest component), while the
    subsystem moves (the trapezoid's O(Δt²) error: 4.6e-6 at Δt = 1 ms)."""
    period = 2.5e-4
    hold = _gravity_hold(sub_sim, np.array([0.0, 0.9, 0.0, 0.3]))
    tau = hold + np.array([4.0, -6.0, 1.5, 0.8])
    sim, observer, _, _, _ = _rig(sub_sim, period, tau)
    errors = []
    for k in range(1, 1201):
        sim.AdvanceTo(k * period)
        if k * period >= 0.25:   # 31 time constants of 1/(2π 20 Hz)
            errors.append(np.max(np.abs(_estimate(sim, observer) - tau)))
    assert max(errors) / np.max(np.abs(tau)) < 1e-6, max(errors)


def test_step_response_time_constant(sub_sim):
    """A step of τ_ext: 𝓕̂ rises as 1 − exp(−t/T), T = 1/(2π f_c) within 5 %."""
    period = 5e-4
    hold = _gravity_hold(sub_sim, np.array([0.0, 0.9, 0.0, 0.3]))
    tau1 = hold + np.array([4.0, -6.0, 1.5, 0.8])
    step = np.array([0.0, 0.0, 0.0, 2.0])
    sim, observer, torque, _, _ = _rig(sub_sim, period, tau1)
    t0 = 0.2
    sim.AdvanceTo(t0)
    before = _estimate(sim, observer)
    torque.tau0 = tau1 + step    # the plant sees τ_ext + step from t0 on
    times, fractions = [], []
    for k in range(1, 81):
        sim.AdvanceTo(t0 + k * period)
        times.append(k * period)
        fractions.append((_estimate(sim, observer) - before)[3] / step[3])
    fractions = np.array(fractions)
    i = int(np.flatnonzero(fractions >= 1 - math.exp(-1))[0])
    # The 63.2 % crossing, interpolated between samples.
    f0, f1 = fractions[i - 1], fractions[i]
    crossing = times[i - 1] + (1 - math.exp(-1) - f0) / (f1 - f0) * period
    expected = 1 / (2 * math.pi * CUTOFF_HZ)
    assert abs(crossing - expected) / expected < 0.05, (crossing, expected)
    # And the fitted log-linear decay of the remaining error over three time constants.
    use = np.array(times) <= 3 * expected
    slope = np.polyfit(np.array(times)[use], np.log(1 - fractions[use]), 1)[0]
    assert abs(-1 / slope - expected) / expected < 0.05, (-1 / slope, expected)


def test_discrete_observer_tends_to_the_continuous_one(sub_sim):
    """With a time-varying τ_ext, max |𝓕̂_k − r(t_k)| shrinks with Δt (about second
    order: the trapezoid), to below 1e-5 of the torque at Δt = 0.25 ms."""
    hold = _gravity_hold(sub_sim, np.array([0.0, 0.9, 0.0, 0.3]))
    tau0 = hold + np.array([4.0, -6.0, 1.5, 0.8])
    amplitude = np.array([3.0, 5.0, 1.0, 2.0])
    gaps = []
    for period in (2e-3, 1e-3, 5e-4, 2.5e-4):
        sim, observer, _, cont, _ = _rig(sub_sim, period, tau0, amplitude, omega=20.0,
                                         continuous=True)
        gap = 0.0
        for k in range(1, int(round(0.4 / period)) + 1):
            sim.AdvanceTo(k * period)
            if k * period < 0.25:
                continue   # both forget their different starts (31 time constants)
            r = cont.GetOutputPort("r").Eval(cont.GetMyContextFromRoot(sim.get_context()))
            gap = max(gap, float(np.max(np.abs(_estimate(sim, observer) - r))))
        gaps.append(gap)
    scale = np.max(np.abs(tau0)) + np.max(amplitude)
    ratios = [a / b for a, b in zip(gaps, gaps[1:], strict=False)]
    # Measured: 6.5e-3, 3.1e-3, 5.1e-4, 9.4e-5 (ratios 2.1, 6.2, 5.4 per halving).
    assert all(r > 1.8 for r in ratios), (gaps, ratios)
    assert gaps[0] / gaps[-1] > 30, gaps          # over 8x in Δt: order > 1.6
    assert gaps[-1] / scale < 1e-5, gaps


def test_bledt_form_is_the_implemented_recursion():
    """y_k = γ y_{k−1} + (1 − γ)(β p_k + s_k), 𝓕̂_k = β p_k − y_k (Bledt et al.) equals
    𝓕̂_k = γ 𝓕̂_{k−1} + (1 − γ)((p_k − p_{k−1})/Δt − s_k), for any p, s sequences."""
    rng = np.random.default_rng(3)
    dt = 5e-3
    gamma = filter_gain(CUTOFF_HZ, dt)
    beta = (1 - gamma) / (gamma * dt)
    p, s = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    F = np.zeros(4)
    y = beta * p[0] - F
    for k in range(1, 50):
        y = gamma * y + (1 - gamma) * (beta * p[k] + s[k])
        F = gamma * F + (1 - gamma) * ((p[k] - p[k - 1]) / dt - s[k])
        assert np.allclose(beta * p[k] - y, F, atol=1e-9)


def test_rejects_a_non_positive_cutoff(sub_sim):
    with pytest.raises(ValueError):
        MomentumObserver(sub_sim, 1e-3, 0.0)


# --- the observer's bookkeeping: start-up, impacts, sensor faults ------------------------
class _Held:
    """An observer with fixed inputs, ticked by hand; ``tick`` returns its outputs at t_k
    (this tick's sample included)."""

    def __init__(self, model, period, cutoff_hz, settle=0, socket_model=None):
        self.obs = MomentumObserver(model, period, cutoff_hz, socket_model, settle_samples=settle)
        self.sim = Simulator(self.obs)
        self.context = self.sim.get_mutable_context()
        self.period, self.nq = period, model.nq

    def tick(self, k, q, v, u, JtL, domain):
        c, port = self.context, self.obs.GetInputPort
        port("x_bar").FixValue(c, np.concatenate([q, v]))
        port("u_s").FixValue(c, np.asarray(u, float))
        port("Jh_T_lambda").FixValue(c, np.asarray(JtL, float))
        port("domain").FixValue(c, [float(domain)])
        self.sim.AdvanceTo(k * self.period)
        self.sim.AdvancePendingEvents()          # this tick's update, with its inputs
        return {n: self.obs.GetOutputPort(n).Eval(c).copy()
                for n in ("F_hat", "net_force", "count")}


def _gravity(model, q) -> np.ndarray:
    """The generalized gravity force τ_g(q) from Drake, in a context of our own."""
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return plant.CalcGravityGeneralizedForces(context)


def test_start_up_is_the_running_mean_then_the_first_order_filter(sub_sim):
    """At rest (q̄̇ = 0: p = 0, w = τ_g) each residual is −B̄u − J̄_hᵀλ̄ − τ_g (by hand); the
    estimate after n residuals is their mean while (n−1)/n < γ, then γ 𝓕̂ + (1−γ) r.
    net_force filters the same without the J̄_hᵀλ̄ the QP assumed."""
    T, fc = 1e-3, 5.0
    rng = np.random.default_rng(7)
    q, v = rng.normal(size=sub_sim.nq) * 0.2, np.zeros(sub_sim.nv)
    obs = _Held(sub_sim, T, fc)
    gamma = math.exp(-2 * math.pi * fc * T)
    first = obs.tick(0, q, v, [0.0], np.zeros(sub_sim.nv), PNS)
    assert first["count"][0] == 0 and not np.any(first["F_hat"])
    est = net = None
    residuals = []
    for k in range(1, 60):
        u, JtL = rng.normal(size=1) * 30, rng.normal(size=sub_sim.nv) * 20
        r_net = -(sub_sim.B @ u) - _gravity(sub_sim, q)
        r = r_net - JtL
        residuals.append(r)
        n = len(residuals)
        g = min(gamma, (n - 1) / n)
        est = r if est is None else g * est + (1 - g) * r
        net = r_net if net is None else g * net + (1 - g) * r_net
        out = obs.tick(k, q, v, u, JtL, PNS)
        assert out["count"][0] == n
        np.testing.assert_allclose(out["F_hat"], est, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(out["net_force"], net, rtol=1e-9, atol=1e-7)
        if n <= 30:                             # (n−1)/n < γ = 0.969 up to n = 31
            np.testing.assert_allclose(out["F_hat"], np.mean(residuals, axis=0), rtol=1e-9,
                                       atol=1e-7)


def test_an_impact_restarts_the_observer_and_settle_samples_wait_one_more(sub_sim):
    """A domain switch clears the estimate (its first sample is not differenced); with
    settle_samples = 1 the second sample of a domain is not either; a NaN sample is
    skipped and the next good one closes the longer interval."""
    from drake_prosthesis.models.names import PS

    T = 1e-3
    rng = np.random.default_rng(8)
    q, v, u, JtL = rng.normal(size=sub_sim.nq) * 0.2, np.zeros(sub_sim.nv), [10.0], \
        np.zeros(sub_sim.nv)
    for settle in (0, 1):
        obs = _Held(sub_sim, T, 20.0, settle=settle)
        counts = [obs.tick(k, q, v, u, JtL, PNS)["count"][0] for k in range(4)]
        counts += [obs.tick(k, q, v, u, JtL, PS)["count"][0] for k in range(4, 8)]
        expected = [0, 1, 2, 3, 0, 1, 2, 3] if settle == 0 else [0, 0, 1, 2, 0, 0, 1, 2]
        assert counts == expected, settle
    obs = _Held(sub_sim, T, 20.0)
    for k in range(3):
        obs.tick(k, q, v, u, JtL, PNS)
    held = obs.tick(3, np.full(sub_sim.nq, np.nan), v, u, JtL, PNS)
    assert held["count"][0] == 2                       # the NaN sample added nothing
    after = obs.tick(4, q, v, u, JtL, PNS)
    assert after["count"][0] == 3
    np.testing.assert_allclose(after["F_hat"], -(sub_sim.B @ np.asarray(u)) -
                               _gravity(sub_sim, q), rtol=1e-9, atol=1e-7)
