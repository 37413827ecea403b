"""Checks of the physics against computations that do not share the code's formulas.

Where the rest of the suite compares a module with itself (its own P, γ and
ν_pd, its own Jacobians), these compare it with something else: finite
differences of y(q) computed here from Drake's point positions and a Bézier
written out by hand, the RES-CLF's closed form for one output, a hand-written
eq. 11-12 average, Winter's literal table values, synthetic logs with known
answers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from conftest import care_by_hand, load
from drake_prosthesis.control.human_controller import HumanControlConfig, HumanController
from drake_prosthesis.control.id_clf_qp import IDCLFQP, QPWeights
from drake_prosthesis.control.interaction_force_oracle import InteractionForceOracle
from drake_prosthesis.control.prosthesis_controller import Diagnostics
from drake_prosthesis.control.res_clf import RESCLF
from drake_prosthesis.estimation.force_estimator import ForceEstimator, residual_dynamics
from drake_prosthesis.gait.gait_file import DomainGait, load_gait
from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.gait.phase_variable import phase
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.constraints import InterfaceConstraint, PointContact
from drake_prosthesis.plant.dynamics import affine_in_torque, solve_constrained
from drake_prosthesis.plant.hybrid_plant import PNS, PS, HumanProsthesisPlant
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem
from drake_prosthesis.sim.metrics import (
    closed_loop_clf_fraction,
    controller_metrics,
    ground_contact_metrics,
    stance_recovery,
    tick_mean_nrmse,
)

SOCKET = "prosthesis_thigh"


# --- y(q) written out independently -------------------------------------------------
def _bezier_by_hand(alpha: np.ndarray, s: float) -> np.ndarray:
    """Σ_k α_k C(M, k) s^k (1 − s)^(M−k), term by term."""
    M = alpha.shape[1] - 1
    return sum(alpha[:, k] * math.comb(M, k) * s**k * (1 - s) ** (M - k) for k in range(M + 1))


def _theta_by_hand(model, q: np.ndarray, stance_sole: str) -> float:
    """θ(q) = atan2(x_socket − x_sole, z_socket − z_sole), from Drake's positions
    in a context of this test's own."""
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    world = plant.world_frame()

    def position(frame: str) -> np.ndarray:
        return plant.CalcPointsPositions(context, plant.GetFrameByName(frame), np.zeros(3),
                                         world)[:, 0]

    r = position(SOCKET) - position(stance_sole)
    return math.atan2(r[0], r[2])


def _tau_by_hand(model, q, g: DomainGait) -> float:
    return (_theta_by_hand(model, q, g.stance_foot) - g.theta_plus) / (g.theta_minus
                                                                      - g.theta_plus)


def _y_by_hand(model, q, g: DomainGait) -> np.ndarray:
    rows = [model.q_index(j) for j in g.outputs]
    return q[rows] - _bezier_by_hand(g.alpha, _tau_by_hand(model, q, g))


def _outputs(model, q, v, g: DomainGait):
    """The code under test: the outputs' terms of eq. "yddot"."""
    return output_terms(model, q, v, g)


def _phase(model, q, v, g: DomainGait):
    """The code under test: the phase variable's τ, τ̇, J_τ, J̇_τ q̇."""
    return phase(model, q, v, g.stance_foot, g.theta_plus, g.theta_minus)


def _motion(model, seed: int, interface_rigid: bool):
    """A smooth motion q(t) = q₀ + v₀ t + ½ a t² through a random state."""
    rng = np.random.default_rng(seed)
    q0 = rng.normal(scale=0.3, size=model.nq)
    v0 = rng.normal(scale=1.5, size=model.nv)
    a = rng.normal(scale=5.0, size=model.nv)
    if interface_rigid and model.has_joint("socket_x"):
        for j in ("socket_x", "socket_z", "socket_pitch"):
            q0[model.q_index(j)] = v0[model.v_index(j)] = a[model.v_index(j)] = 0.0
    return q0, v0, a


def _gait_around(model, q, stance: str, outputs: list[str], seed: int) -> DomainGait:
    """Random Bézier outputs with θ± bracketing θ(q), so τ(q) lies inside (0, 1)
    and y_d', y_d'' are far from zero."""
    theta = _theta_by_hand(model, q, stance)
    rng = np.random.default_rng(100 + seed)
    rows = [model.q_index(j) for j in outputs]
    bezier = [list(q[r] + rng.normal(scale=0.5, size=6)) for r in rows]
    return DomainGait(name="ps", stance_foot=stance, theta_plus=theta - 0.35 + 0.1 * rng.random(),
                      theta_minus=theta + 0.3, outputs=outputs, bezier=bezier)


CASES = [("sub_sim", "prosthesis_sole", ["prosthesis_knee"]),
         ("sub_full", "prosthesis_sole", ["prosthesis_knee", "prosthesis_ankle"]),
         ("full_sim", "left_sole", ["left_hip", "left_knee", "right_hip"]),
         ("full_sim", "prosthesis_sole", ["left_hip", "left_knee", "right_hip",
                                          "prosthesis_knee"])]
H_FD = 1e-3


