"""The reflected-inertia model of id-clf-qp-fest-ri against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import Simulator
from test_control import _feedback_linearizing_torque

from conftest import load
from drake_prosthesis.control.human_controller import HumanControlConfig, HumanController
from drake_prosthesis.control.id_clf_qp import IDCLFQP, QPWeights
from drake_prosthesis.control.prosthesis_controller import REFLECTED_QP
from drake_prosthesis.control.reflected_inertia import (
    ReflectedHumanModel,
    ReflectedInertiaConfig,
)
from drake_prosthesis.control.res_clf import RESCLF
from drake_prosthesis.experiments import rate_analysis as ra
from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.names import PS
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.constraints import stack
from drake_prosthesis.plant.dynamics import solve_constrained, solve_kkt
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import (
    SOCKET_FRAME,
    ProsthesisSubsystem,
    subsystem_state_from_full,
)
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import gait_initial_state

#: Drake's spatial-vector rows (ω_x, ω_y, ω_z, v_x, v_y, v_z) of the planar (v_x, v_z, ω_y).
PLANAR = [3, 5, 1]


@pytest.fixture(scope="module")
def setup():
    """The gait, a plant and a mid-stance state (τ ≈ 0.4) of an id-clf-qp-ff walk."""
    config = load_scenario("paper-sim", controller="id-clf-qp-ff")
    config.human.rate_hz = 0.0
    built = build_diagram(config)
    simulator = Simulator(built.diagram)
    root = simulator.get_mutable_context()
    context = built.plant.GetMyMutableContextFromRoot(root)
    built.plant.set_initial_state(context, *gait_initial_state(built.plant, built.gait))
    simulator.AdvanceTo(0.17)
    return built.gait, built.plant, *built.plant.qv(context)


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
