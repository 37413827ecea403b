"""Eq. 1-5 and the impact map, checked against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from conftest import random_state
from drake_prosthesis.models.generation import generate_urdf
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.constraints import InterfaceConstraint, JointLock, PointContact
from drake_prosthesis.plant.dynamics import (
    affine_in_torque,
    constraint_force_eq3,
    dynamics_terms,
    solve_constrained,
)
from drake_prosthesis.plant.impact_map import impact_map
from drake_prosthesis.plant.subsystem import (
    ProsthesisSubsystem,
    subsystem_state_from_full,
)

G = np.array([0.0, -9.81])


def _stance(model, q, v, foot="prosthesis_sole"):
    return [InterfaceConstraint(), PointContact(foot, tuple(model.point_position(q, foot)))]


@pytest.mark.parametrize("seed", range(5))
def test_kkt_solution_equals_eq3(full, seed):
    q, v = random_state(full, seed)
    u = np.random.default_rng(seed).normal(scale=20, size=full.B.shape[1])
    cons = _stance(full, q, v) + [JointLock("left_ankle", q[full.q_index("left_ankle")])]
    sol = solve_constrained(full, cons, q, v, u)
    lam3 = constraint_force_eq3(dynamics_terms(full, q, v), sol.constraints, u)
    assert np.allclose(sol.lam, lam3, rtol=1e-9, atol=1e-8)
    # eq. 2 holds: the constrained accelerations are consistent.
    c = sol.constraints
    assert np.abs(c.J @ sol.vdot + c.Jdot_v).max() < 1e-9


@pytest.mark.parametrize("config", ["sim", "full"])
@pytest.mark.parametrize("stance", [True, False])
def test_equivalent_subsystem_eq4_holds_with_full_model_F_f(request, config, stance):
    """T(x) maps a full-model motion onto eq. 4-5 with the full model's F_f."""
    full = request.getfixturevalue("full_sim" if config == "sim" else "full")
    sub = request.getfixturevalue("sub_sim" if config == "sim" else "sub_full")
    subsystem = ProsthesisSubsystem(sub)
    worst = 0.0
    for seed in range(8):
        q, v = random_state(full, seed)
        u = np.random.default_rng(100 + seed).normal(scale=30, size=full.B.shape[1])
        cons = _stance(full, q, v) if stance else [InterfaceConstraint()]
        sol = solve_constrained(full, cons, q, v, u)
        s = subsystem_state_from_full(full, sub, q, v, sol.vdot)
        u_s = u[[full.actuator_names().index(a) for a in sub.actuator_names()]]
        r = subsystem.dynamics_residual(s, u_s, sol.multiplier("lambda_g"),
                                        sol.multiplier("F_f"), stance)
        worst = max(worst, np.abs(r).max())
    assert worst < 1e-8


def _welded_plant(config: str) -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    urdf = generate_urdf(ModelParams(), "human_prosthesis", config, weld_interface=True)
    Parser(plant).AddModelsFromString(urdf, "urdf")
    plant.Finalize()
    return plant


@pytest.mark.parametrize("seed", range(4))
def test_F_f_matches_drake_joint_reaction_force_of_a_welded_copy(full_sim, seed):
    """In flight (interface only), F_f of eq. 3 equals Drake's weld reaction."""
    q, v = random_state(full_sim, seed)
    u = np.random.default_rng(seed).normal(scale=30, size=full_sim.B.shape[1])
    sol = solve_constrained(full_sim, [InterfaceConstraint()], q, v, u)

    welded = _welded_plant("sim")
    ctx = welded.CreateDefaultContext()
    for joint in full_sim.joint_names():
        if joint.startswith("socket_"):
            continue
        j = welded.GetJointByName(joint)
        j.set_angle(ctx, q[full_sim.q_index(joint)]) if joint not in ("base_x", "base_z") \
            else j.set_translation(ctx, q[full_sim.q_index(joint)])
        vj = v[full_sim.v_index(joint)]
        (j.set_angular_rate if joint not in ("base_x", "base_z") else j.set_translation_rate)(
            ctx, vj)
    welded.get_actuation_input_port().FixValue(ctx, u)
    reactions = welded.get_reaction_forces_output_port().Eval(ctx)
    weld = welded.GetJointByName("socket_weld")
    F = reactions[int(weld.index())]
    drake_F_f = np.array([F.translational()[0], F.translational()[2], F.rotational()[1]])
    assert np.allclose(sol.multiplier("F_f"), drake_F_f, rtol=1e-6, atol=1e-6)