def _finite_differences(f, q0, v0, a):
    """f(0), f'(0), f''(0) along q(t): central differences at h and h/2 with one
    Richardson step (error O(h⁴), about 1e-10 relative here)."""
    def at(t):
        return np.atleast_1d(f(q0 + v0 * t + 0.5 * a * t * t))

    def central(h):
        fm, f0, fp = at(-h), at(0.0), at(h)
        return (fp - fm) / (2 * h), (fp - 2 * f0 + fm) / h**2, f0

    d1, d2, f0 = central(H_FD)
    e1, e2, _ = central(H_FD / 2)
    return (4 * e1 - d1) / 3, (4 * e2 - d2) / 3, f0


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("fixture, stance, outputs", CASES)
def test_output_derivatives_match_finite_differences_of_y_of_q(request, fixture, stance,
                                                               outputs, seed):
    """ẏ = J_y q̇ and ÿ = J_y q̈ + J̇_y q̇ against d/dt, d²/dt² of y(q(t)) computed here."""
    model = request.getfixturevalue(fixture)
    q0, v0, a = _motion(model, seed, interface_rigid=fixture.startswith("full"))
    g = _gait_around(model, q0, stance, outputs, seed)
    out = _outputs(model, q0, v0, g)
    assert 0.0 < out.tau < 1.0
    joints_v = v0[[model.v_index(j) for j in outputs]]
    for qdd in (a, np.zeros_like(a)):  # along q̈ = 0, ÿ is the bias J̇_y q̇ alone
        y_dot_fd, y_ddot_fd, y0 = _finite_differences(lambda q: _y_by_hand(model, q, g),
                                                      q0, v0, qdd)
        assert out.y == pytest.approx(y0, abs=1e-12)
        assert out.y_dot == pytest.approx(y_dot_fd, rel=1e-7, abs=1e-8)
        assert out.J @ v0 == pytest.approx(y_dot_fd, rel=1e-7, abs=1e-8)
        assert out.J @ qdd + out.Jdot_v == pytest.approx(y_ddot_fd, rel=1e-6, abs=1e-6)
    # The check has teeth: the phase part of J_y is a real part of ẏ, the bias of ÿ.
    assert np.abs(out.J @ v0 - joints_v).max() > 1e-2 * np.abs(y_dot_fd).max()
    assert np.abs(out.Jdot_v).max() > 0.1


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("fixture, stance, outputs", CASES)
def test_phase_rate_and_acceleration_match_finite_differences(request, fixture, stance,
                                                              outputs, seed):
    """τ̇ = J_τ q̇ and τ̈ = J_τ q̈ + J̇_τ q̇ (the θ̈ bias) against τ(q(t)) computed here."""
    model = request.getfixturevalue(fixture)
    q0, v0, a = _motion(model, seed, interface_rigid=fixture.startswith("full"))
    g = _gait_around(model, q0, stance, outputs, seed)
    ph = _phase(model, q0, v0, g)
    for qdd in (a, np.zeros_like(a)):  # along q̈ = 0, τ̈ is the bias J̇_τ q̇ alone
        tau_dot_fd, tau_ddot_fd, tau0 = _finite_differences(
            lambda q: _tau_by_hand(model, q, g), q0, v0, qdd)
        assert ph.tau == pytest.approx(tau0[0], abs=1e-12)
        assert ph.tau_dot == pytest.approx(tau_dot_fd[0], rel=1e-7, abs=1e-8)
        assert float(ph.J @ v0) == pytest.approx(tau_dot_fd[0], rel=1e-7, abs=1e-8)
        assert float(ph.J @ qdd) + ph.Jdot_v == pytest.approx(tau_ddot_fd[0], rel=1e-6,
                                                               abs=1e-7)
    assert abs(ph.Jdot_v) > 1e-3  # the bias is not negligible at this state
    out = _outputs(model, q0, v0, g)
    assert out.tau_dot == pytest.approx(tau_dot_fd[0], rel=1e-7, abs=1e-8)


# --- RES-CLF: the closed form for one output -----------------------------------------
@pytest.mark.parametrize("q1, q2, eps", [(1.0, 1.0, 0.05), (1.0, 1.0, 0.1), (4.0, 0.5, 0.2),
                                         (0.3, 2.0, 0.05)])
def test_res_clf_equals_the_closed_form_for_one_output(q1, q2, eps):
    clf = RESCLF(1, eps, np.diag([q1, q2]))
    P = care_by_hand(q1, q2)
    assert clf.P == pytest.approx(P, rel=1e-9)
    P_eps = np.diag([1 / eps, 1.0]) @ P @ np.diag([1 / eps, 1.0])
    assert clf.P_eps == pytest.approx(P_eps, rel=1e-9)
    gamma = min(q1, q2) / np.linalg.eigvalsh(P).max()
    assert clf.gamma == pytest.approx(gamma, rel=1e-9)
    assert clf.rate == pytest.approx(gamma / eps, rel=1e-9)
    assert clf.c1 == pytest.approx(np.linalg.eigvalsh(P).min(), rel=1e-9)
    # ν_pd = −(p12/ε²) y − (p22/ε) ẏ, the LQR gains Gᵀ P scaled by ε.
    assert clf.Kp[0, 0] == pytest.approx(P[0, 1] / eps**2, rel=1e-9)
    assert clf.Kd[0, 0] == pytest.approx(P[1, 1] / eps, rel=1e-9)


def _expm(A: np.ndarray) -> np.ndarray:
    """e^A of a diagonalizable matrix, by its eigenvectors."""
    w, V = np.linalg.eig(A)
    return (V @ np.diag(np.exp(w)) @ np.linalg.inv(V)).real


