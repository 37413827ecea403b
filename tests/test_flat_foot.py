"""The flat-foot stance domain of the knee-ankle model (issue 18 item 1, paper §IV).

Physics, not the code's own arithmetic: the constraint residual (positions,
velocities, accelerations) of a PD-held flat-foot stance stays at solver
tolerance; a flat-foot strike stops the whole new stance foot, including the toe's
forward velocity and the foot's rotation, which the constraint's three rows do not
name (the foot's rigidity must give them).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.plant.constraints import stack
from drake_prosthesis.plant.flat_foot import centre_of_pressure, foot_pitch
from drake_prosthesis.plant.hybrid_plant import PNS, PS, HumanProsthesisPlant, PlantConfig
from drake_prosthesis.plant.impact_map import impact_map

FLAT = PlantConfig(foot="flat", min_step_length_m=0.15)
#: The held posture (deg): leaning a little, the left leg ahead.
POSE = {"base_pitch": 2.0, "left_hip": 22.0, "left_knee": 12.0, "right_hip": -14.0,
        "prosthesis_knee": 6.0}


def _solve(model, q, unknowns, residual):
    """Newton on ``residual(q)`` = 0 over the joints ``unknowns`` (finite differences)."""
    idx = [model.q_index(j) for j in unknowns]
    for _ in range(30):
        r = np.asarray(residual(q), dtype=float)
        if np.abs(r).max() < 1e-12:
            return q
        J = np.zeros((len(r), len(idx)))
        for k, i in enumerate(idx):
            dq = q.copy()
            dq[i] += 1e-7
            J[:, k] = (np.asarray(residual(dq)) - r) / 1e-7
        q = q.copy()
        q[idx] -= np.linalg.lstsq(J, r, rcond=None)[0]
    raise AssertionError(f"posture did not converge: {residual(q)}")


def flat_pose(model, left_clearance: float | None = None) -> np.ndarray:
    """q of POSE with the prosthesis foot flat at the origin; with ``left_clearance``
    the left foot flat that high above the ground too (left leg solved)."""
    q = np.zeros(model.nq)
    for joint, deg in POSE.items():
        q[model.q_index(joint)] = np.radians(deg)
    q = _solve(model, q, ["prosthesis_ankle"], lambda q: [foot_pitch(model, q, "prosthesis")])
    q[[model.q_index("base_x"), model.q_index("base_z")]] -= model.point_position(
        q, "prosthesis_sole")
    if left_clearance is not None:
        def left(q):
            return np.array([foot_pitch(model, q, "left"),
                             model.point_position(q, "left_sole")[1] - left_clearance])
        q = _solve(model, q, ["left_hip", "left_knee", "left_ankle"], left)
    return q


def _pd_held(model, config: PlantConfig, q0: np.ndarray, q_target: np.ndarray,
             accuracy: float = 1e-8, v0: np.ndarray | None = None,
             ankle_gains: tuple[float, float] = (200.0, 2.0)):
    """The plant with every actuated joint PD-held at ``q_target`` (Drake's PidController;
    the ankles at ``ankle_gains`` (K_p, K_d))."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(HumanProsthesisPlant(model, config))
    joints = model.actuator_names()     # one actuator per joint, same names
    n, nx = len(joints), model.nq + model.nv
    P = np.zeros((2 * n, nx))
    for k, j in enumerate(joints):
        P[k, model.q_index(j)] = 1.0
        P[n + k, model.nq + model.v_index(j)] = 1.0
    # The controller's output in (u_r, u_s) order for the two input ports.
    order = [joints.index(a) for a in plant.human_actuators + plant.prosthesis_actuators]
    out = np.eye(n)[order]
    ankle = np.array(["ankle" in j for j in joints])
    kp, kd = np.where(ankle, ankle_gains[0], 1500.0), np.where(ankle, ankle_gains[1], 60.0)
    pid = builder.AddSystem(PidController(P, out, kp, np.zeros(n), kd))
    target = builder.AddSystem(ConstantVectorSource(np.concatenate([P[:n, :model.nq] @ q_target,
                                                                    np.zeros(n)])))
    split = builder.AddSystem(Demultiplexer([len(plant.human_actuators),
                                             len(plant.prosthesis_actuators)]))
    builder.Connect(plant.GetOutputPort("x"), pid.get_input_port_estimated_state())
    builder.Connect(target.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(pid.get_output_port_control(), split.get_input_port())
    builder.Connect(split.get_output_port(0), plant.GetInputPort("u_r"))
    builder.Connect(split.get_output_port(1), plant.GetInputPort("u_s"))
    sim = Simulator(builder.Build())
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.set_initial_state(ctx, q0, np.zeros(model.nv) if v0 is None else v0, PS)
    ResetIntegratorFromFlags(sim, "runge_kutta3", 1e-3)
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    sim.get_mutable_context().SetAccuracy(accuracy)
    return sim, plant, ctx


def _residuals(plant, ctx) -> tuple[float, float, float]:
    """max |h|, max |J_h q̇|, max |J_h q̈ + J̇_h q̇| of the plant's active constraints."""
    q, v = plant.qv(ctx)
    h = plant.hybrid(ctx)
    c = stack(plant.model, plant.constraints(int(h.domain), (h.stance_x, h.stance_z)), q, v)
    vdot = plant.solution(ctx).vdot
    return (float(np.abs(c.h).max()), float(np.abs(c.J @ v).max()),
            float(np.abs(c.J @ vdot + c.Jdot_v).max()))


def _newton_ground_force(model, q, v, vdot) -> np.ndarray:
    """m a_CoM − m g (x, z): the ground force Newton's law asks for."""
    c = model.context_at(q, v)
    w = model.world
    J = model.plant.CalcJacobianCenterOfMassTranslationalVelocity(c, JacobianWrtVariable.kV, w, w)
    a = J @ vdot + model.plant.CalcBiasCenterOfMassTranslationalAcceleration(
        c, JacobianWrtVariable.kV, w, w)
    m = model.plant.CalcTotalMass(c)
    return m * (a[[0, 2]] - np.array([0.0, -9.81]))


@pytest.mark.parametrize("baumgarte", [0.0, 10.0])
def test_pd_held_flat_foot_stance_keeps_heel_and_toe_on_the_ground(full, baumgarte):
    """Heel and toe held over 0.4 s of a PD-held stance: residuals at solver tolerance,
    the foot level, and the centre of pressure between heel and toe (a physical flat
    foot: both normal forces >= 0; the plant's flat foot is bilateral, so this is the
    held posture's and the ankle gains' property, not the plant's: a stiffer prosthesis
    ankle PD, 1000 N m/rad, puts it 4 mm past the toe here)."""
    config = PlantConfig(foot="flat", baumgarte_rate=baumgarte, min_step_length_m=1e3)
    q0 = flat_pose(full)
    # Held 3 deg more knee flexion than it starts at: the body moves, the foot must not.
    target = q0.copy()
    target[full.q_index("prosthesis_knee")] += np.radians(3.0)
    sim, plant, ctx = _pd_held(full, config, q0, target)
    assert plant.dynamics_path == "reference"
    worst = np.zeros(3)
    knee0 = q0[full.q_index("prosthesis_knee")]
    for t in np.linspace(0.01, 0.4, 40):
        sim.AdvanceTo(t)
        worst = np.maximum(worst, _residuals(plant, ctx))
        q, _ = plant.qv(ctx)
        sol = plant.solution(ctx)
        lam = sol.multiplier("lambda_g")
        foot = plant.stance_constraint(PS, (0.0, 0.0))
        x_cop = centre_of_pressure(full, q, foot, lam)
        heel, toe = (full.point_position(q, p)[0] for p in (foot.heel, foot.toe))
        assert heel <= x_cop <= toe
        assert abs(foot_pitch(full, q, "prosthesis")) < 1e-6
    q, _ = plant.qv(ctx)
    assert q[full.q_index("prosthesis_knee")] - knee0 > np.radians(2.0), "it did not move"
    # λ_g on the port is the foot's total, and Newton's law of the whole body holds:
    # ground force + m g = m a_CoM (the interface's wrench is internal).
    assert np.allclose(plant.GetOutputPort("lambda_g").Eval(ctx), _newton_ground_force(
        full, *plant.qv(ctx), plant.solution(ctx).vdot), rtol=1e-8, atol=1e-6)
    assert worst[0] < 1e-9 and worst[1] < 1e-9, worst
    assert worst[2] < (1e-11 if baumgarte == 0.0 else 1e-7), worst


def test_flat_foot_impact_map_stops_the_whole_new_stance_foot(full):
    """The impact map with the new stance foot flat: heel, toe (both x and z) and the
    foot's rotation at rest after it, the interface rigid."""
    plant = HumanProsthesisPlant(full, FLAT)
    q = flat_pose(full, left_clearance=0.0)
    step = full.point_position(q, "left_sole")[0] - full.point_position(q, "prosthesis_sole")[0]
    assert step > 0.15
    # A pre-impact velocity consistent with ps (interface and prosthesis foot still),
    # the left foot moving down and forward.
    rng = np.random.default_rng(3)
    c_ps = stack(full, plant.constraints(PS, (0.0, 0.0)), q, np.zeros(full.nv))
    N = np.linalg.svd(c_ps.J)[2][c_ps.J.shape[0]:].T
    v = N @ rng.normal(size=N.shape[1])
    assert np.abs(full.point_velocity(q, v, "left_heel")).max() > 0.1
    anchor = full.point_position(q, "left_sole")
    result = impact_map(full, plant.constraints(PNS, anchor), q, v)
    vp = result.v_plus
    for point in ("left_heel", "left_toe", "left_sole"):
        assert np.abs(full.point_velocity(q, vp, point)).max() < 1e-10, point
    assert abs(full.frame_twist_jacobian(q, "left_foot")[2] @ vp) < 1e-10
    assert np.abs(vp[[full.v_index(j) for j in ("socket_x", "socket_z", "socket_pitch")]]
                  ).max() < 1e-12
    # The impulse is what changed the momentum: D (q̇⁺ − q̇⁻) = Jᵀ Λ.
    c = stack(full, plant.constraints(PNS, anchor), q, vp)
    assert np.allclose(full.mass_matrix(q) @ (vp - v), c.J.T @ result.impulse, atol=1e-9)


def test_flat_foot_strike_in_simulation_switches_domain_and_leaves_the_foot_at_rest(full):
    """A left foot moving straight down, flat, strikes flat: the witness fires,
    ps → pns, and the new stance foot is at rest and level, anchored where it struck."""
    q0 = flat_pose(full, left_clearance=0.001)
    plant = HumanProsthesisPlant(full, FLAT)
    # q̇ consistent with ps (interface, prosthesis foot still), the left foot's twist
    # (v_x, v_z, ω) = (0, −0.4 m/s, 0): the least-norm solution.
    c_ps = stack(full, plant.constraints(PS, (0.0, 0.0)), q0, np.zeros(full.nv))
    A = np.vstack([c_ps.J, full.frame_twist_jacobian(q0, "left_foot")])
    v0 = np.linalg.lstsq(A, np.r_[np.zeros(c_ps.J.shape[0]), 0.0, -0.4, 0.0], rcond=None)[0]
    sim, plant, ctx = _pd_held(full, FLAT, q0, q0, accuracy=1e-7, v0=v0,
                               ankle_gains=(1000.0, 10.0))
    t = 0.0
    while plant.hybrid(ctx).steps == 0 and t < 0.1:
        t += 0.0005
        sim.AdvanceTo(t)
    h = plant.hybrid(ctx)
    assert h.steps == 1 and h.domain == PNS
    assert t - h.t_last_impact < 0.0005 and 0.001 < h.t_last_impact < 0.004
    q, v = plant.qv(ctx)
    # Right after the strike (< 0.5 ms of Baumgarte pull on the strike's pitch error
    # since): heel and toe on the ground, level, at rest (they were moving down at
    # 0.4 m/s), anchored where the foot struck.
    for point in ("left_heel", "left_toe"):
        assert abs(full.point_position(q, point)[1]) < 5e-4, point
        assert np.abs(full.point_velocity(q, v, point)).max() < 2e-3, point
    assert abs(foot_pitch(full, q, "left")) < 2e-3
    assert abs(full.frame_twist_jacobian(q, "left_foot")[2] @ v) < 1e-2
    assert full.point_position(q, "left_sole")[0] - h.stance_x == pytest.approx(0.0, abs=1e-5)


def test_flat_foot_needs_the_full_model(full_sim):
    with pytest.raises(UserError, match="ankle"):
        HumanProsthesisPlant(full_sim, FLAT)
    with pytest.raises(UserError, match="foot must be one of"):
        PlantConfig(foot="flatt").validate("plant.")