PROSTHESIS_BODIES = ("prosthesis_thigh", "prosthesis_shank", "prosthesis_foot")


@pytest.mark.parametrize("seed", range(4))
def test_F_f_matches_newton_euler_over_the_prosthesis_in_stance(full_sim, seed):
    """Σ (m a, dh/dt) of the prosthesis bodies = F_f + λ_g + gravity, about the socket."""
    q, v = random_state(full_sim, seed)
    u = np.random.default_rng(seed).normal(scale=30, size=full_sim.B.shape[1])
    sol = solve_constrained(full_sim, _stance(full_sim, q, v), q, v, u)
    plant, ctx = full_sim.plant, full_sim.context_at(q, v)
    accels = plant.CalcSpatialAccelerationsFromVdot(ctx, sol.vdot)
    socket = full_sim.point_position(q, "prosthesis_thigh")
    force, moment = np.zeros(2), 0.0
    for name in PROSTHESIS_BODIES:
        body = plant.GetBodyByName(name)
        X = plant.EvalBodyPoseInWorld(ctx, body)
        V = plant.EvalBodySpatialVelocityInWorld(ctx, body)
        A = accels[int(body.index())]
        M_B = body.CalcSpatialInertiaInBodyFrame(ctx)
        m = M_B.get_mass()
        p_com = X.multiply(M_B.get_com())[[0, 2]]
        # Acceleration of the CoM and rate of angular momentum about it (planar).
        r = X.rotation().multiply(M_B.get_com())
        w, alpha = V.rotational(), A.rotational()
        a_com = A.translational() + np.cross(alpha, r) + np.cross(w, np.cross(w, r))
        I_com = M_B.Shift(M_B.get_com()).CalcRotationalInertia().get_moments()[1]
        f = m * (a_com[[0, 2]] - G)
        d = p_com - socket
        force += f
        moment += I_com * alpha[1] + (d[1] * f[0] - d[0] * f[1])
    # External: F_f at the socket (socket frame → world), λ_g at the sole, the knee
    # motor torque is internal to the prosthesis.
    F_f = sol.multiplier("F_f")
    pitch = full_sim.frame_pitch(q, "prosthesis_thigh")
    c, s_ = np.cos(pitch), np.sin(pitch)
    R = np.array([[c, s_], [-s_, c]])  # pitch about +y in (x, z)
    lam_g = sol.multiplier("lambda_g")
    sole = full_sim.point_position(q, "prosthesis_sole") - socket
    assert np.allclose(force, R @ F_f[:2] + lam_g, atol=1e-8)
    ext_moment = F_f[2] + (sole[1] * lam_g[0] - sole[0] * lam_g[1])
    assert moment == pytest.approx(ext_moment, abs=1e-8)


@pytest.mark.parametrize("seed", range(6))
def test_impact_map_stops_the_foot_conserves_momentum_and_loses_energy(full_sim, seed):
    q, v = random_state(full_sim, seed)
    foot = "left_sole"
    anchor = full_sim.point_position(q, foot)
    cons = [InterfaceConstraint(), PointContact(foot, tuple(anchor))]
    L_before = full_sim.spatial_momentum_about(q, v, anchor)[0]
    ke_before = full_sim.kinetic_energy(q, v)
    v_plus = impact_map(full_sim, cons, q, v).v_plus
    assert np.abs(full_sim.point_velocity(q, v_plus, foot)).max() < 1e-10
    assert full_sim.spatial_momentum_about(q, v_plus, anchor)[0] == pytest.approx(L_before,
                                                                                  abs=1e-9)
    assert full_sim.kinetic_energy(q, v_plus) <= ke_before + 1e-12