@pytest.mark.parametrize("seed", range(4))
def test_res_clf_vdot_matches_finite_differences_along_the_flow(seed):
    """L_F V + L_G V ν is d/dt V(ξ(t)) along ξ̇ = F ξ + G ν (finite differences of
    V(ξ) = ξᵀ P_ε ξ with P_ε by hand), and under ν_pd the closed loop's V decays at
    least at the rate γ/ε, measured on the exact flow."""
    rng = np.random.default_rng(seed)
    eps = [0.05, 0.1, 0.2, 0.5][seed]
    clf = RESCLF(1, eps)
    P_eps = np.diag([1 / eps, 1.0]) @ care_by_hand(1.0, 1.0) @ np.diag([1 / eps, 1.0])

    def V(xi):
        return float(xi @ P_eps @ xi)

    F, G = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    for _ in range(20):
        xi, nu = rng.normal(size=2), rng.normal(scale=10.0, size=1)
        xi_dot = F @ xi + G @ nu
        h = 1e-6
        vdot_fd = (V(xi + h * xi_dot) - V(xi - h * xi_dot)) / (2 * h)
        assert clf.LfV(xi) + float(clf.LgV(xi) @ nu) == pytest.approx(vdot_fd, rel=1e-6,
                                                                         abs=1e-6)
    # Closed loop ξ̇ = (F − G K) ξ with ν_pd: V(t) ≤ V(0) e^{−(γ/ε) t}.
    K = np.hstack([clf.Kp, clf.Kd])
    A = F - G @ K
    gamma = 1.0 / np.linalg.eigvalsh(care_by_hand(1.0, 1.0)).max()
    for _ in range(20):
        xi0 = rng.normal(size=2)
        for t in np.linspace(0.01, 5.0, 30) * eps:
            xi_t = _expm(A * t) @ xi0
            assert V(xi_t) <= V(xi0) * math.exp(-gamma / eps * t) * (1 + 1e-9)


# --- the estimator's N-sample average (eq. 11-12), by hand ---------------------------
class _Trajectory(LeafSystem):
    """x̄(t) = (q̄(t), q̄̇(t)) of a smooth motion, q̄(t) = q₀ + v₀ t + c sin(ω t)."""

    def __init__(self, q0, v0, c, omega):
        super().__init__()
        self.q0, self.v0, self.c, self.omega = q0, v0, c, omega
        self.DeclareVectorOutputPort("x_bar", 2 * len(q0), self._calc)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        w = self.omega
        return (self.q0 + self.v0 * t + self.c * np.sin(w * t),
                self.v0 + self.c * w * np.cos(w * t))

    def _calc(self, context, output: BasicVector) -> None:
        output.SetFromVector(np.concatenate(self.state(context.get_time())))


def _residual_by_hand(model, q, v, v_next, dt, u, JtL) -> np.ndarray:
    """Eq. 11 from Drake's D and C q̇ − g in a context of this test's own."""
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    D = plant.CalcMassMatrix(context)
    H = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    return D @ (v_next - v) / dt + H - plant.MakeActuationMatrix() @ u - JtL


@pytest.mark.parametrize("n_average", [1, 10])
def test_estimator_output_is_the_mean_of_the_last_n_residuals(sub_sim, n_average):
    model, dt = sub_sim, 1e-3
    rng = np.random.default_rng(7)
    traj = _Trajectory(rng.normal(scale=0.3, size=model.nq), rng.normal(size=model.nv),
                       rng.normal(scale=0.2, size=model.nq), 40.0)
    u, JtL = np.array([12.0]), rng.normal(scale=50.0, size=model.nv)
    builder = DiagramBuilder()
    source = builder.AddSystem(traj)
    est = builder.AddSystem(ForceEstimator(model, dt, n_average))
    for port, value in (("u_s", u), ("Jh_T_lambda", JtL), ("domain", np.zeros(1))):
        const = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(const.get_output_port(), est.GetInputPort(port))
    builder.Connect(source.get_output_port(), est.GetInputPort("x_bar"))
    sim = Simulator(builder.Build())
    est_context = est.GetMyContextFromRoot(sim.get_mutable_context())
    residuals = []
    for k in range(1, 30):
        sim.AdvanceTo(k * dt)
        (q0, v0), (_, v1) = traj.state((k - 1) * dt), traj.state(k * dt)
        residuals.append(_residual_by_hand(model, q0, v0, v1, dt, u, JtL))
        expected = np.mean(residuals[-n_average:], axis=0)
        got = est.GetOutputPort("F_hat").Eval(est_context)
        assert np.allclose(got, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max()), k
    # The average is not the newest residual (the motion makes them differ).
    spread = np.abs(residuals[-1] - np.mean(residuals[-10:], axis=0)).max()
    assert spread > 1e-3 * np.abs(residuals[-1]).max()


# --- Winter's literal table values ---------------------------------------------------
#: Winter (2009), Table 4.1: fraction of body mass, and radius of gyration about
#: the CoM as a fraction of segment length; lengths as fractions of height
#: (Fig. 4.1): HAT hip→shoulder 0.818 − 0.530, thigh 0.530 − 0.285, shank
#: 0.285 − 0.039.
WINTER_LITERAL = {"torso": (0.678, 0.496, 0.818 - 0.530),
                  "left_thigh": (0.100, 0.323, 0.530 - 0.285),
                  "left_shank": (0.0465, 0.302, 0.285 - 0.039)}


