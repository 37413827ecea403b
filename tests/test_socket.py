"""The compliant socket of the true plant (issue 18): static deflection under body weight,
energy with the damping off, the impact map, the rigid default, bad input."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.linalg import null_space
from scipy.optimize import fsolve

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.human_controller import HumanControlConfig
from drake_prosthesis.models.names import INTERFACE_JOINTS
from drake_prosthesis.plant.constraints import InterfaceConstraint, PointContact, stack
from drake_prosthesis.plant.dynamics import solve_constrained
from drake_prosthesis.plant.hybrid_plant import PS, HumanProsthesisPlant, PlantConfig
from drake_prosthesis.plant.impact_map import impact_map
from drake_prosthesis.plant.socket import SocketConfig, SocketSpring
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import load_scenario

G = 9.81


def _compliant(**kw) -> PlantConfig:
    return PlantConfig(socket=SocketConfig(kind="compliant", **kw))


def _pinned_context(plant: HumanProsthesisPlant, q: np.ndarray, v: np.ndarray,
                    u: np.ndarray, tau: np.ndarray):
    """A context of the plant alone in ps, the prosthesis sole pinned where it is."""
    ctx = plant.CreateDefaultContext()
    plant.set_initial_state(ctx, q, v, PS)
    n_r = len(plant.human_actuators)
    plant.GetInputPort("u_r").FixValue(ctx, u[:n_r])
    plant.GetInputPort("u_s").FixValue(ctx, u[n_r:])
    plant.GetInputPort("external_force").FixValue(ctx, tau)
    return ctx


def test_static_deflection_under_body_weight_is_load_over_stiffness(full_sim):
    """Standing straight on the prosthesis (ps), the human's joints and the torso's pitch
    held static (joint torques and a pure moment on the torso, both solved for), the plant
    at rest: the piston's deflection is the weight above the socket over K_z, and no shear.
    The load comes from the URDF's masses, the deflection from the plant's dynamics."""
    K = [1.0e5, 1.0e5, 1750.0]   # stiff enough that the end stops stay out of it
    plant = HumanProsthesisPlant(full_sim, _compliant(stiffness=K))
    m = full_sim
    i_f = [m.q_index(j) for j in INTERFACE_JOINTS]
    held = [m.v_index(j) for j in m.joint_names() if j not in ("base_x", "base_z")]
    pitch = m.v_index("base_pitch")

    def state(q_f):
        q = np.zeros(m.nq)
        q[i_f] = q_f
        foot = m.point_position(q, plant.feet[PS])
        q[m.q_index("base_x")] -= foot[0]
        q[m.q_index("base_z")] -= foot[1]
        return q

    def residual(x):
        q_f, u, moment = x[:3], x[3:7], x[7]
        tau = np.zeros(m.nv)
        tau[pitch] = moment
        ctx = _pinned_context(plant, state(q_f), np.zeros(m.nv), u, tau)
        return plant.solution(ctx).vdot[held]

    x, info, ok, msg = fsolve(residual, np.zeros(8), full_output=True, xtol=1e-13)
    assert ok == 1, msg
    assert np.abs(residual(x)).max() < 1e-8
    body = m.plant.GetBodyByName
    m_prosthesis = sum(body(n).default_mass() for n in
                       ("prosthesis_thigh", "prosthesis_shank", "prosthesis_foot"))
    m_total = m.plant.CalcTotalMass(m.plant.CreateDefaultContext())
    load = (m_total - m_prosthesis) * G
    q_f = x[:3]
    # ~ 7 mm: the prosthesis pushed up into the socket (q_f is it relative to the thigh)
    assert q_f[1] == pytest.approx(load / K[1], rel=1e-6)
    assert abs(q_f[0]) < 1e-9
    # The plant's F_f at that state: the body weight on the prosthesis, pushing it down.
    ctx = _pinned_context(plant, state(q_f), np.zeros(m.nv), x[3:7], np.zeros(m.nv))
    F_f = plant.GetOutputPort("F_f").Eval(ctx)
    assert F_f[1] == pytest.approx(-load, rel=1e-6)


def _free_sim(model, config: PlantConfig, q: np.ndarray, accuracy: float = 1e-8):
    builder = DiagramBuilder()
    plant = builder.AddSystem(HumanProsthesisPlant(model, config))
    for port in ("u_r", "u_s"):
        src = builder.AddSystem(ConstantVectorSource(np.zeros(plant.GetInputPort(port).size())))
        builder.Connect(src.get_output_port(), plant.GetInputPort(port))
    sim = Simulator(builder.Build())
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.set_initial_state(ctx, q, np.zeros(model.nv), PS)
    ResetIntegratorFromFlags(sim, "runge_kutta3", 1e-3)
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    sim.get_mutable_context().SetAccuracy(accuracy)
    return sim, plant, ctx


def test_undamped_socket_conserves_energy_with_no_actuation(full_sim):
    """Damping off, zero torque, the socket released deflected past its z and pitch end
    stops: kinetic + gravity + spring (and end-stop) energy stays constant over 0.05 s
    while the spring exchanges joules with the bodies."""
    m = full_sim
    config = dc.replace(_compliant(damping=[0.0, 0.0, 0.0]), min_step_length_m=1e3)
    q = np.zeros(m.nq)
    for joint, value in zip(INTERFACE_JOINTS, (0.01, -0.04, 0.13), strict=True):  # past 35 mm, 7°
        q[m.q_index(joint)] = value
    foot = m.point_position(q, f"prosthesis_{config.contact_point}")
    q[m.q_index("base_x")] -= foot[0]
    q[m.q_index("base_z")] -= foot[1]
    sim, plant, ctx = _free_sim(m, config, q)
    spring = SocketSpring(config.socket)
    i_f = [m.q_index(j) for j in INTERFACE_JOINTS]

    def energy():
        q, v = plant.qv(ctx)
        return m.energy(q, v) + spring.potential(q[i_f]), spring.potential(q[i_f])

    e0, s0 = energy()
    worst, spring_range = 0.0, 0.0
    for t in np.linspace(0.002, 0.05, 25):
        sim.AdvanceTo(t)
        e, s = energy()
        worst, spring_range = max(worst, abs(e - e0)), max(spring_range, abs(s - s0))
    assert spring_range > 1.0, "the spring should exchange energy with the bodies"
    assert worst < 1e-6 * max(abs(e0), 1.0) + 1e-5 * spring_range


def test_compliant_impact_has_no_impulse_through_the_socket(full_sim):
    """The compliant plant's impact map holds only the new stance foot: the generalized
    impulse D (q̇⁺ − q̇⁻) is J_footᵀ Λ (no interface rows), and the foot stops."""
    plant = HumanProsthesisPlant(full_sim, _compliant())
    rng = np.random.default_rng(3)
    q = rng.normal(scale=0.2, size=full_sim.nq)
    v = rng.normal(scale=0.5, size=full_sim.nv)
    anchor = full_sim.point_position(q, plant.feet[PS])
    cons = plant.constraints(PS, anchor)
    assert [c.name for c in cons] == ["lambda_g"]
    r = impact_map(full_sim, cons, q, v)
    J = full_sim.point_kinematics(q, v, plant.feet[PS])[1]
    D = full_sim.mass_matrix(q)
    np.testing.assert_allclose(D @ (r.v_plus - v), J.T @ r.impulse, atol=1e-9)
    np.testing.assert_allclose(J @ r.v_plus, 0.0, atol=1e-9)
    rigid = impact_map(full_sim, [InterfaceConstraint(), PointContact(plant.feet[PS],
                                                                      tuple(anchor))], q, v)
    assert np.abs(rigid.v_plus - r.v_plus).max() > 1e-3   # a different map


def test_rigid_default_is_the_papers_constrained_plant(full_sim):
    """``plant.socket`` defaults to rigid: the interface is a constraint, the Drake path
    runs, F_f is eq. 3's multiplier; a compliant socket with q_f = q̇_f = 0 carries no
    force and its q̈ is eq. 1-2 with the stance foot alone."""
    assert PlantConfig().socket.kind == "rigid"
    rigid = HumanProsthesisPlant(full_sim, PlantConfig())
    assert rigid.dynamics_path == "drake"
    assert [c.name for c in rigid.constraints(PS, (0.0, 0.0))] == ["F_f", "lambda_g"]
    rng = np.random.default_rng(5)
    q = rng.normal(scale=0.3, size=full_sim.nq)
    v = rng.normal(scale=0.5, size=full_sim.nv)
    for j in INTERFACE_JOINTS:
        q[full_sim.q_index(j)] = v[full_sim.v_index(j)] = 0.0
    u = rng.normal(scale=20.0, size=4)
    anchor = full_sim.point_position(q, rigid.feet[PS])
    J = stack(full_sim, rigid.constraints(PS, anchor), q, v).J
    v = null_space(J) @ (null_space(J).T @ v)       # on the constraint manifold
    ref = solve_constrained(full_sim, [InterfaceConstraint(), PointContact(rigid.feet[PS],
                                                                           tuple(anchor))],
                            q, v, u, rigid.config.baumgarte_rate)
    ctx = _pinned_context(rigid, q, v, u, np.zeros(full_sim.nv))
    np.testing.assert_allclose(rigid.GetOutputPort("F_f").Eval(ctx), ref.multiplier("F_f"),
                               atol=1e-7)
    compliant = HumanProsthesisPlant(full_sim, _compliant())
    assert compliant.dynamics_path == "reference"
    ctx = _pinned_context(compliant, q, v, u, np.zeros(full_sim.nv))
    np.testing.assert_allclose(compliant.GetOutputPort("F_f").Eval(ctx), 0.0, atol=1e-12)
    free = solve_constrained(full_sim, [PointContact(rigid.feet[PS], tuple(anchor))], q, v, u,
                             rigid.config.baumgarte_rate)
    np.testing.assert_allclose(compliant.solution(ctx).vdot, free.vdot, atol=1e-9)


@pytest.mark.parametrize("socket, message", [
    ({"kind": "soft"}, "kind must be one of rigid, compliant"),
    ({"kind": "compliant", "stiffness": [1.0, 2.0]}, "stiffness must have 3 values"),
    ({"kind": "compliant", "travel": [0.0, 0.03, 0.1]}, "stiffness and travel must be > 0"),
])
def test_bad_socket_config_is_a_one_line_user_error(socket, message):
    with pytest.raises(UserError, match=message):
        SocketConfig(**socket).validate("plant.socket.")


def test_felt_force_human_needs_a_compliant_socket():
    config = load_scenario("paper-sim")
    config.human = HumanControlConfig(rate_hz=0.0, socket="felt-force")
    with pytest.raises(UserError, match="felt-force needs a compliant plant socket"):
        build_diagram(config, detail="loop")
    config.plant.socket = SocketConfig(kind="compliant")
    built = build_diagram(config, detail="loop")    # the F_f it feels: no algebraic loop
    assert built.diagram.GetSubsystemByName("human_controller").HasInputPort("F_f")


def test_felt_force_human_linearizes_the_compliant_plant_and_rigid_model_does_not(full_sim):
    """On the compliant plant, the felt-force human's u_r gives ÿ_human = −K_p y − K_d ẏ
    exactly (its model is the plant's dynamics at the felt F_f); the rigid-socket model's
    u_r at the same deflected state does not."""
    from conftest import random_state
    from drake_prosthesis.control.human_controller import HumanController
    from drake_prosthesis.gait.gait_file import load_gait
    from drake_prosthesis.gait.outputs import output_terms
    from drake_prosthesis.plant.planar_model import PlanarModel

    plant = HumanProsthesisPlant(full_sim, _compliant())
    gait = load_gait()
    humans = {s: HumanController(PlanarModel(full_sim.urdf), plant.constraints_per_domain(),
                                 gait, HumanControlConfig(rate_hz=0.0, socket=s))
              for s in ("felt-force", "rigid")}
    g = gait.domain("ps").human_part()
    for seed in range(3):
        q, v = random_state(full_sim, seed)
        for j, dq, dv in zip(INTERFACE_JOINTS, (0.01, 0.02, 0.05), (0.1, -0.2, 0.5),
                             strict=True):
            q[full_sim.q_index(j)], v[full_sim.v_index(j)] = dq, dv
        J = full_sim.point_kinematics(q, v, plant.feet[PS])[1]
        v = null_space(J) @ (null_space(J).T @ v)     # the stance foot at rest
        u_s = np.array([17.0])
        F_f = plant.socket_force(q, v)
        out = output_terms(full_sim, q, v, g)
        nu = -400.0 * out.y - 40.0 * out.y_dot
        miss = {}
        for s, human in humans.items():
            u_r = human.torque(q, v, u_s, PS, F_f)[0]
            ctx = _pinned_context(plant, q, v, plant.torque_vector(u_r, u_s),
                                  np.zeros(full_sim.nv))
            miss[s] = np.abs(out.J @ plant.solution(ctx).vdot + out.Jdot_v - nu).max()
        assert miss["felt-force"] < 1e-6
        assert miss["rigid"] > 1.0
