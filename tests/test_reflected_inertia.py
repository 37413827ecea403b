"""The reflected-inertia model of id-clf-qp-fest-ri against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from test_control import _feedback_linearizing_torque

from conftest import load, mid_stance_walk
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.human_controller import HumanControlConfig, HumanController
from drake_prosthesis.control.id_clf_qp import IDCLFQP, QPWeights
from drake_prosthesis.control.prosthesis_controller import REFLECTED_QP, ProsthesisControlConfig
from drake_prosthesis.control.reflected_inertia import (
    ReflectedHumanModel,
    ReflectedInertiaConfig,
)
from drake_prosthesis.control.res_clf import RESCLF
from drake_prosthesis.experiments import rate_analysis as ra
from drake_prosthesis.gait.phase_variable import phase
from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.names import BASE_JOINTS, INTERFACE_JOINTS, PS
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.constraints import stack
from drake_prosthesis.plant.dynamics import solve_constrained, solve_kkt
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import (
    SOCKET_FRAME,
    ProsthesisSubsystem,
    subsystem_state_from_full,
)

#: Drake's spatial-vector rows (ω_x, ω_y, ω_z, v_x, v_y, v_z) of the planar (v_x, v_z, ω_y).
PLANAR = [3, 5, 1]


@pytest.fixture(scope="module")
def setup():
    """The gait, a plant and a mid-stance state (τ ≈ 0.4) of an id-clf-qp-ff walk."""
    return mid_stance_walk()


def reflected(gait, form: str, scale: float = 1.0) -> ReflectedHumanModel:
    urdf = model_path(ModelParams(), "prosthesis", "sim")
    return ReflectedHumanModel(urdf, load("human_prosthesis", "sim"), gait.domain("ps"),
                               ReflectedInertiaConfig(form=form, scale=scale))


def subsystem_state(plant, q, v):
    sub = load("prosthesis", "sim")
    return subsystem_state_from_full(plant.model, sub, q, v)


def test_the_map_puts_the_socket_where_the_subsystem_state_says(setup):
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    for form in ("lumped", "slaved", "tracking"):
        m = reflected(gait, form)
        h = m.human_map(s.q, s.v)
        pose = [*m.full.point_position(h.q, SOCKET_FRAME), m.full.frame_pitch(h.q, SOCKET_FRAME)]
        assert pose == pytest.approx(s.q[:3], abs=1e-12)
        assert m.full.frame_twist_jacobian(h.q, SOCKET_FRAME) @ h.v == pytest.approx(
            s.v[:3], abs=1e-12)


def test_lumped_inertia_is_drakes_composite_inertia_of_the_human_about_the_socket(setup):
    """D̄_aug − D̄ = the human bodies' spatial inertia about the socket origin (Drake's
    CalcSpatialInertia, in world axes), and nothing on the knee."""
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    m = reflected(gait, "lumped")
    added = m.mass_matrix(s.q) - m.subsystem_mass_matrix(s.q)
    full = m.full
    context = full.context_at(m.human_map(s.q, s.v).q)
    from pydrake.multibody.tree import BodyIndex
    sub_bodies = {m.plant.get_body(BodyIndex(i)).name() for i in range(m.plant.num_bodies())}
    human = [BodyIndex(i) for i in range(1, full.plant.num_bodies())
             if full.plant.get_body(BodyIndex(i)).name() not in sub_bodies]
    socket = full.plant.GetFrameByName(SOCKET_FRAME)
    M_S = full.plant.CalcSpatialInertia(context, socket, human)
    R_WS = full.plant.CalcRelativeRotationMatrix(context, full.world, socket)
    M_W = M_S.ReExpress(R_WS).CopyToFullMatrix6()
    mass = sum(full.plant.get_body(b).default_mass() for b in human)
    assert mass == pytest.approx(75.0, rel=0.01)
    assert isinstance(R_WS, RotationMatrix)
    assert added[:3, :3] == pytest.approx(M_W[np.ix_(PLANAR, PLANAR)], abs=1e-9)
    assert added[3] == pytest.approx(0.0, abs=1e-12)
    assert added[:, 3] == pytest.approx(0.0, abs=1e-12)


def test_tracking_model_is_the_closed_loop_with_the_feedback_linearizing_human(setup):
    """On the gait (y_h = ẏ_h = 0: ν = 0) the tracking model's q̈̄ under any u_s is the
    full model's with the paper's human controller reacting (eq. 1-3)."""
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    m = reflected(gait, "tracking")
    h = m.human_map(s.q, s.v)
    human = HumanController(load("human_prosthesis", "sim"), plant.constraints_per_domain(),
                            gait, HumanControlConfig(rate_hz=0.0))
    sub = ProsthesisSubsystem(m)
    for u in (0.0, 40.0):
        true = _closed_loop_subsystem_accel(plant, human, h.q, h.v, u)
        predicted = _model_accel(sub, s.q, s.v, u)
        assert predicted == pytest.approx(true, rel=1e-6, abs=1e-6)
    g = gait.domain("ps").prosthesis_part()
    react, _ = ra.closed_loop_authority(plant, human, load("prosthesis", "sim"), g, h.q, h.v)
    assert ra.model_authority(sub, g, s.q, s.v) == pytest.approx(react, rel=1e-6)


def _closed_loop_subsystem_accel(plant, human, q, v, u):
    u_s = np.array([u])
    u_r = human.torque(q, v, u_s, PS)[0]
    anchor = plant.model.point_position(q, plant.feet[PS])
    sol = solve_constrained(plant.model, plant.constraints(PS, anchor), q, v,
                            plant.torque_vector(u_r, u_s))
    return subsystem_state_from_full(plant.model, load("prosthesis", "sim"), q, v,
                                     sol.vdot).vdot


def _model_accel(sub: ProsthesisSubsystem, q, v, u):
    m = sub.model
    c = stack(m, sub.stance_constraints(), q, v)
    return solve_kkt(m.mass_matrix(q), c.J, m.B[:, 0] * u - m.bias(q, v), -c.Jdot_v)[0]


@pytest.mark.parametrize("form", ["lumped", "tracking"])
@pytest.mark.parametrize("seed", range(3))
def test_fest_ri_qp_torque_is_the_feedback_linearizing_torque_of_the_augmented_model(
        setup, form, seed):
    """Eq. 7 on D̄_aug, H̄_aug (the QP's equality constraint is eq. 4 on that model)."""
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    sub = ProsthesisSubsystem(reflected(gait, form))
    g = gait.domain("ps").prosthesis_part()
    force = np.random.default_rng(seed).normal(scale=50, size=sub.model.nv)
    clf = RESCLF(1, 0.1)
    # The -fest-ri controller's OSQP settings (a fixed adaptive-ρ interval: OSQP's
    # default picks it from the setup time, and so the last digits from the load).
    qp = IDCLFQP(sub, clf, np.array([1e6]), QPWeights(sigma=1e-10, rho=1e4, **REFLECTED_QP))
    r = qp.solve(s.q, s.v, g, force)
    assert r.success and r.delta < 1e-6
    u_fl = _feedback_linearizing_torque(sub, s.q, s.v, g, force, clf)
    assert r.u == pytest.approx(u_fl, rel=1e-4, abs=1e-3)
    # The reflected model is not the prosthesis alone: eq. 7 on eq. 4 differs.
    plain = _feedback_linearizing_torque(ProsthesisSubsystem(PlanarModel(sub.model.urdf)),
                                         s.q, s.v, g, force, clf)
    assert abs(plain[0] - u_fl[0]) > 1.0


def test_scale_zero_is_the_prosthesis_alone(setup):
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    m = reflected(gait, "tracking", scale=0.0)
    assert m.mass_matrix(s.q) == pytest.approx(m.subsystem_mass_matrix(s.q), abs=1e-12)
    assert m.bias(s.q, s.v) == pytest.approx(m.subsystem_bias(s.q, s.v), abs=1e-12)


# --- the config, the map φ(q̄) and the tracking rows, each against its definition --------

@pytest.mark.parametrize("field, value", [("form", "tracked"), ("scale", -0.1),
                                          ("scale", math.inf), ("scale", math.nan),
                                          ("lumped_phase", -0.01), ("lumped_phase", 1.01)])
def test_config_rejects_a_bad_value_naming_the_field(field, value):
    with pytest.raises(UserError) as err:
        ReflectedInertiaConfig(**{field: value}).validate("controller.reflected.")
    message = str(err.value)
    assert f"controller.reflected.{field}" in message and str(value) in message
    if field == "form":
        assert "(valid: lumped, rigid, slaved, tracking)" in message


@pytest.mark.parametrize("field, value", [("form", "lumped"), ("form", "rigid"),
                                          ("form", "slaved"), ("scale", 0.0), ("scale", 0.5),
                                          ("lumped_phase", 0.0), ("lumped_phase", 1.0)])
def test_config_accepts_the_ends_of_each_range(field, value):
    ReflectedInertiaConfig(**{field: value}).validate("controller.reflected.")


def _human_posture_phase(m: ReflectedHumanModel, q) -> float:
    g = m.human
    tau = phase(m, q, np.zeros(m.nv), g.stance_foot, g.theta_plus, g.theta_minus).tau
    return m.config.lumped_phase if m.config.form == "lumped" else tau


@pytest.mark.parametrize("form", ["lumped", "slaved", "tracking"])
def test_velocity_and_acceleration_maps_are_the_derivatives_of_phi(setup, form):
    """q̇ = Φ q̄̇ and q̈ = Φ q̈̄ + c: finite differences of q = φ(q̄) along
    q̄(t) = q̄ + t q̄̇ + ½ t² q̈̄ (a random q̈̄). The human's joints are y_d^h at the
    form's phase (``lumped``: fixed, so they do not move; the slaved forms: τ(q̄))."""
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    m = reflected(gait, form)
    a = np.random.default_rng(1).normal(scale=3.0, size=m.nv)

    def phi(t):
        return m.human_map(s.q + t * s.v + 0.5 * t * t * a, s.v).q.copy()

    h = m.human_map(s.q, s.v)
    assert np.array_equal(phi(0.0), h.q)
    hq, _ = m.full.coordinate_indices(tuple(m.human.outputs))
    yd = m.human.curves.evaluate_bernstein(_human_posture_phase(m, s.q))[0]
    assert h.q[hq] == pytest.approx(yd, abs=1e-12)
    e = 1e-5
    assert h.v == pytest.approx((phi(e) - phi(-e)) / (2 * e), rel=1e-6, abs=1e-7)
    e = 1e-3
    accel = (phi(e) - 2 * phi(0.0) + phi(-e)) / e**2
    assert h.Phi @ a + h.c == pytest.approx(accel, rel=1e-4, abs=1e-4)
    if form != "lumped":
        assert np.abs(h.v[hq]).max() > 0.1   # the human joints move with τ


def _state_at_phase(m: ReflectedHumanModel, q, tau: float):
    """q̄ with the socket (and the leg with it) pitched until τ(q̄) = tau (secant steps)."""
    pitch = np.eye(m.nv)[m.q_index(BASE_JOINTS[2])]

    def tau_at(dx):
        return _human_posture_phase(m, q + dx * pitch)
    x0, x1 = 0.0, 0.01
    for _ in range(20):
        f0, f1 = tau_at(x0) - tau, tau_at(x1) - tau
        if abs(f1) < 1e-12:
            break
        x0, x1 = x1, x1 - f1 * (x1 - x0) / (f1 - f0)
    out = q + x1 * pitch
    assert _human_posture_phase(m, out) == pytest.approx(tau, abs=1e-9)
    return out


@pytest.mark.parametrize("end, tau", [(1.0, 1.2), (0.0, -0.2)])
def test_slaved_map_past_an_end_of_the_phase_holds_that_ends_curvature(setup, end, tau):
    """τ outside [0, 1]: q_h continues along the end's tangent, q̇_h = y_d'(end) τ̇, and
    the map's q̈_h bias keeps y_d''(end) τ̇² + y_d'(end) J̇_τ q̄̇ (the module's model,
    continuous in τ), not the polynomial's value at τ."""
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    m = reflected(gait, "slaved")
    qs = _state_at_phase(m, s.q, tau)
    g = m.human
    ph = phase(m, qs, s.v, g.stance_foot, g.theta_plus, g.theta_minus)
    y, dy, ddy = g.curves.evaluate_bernstein(end)
    h = m.human_map(qs, s.v)
    hq, hv = m.full.coordinate_indices(tuple(g.outputs))
    assert h.q[hq] == pytest.approx(y + dy * (tau - end), abs=1e-9)
    assert h.v[hv] == pytest.approx(dy * ph.tau_dot, abs=1e-9)
    assert h.c[hv] == pytest.approx(ddy * ph.tau_dot**2 + dy * ph.Jdot_v, rel=1e-9, abs=1e-9)
    inside = g.curves.evaluate_bernstein(tau)[2]
    assert np.abs(inside - ddy).max() * ph.tau_dot**2 > 1.0   # the polynomial's differs


def _null_space(A: np.ndarray) -> np.ndarray:
    """An orthonormal basis of {x: Aᵀ x = 0} (columns)."""
    U, sv, _ = np.linalg.svd(A)
    return U[:, int(np.sum(sv > 1e-9 * sv[0])):]


def test_tracking_rows_are_fixed_by_their_action_on_a_basis(setup):
    """Pᵀ (module docstring) on the basis [Ψ S w] of the full model's generalized
    forces: Pᵀ Ψ = 0 (the human's torques and the interface wrench drop out), Pᵀ S =
    Φᵀ S (eq. 4's own torque and contact columns), and Pᵀ w = Φᵀ w + z̄ / (wᵀ Φ z̄)
    (Qᵀ w = 0, so the projection leaves w to Φᵀ; the last term adds z̄ ⟂ B̄, J̄_hᵀ, so
    that z̄ᵀ Pᵀ Φ z̄ gains 1). Built here by one linear solve on that basis."""
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    m = reflected(gait, "tracking")
    h = m.human_map(s.q, s.v)
    full = m.full
    human, prosthesis = full.actuator_split()
    interface = np.eye(full.nv)[:, [full.v_index(j) for j in INTERFACE_JOINTS]]
    Psi = np.hstack([full.B[:, human], interface])
    S = np.hstack([full.B[:, prosthesis], full.point_jacobian(h.q, m.human.stance_foot).T])
    (w,) = _null_space(np.hstack([Psi, S])).T
    (z,) = _null_space(h.Phi.T @ S).T
    basis = np.column_stack([Psi, S, w])
    image = np.column_stack([np.zeros((m.nv, Psi.shape[1])), h.Phi.T @ S,
                             h.Phi.T @ w + z / (w @ h.Phi @ z)])
    expected = np.linalg.solve(basis.T, image.T).T
    rows = m._tracking_rows(h)
    assert rows == pytest.approx(expected, abs=1e-9 * np.abs(expected).max())
    # and D̄_aug is those rows on D Φ (scale 1)
    assert m.mass_matrix(s.q) == pytest.approx(expected @ full.mass_matrix(h.q) @ h.Phi,
                                               rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("form", ["lumped", "rigid", "slaved", "tracking"])
def test_reflected_terms_follow_a_new_state(setup, form):
    """D̄_aug at q̄₁ then q̄₂, H̄_aug at (q̄, q̄̇₁) then (q̄, q̄̇₂): each equal to a fresh
    model's at that state (the memo is keyed by the whole state)."""
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    m = reflected(gait, form)
    q2, v2 = s.q + 0.02, s.v * np.array([1.0, -2.0, 0.5, 3.0])
    for qq, vv in ((s.q, s.v), (s.q, v2), (q2, v2), (q2, s.v)):
        D, H = m.mass_matrix(qq), m.bias(qq, vv)
        fresh = reflected(gait, form)
        assert np.array_equal(D, fresh.mass_matrix(qq))
        assert np.array_equal(H, fresh.bias(qq, vv))
    assert np.abs(m.bias(s.q, s.v) - m.bias(s.q, v2)).max() > 1.0


@pytest.mark.parametrize("form", ["lumped", "tracking"])
@pytest.mark.parametrize("seed", range(3))
def test_fest_ri_qp_with_the_controllers_settings_reaches_eq7_to_its_regularization(
        setup, form, seed):
    """With the controller's own σ and REFLECTED_QP (its dynamics rows scaled to 1:
    OSQP's tolerances are relative to the row scale), u is eq. 7's torque on the
    augmented model to σ's bias (< 0.1 %; unscaled, lumped seed 2 stops 0.95 % short)."""
    gait, plant, q, v = setup
    s = subsystem_state(plant, q, v)
    sub = ProsthesisSubsystem(reflected(gait, form))
    g = gait.domain("ps").prosthesis_part()
    force = np.random.default_rng(seed).normal(scale=50, size=sub.model.nv)
    clf = RESCLF(1, 0.1)
    weights = QPWeights(sigma=ProsthesisControlConfig().qp_sigma, **REFLECTED_QP)
    r = IDCLFQP(sub, clf, np.array([1e6]), weights).solve(s.q, s.v, g, force)
    u_fl = _feedback_linearizing_torque(sub, s.q, s.v, g, force, clf)
    assert r.success and r.u == pytest.approx(u_fl, rel=1.5e-3)