def _inertia_about_com(model, body: str) -> tuple[float, np.ndarray, float]:
    b = model.plant.GetBodyByName(body)
    M = b.CalcSpatialInertiaInBodyFrame(model.context_at(np.zeros(model.nq)))
    com = M.get_com()
    return M.get_mass(), com, M.Shift(com).CalcRotationalInertia().get_moments()[1]


@pytest.mark.parametrize("body", sorted(WINTER_LITERAL))
def test_segment_mass_and_inertia_are_winters_literal_fractions(full, body):
    subject = ModelParams().subject
    mass_fraction, rg_fraction, length_fraction = WINTER_LITERAL[body]
    m, _, inertia = _inertia_about_com(full, body)
    length = length_fraction * subject.height_m
    assert m == pytest.approx(mass_fraction * subject.mass_kg, rel=1e-9)
    assert inertia == pytest.approx(m * (rg_fraction * length) ** 2, rel=1e-6)


def test_foot_mass_and_inertia_are_winters_literal_fractions(full):
    """The foot: 0.0145 of body mass, radius of gyration 0.475 of the ankle-to-MT2
    length (Winter's LMAL-MT2), its CoM half-way along (0.50)."""
    subject = ModelParams().subject
    m, com, inertia = _inertia_about_com(full, "left_foot")
    length = 2.0 * math.hypot(com[0], com[2])   # CoM at 0.5 of the ankle-to-MT2 segment
    assert m == pytest.approx(0.0145 * subject.mass_kg, rel=1e-9)
    assert inertia == pytest.approx(m * (0.475 * length) ** 2, rel=1e-6)
    assert 0.08 < length / subject.height_m < 0.12  # ankle to the second metatarsal head


# --- sim/metrics.py on synthetic logs with known answers -----------------------------
def _diagnostics(n: int, **columns) -> np.ndarray:
    """A Diagnostics log of ``n`` ticks with the given columns (scalars or arrays)."""
    rows = np.zeros((n, len(Diagnostics._fields)))
    for name, value in columns.items():
        rows[:, Diagnostics._fields.index(name)] = value
    return rows


def test_closed_loop_clf_fraction_counts_measured_decrease_against_the_rate():
    """Ticks 0-9: V decays at exactly half the rate asked (fails), 10-19 at twice it
    (met); a swing tick and a failed QP tick each break a pair."""
    T, rate = 1e-3, 20.0
    n = 30
    rates = np.r_[np.full(10, rate / 2), np.full(10, 2 * rate), np.full(10, 2 * rate)]
    V = np.exp(-np.cumsum(rates) * T)
    domain = np.zeros(n)
    domain[24] = PNS
    solved = np.ones(n)
    solved[27] = 0.0
    diag = _diagnostics(n, V=V, bound=-rate * V, qp_solved=solved, domain=domain)
    # Pairs (k, k+1) of solved ps ticks: 29 less the 4 through ticks 24 and 27. One is
    # met when V_{k+1}/V_k = e^(−rates[k+1] T) ≤ e^(−rate T), i.e. k + 1 ≥ 10: k = 9..28,
    # 20 pairs less the 4 broken ones.
    met, pairs = 16, 25
    assert closed_loop_clf_fraction(diag, T) == pytest.approx(met / pairs)
    assert closed_loop_clf_fraction(_diagnostics(3, V=V[:3], domain=PNS), T) is None


def test_stance_recovery_is_the_fraction_of_stance_before_the_error_falls_below_1_deg():
    y = np.r_[np.zeros(5), np.radians(np.linspace(3.0, 0.0, 20)), np.zeros(5)]
    domain = np.r_[np.full(5, PNS), np.full(20, PS), np.full(5, PNS)]
    r = stance_recovery(_diagnostics(30, y=y, domain=domain))
    below = np.flatnonzero(np.abs(y[6:25]) < np.radians(1.0))[0] + 1
    assert r["stances_starting_off_trajectory"] == 1
    assert r["stance_recovery_fraction_median"] == pytest.approx(below / 20)
    assert r["stance_start_error_deg_median"] == pytest.approx(np.degrees(y[6]))


def test_ground_contact_metrics_count_the_floors_pulls_and_the_loaded_friction_ratio():
    # t = 0 (before the first ticks: left out), a loaded sample, a pull of two
    # samples, a loaded sample, a pull of one, and a sample near lift-off whose
    # ratio (50) says nothing about slipping.
    lam = np.array([[0.0, -500.0], [10.0, 100.0], [0.0, -5.0], [3.0, -7.0], [30.0, 100.0],
                    [0.0, -1.0], [50.0, 1.0]])
    m = ground_contact_metrics(lam, log_period_s=2e-3, weight_n=500.0)
    assert m["ground_normal_force_min_N"] == -7.0
    assert m["ground_pull_events"] == 2
    assert m["ground_pull_time_s"] == pytest.approx(3 * 2e-3)
    assert m["ground_friction_ratio_max"] == pytest.approx(0.3)
    assert m["ground_friction_ratio_p95"] == pytest.approx(0.1 + 0.95 * 0.2)