@pytest.mark.parametrize("seed", range(3))
def test_affine_response_matches_the_constrained_solution(full_sim, seed):
    q, v = random_state(full_sim, seed)
    u = np.random.default_rng(seed).normal(scale=30, size=full_sim.B.shape[1])
    cons = _stance(full_sim, q, v)
    sol = solve_constrained(full_sim, cons, q, v, u)
    r = affine_in_torque(full_sim, cons, q, v)
    assert np.allclose(r.A @ u + r.a, sol.vdot, atol=1e-9)
    assert np.allclose(r.L @ u + r.l, sol.lam, atol=1e-7)


def _drake_terms(plant, q, v, frame: str):
    """D, H, J_xz, J̇ q̇_xz of ``frame``'s origin from a fresh context of ``plant``."""
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    F, W = plant.GetFrameByName(frame), plant.world_frame()
    J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV, F, np.zeros(3), W, W)
    a = plant.CalcBiasTranslationalAcceleration(ctx, JacobianWrtVariable.kV, F, np.zeros(3), W,
                                                W)
    H = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)
    return plant.CalcMassMatrix(ctx), H, J[[0, 2]], a[[0, 2], 0]


def test_memoized_terms_follow_the_state_given_and_are_read_only(full_sim):
    """PlanarModel's per-state memo: each query gives Drake's numbers at the state it is
    given, whatever was asked before (at another q, or at the same q with another q̇),
    and what it returns cannot be written by a caller."""
    frame = "prosthesis_sole"
    (q1, v1), (q2, v2) = random_state(full_sim, 0), random_state(full_sim, 1)
    # Interleaved: a new q, the same q with a new q̇, then back to the first state.
    for q, v in ((q1, v1), (q2, v2), (q2, v1), (q1, v1), (q1, v2)):
        D_ref, H_ref, J_ref, a_ref = _drake_terms(full_sim.plant, q, v, frame)
        np.testing.assert_array_equal(full_sim.bias(q, v), H_ref)
        np.testing.assert_array_equal(full_sim.mass_matrix(q), D_ref)
        p, J, Jdot_v = full_sim.point_kinematics(q, v, frame)
        np.testing.assert_array_equal(J, J_ref)
        np.testing.assert_array_equal(Jdot_v, a_ref)
        np.testing.assert_array_equal(full_sim.point_position(q, frame), p)
        np.testing.assert_array_equal(full_sim.point_velocity(q, v, frame), J_ref @ v)
    D = full_sim.mass_matrix(q1)
    assert full_sim.mass_matrix(q1.copy()) is D        # the same q: computed once
    full_sim.bias(q1, v2)
    assert full_sim.mass_matrix(q1) is D               # a new q̇ keeps what depends on q
    with pytest.raises(ValueError):
        D[0, 0] = 0.0
    with pytest.raises(ValueError):
        J[0, 0] = 0.0



def test_velocity_dependent_queries_refuse_a_missing_velocity(full_sim):
    """A q̇-dependent query with v=None would read the context's last velocities and
    memoize them per q alone; it is refused, and the q-only queries still work."""
    q, v = random_state(full_sim, 0)
    H = full_sim.bias(q, v).copy()
    queries = {
        "bias": lambda: full_sim.bias(q, None),
        "energy": lambda: full_sim.energy(q, None),
        "kinetic_energy": lambda: full_sim.kinetic_energy(q, None),
        "frame_bias_acceleration": lambda: full_sim.frame_bias_acceleration(
            q, None, "prosthesis_thigh"),
        "point_bias_acceleration": lambda: full_sim.point_bias_acceleration(
            q, None, "prosthesis_sole"),
    }
    for name, query in queries.items():
        with pytest.raises(ValueError, match=rf"PlanarModel\.{name} depends on the velocities"):
            query()
    assert full_sim.mass_matrix(q).shape == (full_sim.nv, full_sim.nv)
    assert full_sim.bias(q, v) == pytest.approx(H, rel=0, abs=0)