def test_controller_metrics_of_a_synthetic_run():
    T, n = 1e-3, 40
    rng = np.random.default_rng(3)
    domain = np.r_[np.full(30, PS), np.full(10, PNS)]
    y = np.radians(np.r_[np.full(30, 2.0), np.full(10, 5.0)])
    solved, failed = np.r_[np.ones(28), np.zeros(12)], np.r_[np.zeros(28), 1.0, 1.0, np.zeros(10)]
    V = np.ones(n)
    vdot = np.r_[np.full(21, -30.0), np.full(19, 5.0)]   # 21 of the 28 QP ticks meet V̇ ≤ bound
    u_raw = np.r_[np.full(39, 10.0), 150.0]
    u = np.clip(u_raw, -120.0, 120.0)
    sensor_invalid = np.zeros(n)
    sensor_invalid[5] = 1.0
    y_with_fault = y.copy()
    y_with_fault[5] = np.nan
    diag = _diagnostics(n, domain=domain, y=y_with_fault, qp_solved=solved, qp_failed=failed,
                        fallback=failed, V=V, Vdot=vdot, bound=-20.0 * V, u=u, u_raw=u_raw,
                        delta=np.r_[np.full(28, 0.5), np.zeros(12)], estimate_available=1.0,
                        sensor_invalid=sensor_invalid, qp_solve_us=100.0)
    true = rng.normal(size=(n, 4)) * 100
    err = rng.normal(size=(n, 4))
    logs = {"diagnostics": diag, "u_s": u[:, None], "t_ticks": np.arange(n) * T,
            "Jh_T_lambda": true + err - 1.0, "F_used": np.ones((n, 4)),
            "force_truth.joint_space_force": true,
            "human_y": np.full((n, 1), np.radians(1.0))}
    m = controller_metrics(logs, steps=2, u_max=np.array([120.0]), period_s=T,
                           human_outputs=["left_hip"])
    assert m["rms_stance_knee_deg"] == pytest.approx(2.0)
    assert m["rms_tracking_deg"]["prosthesis_knee_swing"] == pytest.approx(5.0)
    assert m["rms_tracking_deg"]["left_hip"] == pytest.approx(1.0)
    assert m["stance_ticks"] == 29                       # 30 less the NaN reading
    assert m["torque_effort"] == pytest.approx(np.sum(u**2) * T / 2)
    assert m["clf_condition_met_fraction"] == pytest.approx(20 / 27)  # tick 5 unmeasured
    assert (m["qp_solves"], m["qp_failures"], m["fallback_ticks"]) == (30, 2, 2)
    assert m["torque_limit_violations"] == 1 and m["torque_max_abs_nm"] == 120.0
    assert m["relaxation_max"] == 0.5 and m["qp_solve_us_median"] == 100.0
    assert m["sensor_invalid_ticks"] == 1
    assert [e["event"] for e in m["fault_events"]] == ["sensor_invalid", "qp_failed",
                                                       "qp_failed"]
    assert m["fault_events"][0]["t"] == pytest.approx(4 * T)  # a row shows the tick before
    used = (domain == PS) & (sensor_invalid == 0)
    nrmse = np.sqrt(np.mean(err[used] ** 2)) / np.sqrt(np.mean(true[used] ** 2))
    assert m["force_estimate_nrmse"] == pytest.approx(nrmse)


@pytest.mark.parametrize("n", [1, 3])
def test_tick_mean_nrmse_pairs_each_estimate_with_the_middles_of_the_ticks_it_averaged(n):
    """Row j of a tick log is what tick j − 1 computed; row j of ``mid`` the true force
    at the middle of tick j − 1. An estimate that is exactly the mean of the middles of
    its N ticks, plus a known error, has exactly that error; one row off does not."""
    rng = np.random.default_rng(5)
    rows = 60
    mid = rng.normal(size=(rows, 4)) * 50 + 200
    used = np.ones(rows, bool)
    used[:4] = used[30:33] = False           # the ticks after two impacts: no estimate
    exact = np.zeros_like(mid)
    for j in range(1, rows):
        exact[j] = mid[max(j - n, 0):j].mean(axis=0)
    err = rng.normal(size=mid.shape)
    kept = used.copy()
    for j in range(rows):
        kept[j] = j >= n and used[j - n + 1:j + 1].all()
    expected = np.sqrt(np.mean(err[kept] ** 2)) / np.sqrt(np.mean(exact[kept] ** 2))
    assert tick_mean_nrmse(exact + err, mid, used, n) == pytest.approx(expected, rel=1e-12)
    late = np.vstack([exact[1:], exact[-1:]])
    assert tick_mean_nrmse(late, mid, used, n) > 10 * expected


def test_force_truth_samples_the_middle_of_each_tick_and_holds_it(sub_sim):
    """``tick_mid_force`` read at t_k is J̄_fᵀ F_f(t_k − T/2) (swing: no ground term)."""
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from drake_prosthesis.plant.hybrid_plant import PNS
    from drake_prosthesis.plant.subsystem import ProsthesisSubsystem
    from drake_prosthesis.sim.force_truth import ForceTruth

    T = 0.005
    rng = np.random.default_rng(2)
    x = rng.normal(size=sub_sim.nq + sub_sim.nv) * 0.2
    slope, offset = rng.normal(size=3) * 40, rng.normal(size=3) * 10

    def F(t):
        return offset + slope * t
    builder = DiagramBuilder()
    truth = builder.AddSystem(ForceTruth(sub_sim, T))
    ramp = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(
        [0.0, 1.0], np.column_stack([F(0.0), F(1.0)]))))
    for port, value in (("x_bar", x), ("domain", [float(PNS)]), ("lambda_g", np.zeros(2))):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), truth.GetInputPort(port))
    builder.Connect(ramp.get_output_port(), truth.GetInputPort("F_f"))
    sim = Simulator(builder.Build())
    J = ProsthesisSubsystem(sub_sim).interaction_jacobian(x[:sub_sim.nq], x[sub_sim.nq:])
    for k in (1, 2, 7):
        sim.AdvanceTo(k * T)
        held = truth.GetOutputPort("tick_mid_force").Eval(
            truth.GetMyContextFromRoot(sim.get_context()))
        np.testing.assert_allclose(held, J.T @ F((k - 0.5) * T), rtol=1e-10, atol=1e-10)


# --- the ID-CLF-QP's rows of eq. 8-9, by hand -----------------------------------------
def _drake_terms(model, q, v):
    """D, H (= C q̇ − g), and the sole's J, J̇ q̇, from Drake in a context of our own."""
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    frame, world = plant.GetFrameByName("prosthesis_sole"), plant.world_frame()
    J = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame,
                                                np.zeros(3), world, world)[[0, 2]]
    Jdot_v = plant.CalcBiasTranslationalAcceleration(context, JacobianWrtVariable.kV, frame,
                                                     np.zeros(3), world, world)[[0, 2], 0]
    H = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    return plant.CalcMassMatrix(context), H, J, Jdot_v


@pytest.mark.parametrize("seed", range(3))
def test_qp_rows_are_eq8_term_by_term(sub_sim, seed):
    """For any Υ = (q̈̄, u, λ̄, δ): the dynamics row is D̄ q̈̄ + H̄ − B̄ u − J̄_hᵀ λ̄ − F, the
    CLF row is V̇(q̈̄) − δ + (γ/ε) V with V̇ from finite differences of y(q) and P_ε, γ
    by hand, and the cost is ‖J_y q̈̄ + J̇_y q̇ − ν_pd‖² + ‖J_h q̈̄ + J̇_h q̇‖² + σ‖Υ‖² + ρ δ
    up to a constant; the solution satisfies eq. 4 and pushes on the ground (λ_z > 0)."""
    rng = np.random.default_rng(seed)
    model = sub_sim
    q0, v0, _ = _motion(model, seed, interface_rigid=False)
    g = _gait_around(model, q0, "prosthesis_sole", ["prosthesis_knee"], seed)
    eps, sigma, rho = 0.1, 1e-3, 1e3
    clf = RESCLF(1, eps)
    qp = IDCLFQP(ProsthesisSubsystem(model), clf, np.array([1e4]), QPWeights(sigma, rho))
    F = rng.normal(scale=100.0, size=model.nv)
    mats = qp.assemble(q0, v0, g, F)
    D, H, J_h, Jh_dot_v = _drake_terms(model, q0, v0)
    P_eps = np.diag([1 / eps, 1.0]) @ care_by_hand(1.0, 1.0) @ np.diag([1 / eps, 1.0])
    gamma = 1.0 / np.linalg.eigvalsh(care_by_hand(1.0, 1.0)).max()
    y = _y_by_hand(model, q0, g)
    y_dot = _finite_differences(lambda q: _y_by_hand(model, q, g), q0, v0, 0 * v0)[0]
    xi = np.concatenate([y, y_dot])
    V = xi @ P_eps @ xi
    nu_pd = -y / eps**2 - math.sqrt(3.0) * y_dot / eps
    assert mats.V == pytest.approx(V, rel=1e-7)
    assert mats.bound == pytest.approx(-gamma / eps * V, rel=1e-7)
    nv, nu, nh = qp.sizes

    def cost(x):
        return 0.5 * x @ mats.Q @ x + mats.b @ x

    def cost_by_hand(x):
        qdd = x[:nv]
        ydd = _finite_differences(lambda q: _y_by_hand(model, q, g), q0, v0, qdd)[1]
        return (np.sum((ydd - nu_pd) ** 2) + np.sum((J_h @ qdd + Jh_dot_v) ** 2)
                + sigma * x @ x + rho * x[-1])

    xs = [rng.normal(size=nv + nu + nh + 1) for _ in range(4)]
    offset = cost_by_hand(xs[0]) - cost(xs[0])
    for x in xs:
        qdd, u, lam, delta = x[:nv], x[nv:nv + nu], x[nv + nu:-1], x[-1]
        assert mats.Aeq @ x - mats.beq == pytest.approx(
            D @ qdd + H - model.B @ u - J_h.T @ lam - F, rel=1e-7, abs=1e-7)
        ydd = _finite_differences(lambda q: _y_by_hand(model, q, g), q0, v0, qdd)[1]
        h = 1e-7  # V̇ = d/dt ξᵀ P_ε ξ along ξ̇ = (ẏ, ÿ)
        xi_dot = np.concatenate([y_dot, ydd])
        vdot = ((xi + h * xi_dot) @ P_eps @ (xi + h * xi_dot)
                - (xi - h * xi_dot) @ P_eps @ (xi - h * xi_dot)) / (2 * h)
        row = (mats.Aclf @ x)[0] - mats.clf_ub
        assert row == pytest.approx(vdot - delta + gamma / eps * V, rel=1e-5, abs=1e-4)
        assert cost(x) + offset == pytest.approx(cost_by_hand(x), rel=1e-6, abs=1e-6)
    r = qp.solve(q0, v0, g, F)
    assert r.success
    assert D @ r.qdd + H == pytest.approx(model.B @ r.u + J_h.T @ r.lam + F, rel=1e-5, abs=1e-3)
    assert r.Vdot <= r.bound + r.delta + 1e-6
    assert 0.0 < r.solve_time_s < 1.0


def test_qp_contact_multiplier_is_the_grounds_push_at_rest(sub_sim):
    """Upright and still on the sole with the knee at its desired angle and no other
    force: λ̄_h carries about the prosthesis's weight, upward (λ_z ≈ m g > 0; the
    leg, its CoM not quite over the sole, starts to tip, so λ_x is small, not 0)."""
    model = sub_sim
    q, v = np.zeros(model.nq), np.zeros(model.nv)
    q[model.q_index("base_z")] = -model.point_position(q, "prosthesis_sole")[1]
    g = DomainGait(name="ps", stance_foot="prosthesis_sole", theta_plus=-0.3,
                   theta_minus=0.3, outputs=["prosthesis_knee"], bezier=[[0.0] * 6])
    qp = IDCLFQP(ProsthesisSubsystem(model), RESCLF(1, 0.1), np.array([1e4]),
                 QPWeights(1e-10, 1e4))
    r = qp.solve(q, v, g, np.zeros(model.nv))
    weight = model.plant.CalcTotalMass(model.context_at(q)) * 9.81
    assert r.success
    assert r.lam[1] == pytest.approx(weight, rel=0.05) and abs(r.lam[0]) < 0.05 * weight


# --- eq. 1-3 with Baumgarte terms and an external force, by hand ----------------------
@pytest.mark.parametrize("alpha", [0.5, 7.0])
def test_constrained_dynamics_with_baumgarte_and_external_force(full_sim, alpha):
    """D q̈ + H = B u + τ_ext + J_hᵀ λ_h (Drake's D, H) and, with Baumgarte rate α,
    J_h q̈ + J̇_h q̇ = −2α J_h q̇ − α² h: the interface and the stance foot both off
    their constraint (h ≠ 0, J_h q̇ ≠ 0)."""
    model = full_sim
    q, v = np.random.default_rng(5).normal(scale=0.3, size=(2, model.nq))
    anchor = (0.05, -0.02)
    constraints = [InterfaceConstraint(), PointContact("left_sole", anchor)]
    u = np.random.default_rng(6).normal(scale=20.0, size=model.B.shape[1])
    tau_ext = np.random.default_rng(7).normal(scale=30.0, size=model.nv)
    sol = solve_constrained(model, constraints, q, v, u, baumgarte_rate=alpha, external=tau_ext)
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    D = plant.CalcMassMatrix(context)
    H = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    frame, world = plant.GetFrameByName("left_sole"), plant.world_frame()
    p = plant.CalcPointsPositions(context, frame, np.zeros(3), world)[[0, 2], 0]
    Jp = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame,
                                                 np.zeros(3), world, world)[[0, 2]]
    bp = plant.CalcBiasTranslationalAcceleration(context, JacobianWrtVariable.kV, frame,
                                                 np.zeros(3), world, world)[[0, 2], 0]
    rows = [model.v_index(j) for j in ("socket_x", "socket_z", "socket_pitch")]
    Jf = np.eye(model.nv)[rows]
    J = np.vstack([Jf, Jp])
    h = np.concatenate([q[[model.q_index(j) for j in ("socket_x", "socket_z",
                                                       "socket_pitch")]], p - anchor])
    bias = np.concatenate([np.zeros(3), bp])
    assert D @ sol.vdot + H == pytest.approx(model.B @ u + tau_ext + J.T @ sol.lam, abs=1e-8)
    assert J @ sol.vdot + bias == pytest.approx(-2 * alpha * J @ v - alpha**2 * h, abs=1e-8)
    assert np.abs(h).max() > 1e-2 and np.abs(J @ v).max() > 1e-2
    assert sol.multiplier("F_f") == pytest.approx(sol.lam[:3])
    assert sol.multiplier("lambda_g") == pytest.approx(sol.lam[3:])
    assert sol.multiplier("no such constraint").shape == (0,)
    r = affine_in_torque(model, constraints, q, v)
    assert not r.A.flags.writeable and not r.L.flags.writeable


@pytest.mark.parametrize("seed", range(3))
def test_qp_torque_is_the_feedback_linearizing_torque(sub_sim, seed):
    """With the CLF row inactive and no torque limit, the QP's torque makes ÿ = ν_pd
    through eq. 4-5 with the contact hard: Drake's D, H, J_h and ÿ from finite
    differences of y(q), solved here."""
    model = sub_sim
    q0, v0, _ = _motion(model, seed, interface_rigid=False)
    g = _gait_around(model, q0, "prosthesis_sole", ["prosthesis_knee"], seed)
    F = np.random.default_rng(seed).normal(scale=100.0, size=model.nv)
    clf = RESCLF(1, 0.1)
    r = IDCLFQP(ProsthesisSubsystem(model), clf, np.array([1e6]),
                QPWeights(sigma=1e-12, rho=1e4)).solve(q0, v0, g, F)
    D, H, J, Jdot_v = _drake_terms(model, q0, v0)
    n, k = model.nv, 2
    kkt = np.block([[D, -J.T], [J, np.zeros((k, k))]])

    def response(u):                       # q̈ under u, contact held
        return np.linalg.solve(kkt, np.concatenate([model.B @ u + F - H, -Jdot_v]))[:n]

    def ydd(u):
        return _finite_differences(lambda q: _y_by_hand(model, q, g), q0, v0, response(u))[1]

    y = _y_by_hand(model, q0, g)
    y_dot = _finite_differences(lambda q: _y_by_hand(model, q, g), q0, v0, 0 * v0)[0]
    nu = clf.nu_pd(y, y_dot)
    a0, a1 = ydd(np.zeros(1)), ydd(np.ones(1))  # ÿ is affine in u
    u_fl = (nu - a0) / (a1 - a0)
    assert r.success and r.delta < 1e-6
    # The QP's contact is soft (a cost term, eq. 8), the hand solution's hard: 5e-5 apart.
    assert r.u == pytest.approx(u_fl, rel=1e-4, abs=1e-4)


def test_qp_solution_is_the_optimum_of_its_matrices_to_solver_precision(sub_sim):
    """Where the inequalities are inactive, the QP's optimum is the equality-constrained
    least-squares solution of its own cost and eq. 4 row (a KKT solve here): OSQP at
    its tolerances (1e-7) agrees to 1e-6 in u (a loose solver setting does not)."""
    model, g = sub_sim, None
    rng = np.random.default_rng(11)
    compared = 0
    for seed in range(30):
        q0, v0, _ = _motion(model, seed, interface_rigid=False)
        g = _gait_around(model, q0, "prosthesis_sole", ["prosthesis_knee"], seed)
        F = rng.normal(scale=200.0, size=model.nv)
        qp = IDCLFQP(ProsthesisSubsystem(model), RESCLF(1, 0.05), np.array([1e4]))
        mats = qp.assemble(q0, v0, g, F)
        n, m = mats.Q.shape[0] - 1, mats.Aeq.shape[0]         # without δ (= 0 here)
        kkt = np.block([[mats.Q[:n, :n], mats.Aeq[:, :n].T], [mats.Aeq[:, :n], np.zeros((m, m))]])
        x = np.linalg.solve(kkt, np.concatenate([-mats.b[:n], mats.beq]))[:n]
        nv, nu, _ = qp.sizes
        u = x[nv:nv + nu]
        if mats.Aclf[0, :n] @ x > mats.clf_ub or np.abs(u).max() > 1e4:
            continue                                           # an inequality binds
        r = qp.solve(q0, v0, g, F)
        assert r.success and r.u == pytest.approx(u, rel=1e-6, abs=1e-6), seed
        compared += 1
    assert compared >= 4


# --- explicit model state: a second query at the same q with another v ---------------
def test_queries_at_the_same_q_follow_a_new_velocity(full_sim, sub_sim):
    """Every v-dependent term (τ̇, ẏ, J̇ q̇, H, the affine response, eq. 1-3, the QP's
    rows, the human's and the oracle's torques, eq. 11's residual) asked at (q, v₁) and
    then at (q, v₂) — or at (q₁, v) and then (q₂, v) — equals the same term from a
    fresh model asked at the second state only: nothing is memoized on half a state."""
    gait = load_gait()

    def full_terms(model):
        plant = HumanProsthesisPlant(model)
        cons = plant.constraints_per_domain()
        human = HumanController(model, cons, gait, HumanControlConfig())
        oracle = InteractionForceOracle(model, cons, gait, human, RESCLF(1, 0.05))
        g = gait.domain("ps")

        def terms(q, v):
            out = output_terms(model, q, v, g)
            r = affine_in_torque(model, cons[PS], q, v)
            sol = solve_constrained(model, cons[PNS], q, v, np.ones(model.B.shape[1]))
            return [out.y_dot, out.Jdot_v, [out.tau_dot], r.a, r.l, sol.vdot, sol.lam,
                    human.torque(q, v, np.array([3.0]), PS)[0],
                    oracle.feedback_linearizing_torque(q, v, PS)[0]]
        return terms

    def sub_terms(model):
        g = gait.domain("ps").prosthesis_part()
        qp = IDCLFQP(ProsthesisSubsystem(model), RESCLF(1, 0.05), np.array([120.0]))

        def terms(q, v):
            ph = phase(model, q, v, g.stance_foot, g.theta_plus, g.theta_minus)
            mats = qp.assemble(q, v, g, np.zeros(model.nv))
            return [[ph.tau_dot, ph.Jdot_v], model.bias(q, v), mats.beq.copy(), mats.b.copy(),
                    [mats.clf_ub], residual_dynamics(model, q, v, v + 0.1, 1e-3, np.ones(1),
                                                     np.zeros(model.nv))]
        return terms

    for fixture, terms, name in ((full_sim, full_terms, "human_prosthesis"),
                                 (sub_sim, sub_terms, "prosthesis")):
        q1, v1 = _motion(fixture, 3, interface_rigid=True)[:2]
        rng = np.random.default_rng(4)
        q2, v2 = q1 + rng.normal(scale=0.1, size=fixture.nq), v1 + rng.normal(size=fixture.nv)
        if name == "human_prosthesis":
            for j in ("socket_x", "socket_z", "socket_pitch"):
                q2[fixture.q_index(j)] = v2[fixture.v_index(j)] = 0.0
        on_fixture = terms(fixture)             # the systems built before the queries
        for first, second in (((q1, v1), (q1, v2)), ((q1, v2), (q2, v2))):
            on_fixture(*first)                  # then the same q, or the same v
            again = on_fixture(*second)
            fresh = terms(load(name, "sim"))(*second)
            for a, b in zip(again, fresh, strict=True):
                assert np.asarray(a) == pytest.approx(np.asarray(b), rel=1e-12, abs=1e-12)
