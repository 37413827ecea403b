"""The compliant-contact plant (issue 18 item 3): its coordinates are the planar model's,
standing it carries the body's weight, and its socket wrench is the hybrid plant's F_f."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from conftest import random_state
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.gait.gait_file import load_gait
from drake_prosthesis.models.generation import generate_urdf
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.contact_plant import ContactPlant, ContactPlantConfig
from drake_prosthesis.plant.hybrid_plant import PS, HumanProsthesisPlant, PlantConfig
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import gait_initial_state, simulate

GRAVITY = 9.81


def _contact_plant(model, **contact) -> ContactPlant:
    welded = generate_urdf(ModelParams(), "human_prosthesis", "sim", weld_interface=True)
    return ContactPlant(model, welded, PlantConfig(), ContactPlantConfig(**contact))


class JointHold(LeafSystem):
    """u_r, u_s: a joint PD holding every actuated joint at ``q0`` (zero velocity)."""

    def __init__(self, model, plant, q0):
        super().__init__()
        self._x = self.DeclareVectorInputPort("x", model.nq + model.nv)
        names = model.actuator_names()
        self.rows = {port: (np.array([model.q_index(n) for n in actuators]),
                            np.array([model.v_index(n) for n in actuators]))
                     for port, actuators in (("u_r", plant.human_actuators),
                                             ("u_s", plant.prosthesis_actuators))}
        assert sorted(plant.human_actuators + plant.prosthesis_actuators) == sorted(names)
        self.q0, self.nq = q0, model.nq
        for port, (qi, _) in self.rows.items():
            self.DeclareVectorOutputPort(port, len(qi), lambda c, o, p=port: self._pd(c, o, p))

    def _pd(self, context, output: BasicVector, port: str) -> None:
        x = self._x.Eval(context)
        qi, vi = self.rows[port]
        output.SetFromVector(-800.0 * (x[qi] - self.q0[qi]) - 40.0 * x[self.nq + vi])


def _standing(full_sim, settle_s: float = 3.0, **contact):
    """The contact plant standing in double support at the gait's strike pose (both
    soles on the ground, the centre of mass between them), held by a joint PD."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(_contact_plant(full_sim, **contact))
    q0, _, domain = gait_initial_state(plant, load_gait())
    hold = builder.AddSystem(JointHold(full_sim, plant, q0))
    builder.Connect(plant.GetOutputPort("x"), hold.GetInputPort("x"))
    for port in ("u_r", "u_s"):
        builder.Connect(hold.GetOutputPort(port), plant.GetInputPort(port))
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    plant.set_initial_state(plant.GetMyMutableContextFromRoot(root), q0, np.zeros(full_sim.nv),
                            domain)
    sim.AdvanceTo(settle_s)
    return plant, hold, root


def test_coordinates_round_trip_through_the_multibody_plant(full_sim):
    """x is the planar model's (q, q̇) for a MultibodyPlant state, and every body sits
    where the planar model puts it."""
    plant = _contact_plant(full_sim)
    context = plant.CreateDefaultContext()
    mbp_context = plant.GetSubsystemContext(plant.mbp, context)
    for seed in range(3):
        q, v = random_state(full_sim, seed)
        plant.set_initial_state(context, q, v, PS)
        x = plant.GetOutputPort("x").Eval(context)
        np.testing.assert_array_equal(x, np.concatenate([q, v]))
        W = plant.mbp.world_frame()
        for frame in ("torso", "shoulder", "left_sole", "prosthesis_thigh", "prosthesis_sole"):
            p = plant.mbp.CalcPointsPositions(mbp_context, plant.mbp.GetFrameByName(frame),
                                              np.zeros(3), W)[[0, 2], 0]
            np.testing.assert_allclose(p, full_sim.point_position(q, frame), atol=1e-12)
            V = plant.mbp.CalcJacobianTranslationalVelocity(
                mbp_context, JacobianWrtVariable.kV, plant.mbp.GetFrameByName(frame),
                np.zeros(3), W, W)[[0, 2]] @ plant.mbp.GetVelocities(mbp_context)
            np.testing.assert_allclose(V, full_sim.point_velocity(q, v, frame), atol=1e-12)
    q[full_sim.q_index("socket_z")] = 0.01
    with pytest.raises(UserError, match="welds the interface"):
        plant.set_initial_state(context, q, v, PS)


@pytest.fixture(scope="module")
def standing(full_sim):
    return _standing(full_sim)


def test_standing_posture_carries_the_body_weight(standing, full_sim):
    """Both feet down, joints held: it settles, and the ground's normal forces add up
    to the body weight within 1 %."""
    plant, _, root = standing
    context = plant.GetMyContextFromRoot(root)
    _, v = plant.qv(context)
    assert np.abs(v).max() < 1e-3, "not settled"
    f = plant.GetOutputPort("foot_forces").Eval(context)     # (x, z) prosthesis, left
    weight = plant.mbp.CalcTotalMass(plant.GetSubsystemContext(plant.mbp, context)) * GRAVITY
    q, _ = plant.qv(context)   # the planar model's mass: the same bodies
    assert weight == pytest.approx(full_sim.plant.CalcTotalMass(full_sim.context_at(q)) * GRAVITY)
    print(f"standing: {f[1]:.2f} + {f[3]:.2f} = {f[1] + f[3]:.3f} N against {weight:.3f} N "
          f"({(f[1] + f[3]) / weight - 1:+.1e}), max |v| {np.abs(v).max():.1e}")
    assert f[1] > 0.2 * weight and f[3] > 0.2 * weight, "both feet should carry load"
    assert f[1] + f[3] == pytest.approx(weight, rel=0.01)
    assert abs(f[0] + f[2]) < 0.01 * weight   # no net horizontal force at rest


def _contact_generalized_forces(plant, context, model, q) -> dict[str, np.ndarray]:
    """Each foot's contact forces as generalized forces of the planar model, each at its
    contact point, and the moment of the prosthesis foot's about its sole point."""
    results = plant.mbp.get_contact_results_output_port().Eval(
        plant.GetSubsystemContext(plant.mbp, context))
    ctx, W = model.context_at(q), model.world
    out = {"left": np.zeros(model.nv), "prosthesis_moment": np.zeros(model.nv)}
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        for sole in ("left_sole", "prosthesis_sole"):
            body = plant.mbp.GetBodyByName(sole).index()
            sign = 1.0 if info.bodyB_index() == body else (
                -1.0 if info.bodyA_index() == body else 0.0)
            if not sign:
                continue
            f = sign * np.asarray(info.contact_force())
            if sole == "left_sole":
                frame = model.frame(sole)
                p_F = model.plant.CalcPointsPositions(ctx, W, info.contact_point(), frame)
                J = model.plant.CalcJacobianTranslationalVelocity(
                    ctx, JacobianWrtVariable.kV, frame, p_F, W, W)
                out["left"] += J.T @ f
            else:   # r × f about the sole, y component: r_z f_x − r_x f_z
                r = np.asarray(info.contact_point())[[0, 2]] - model.point_position(q, sole)
                moment = r[1] * f[0] - r[0] * f[2]
                out["prosthesis_moment"] += model.frame_twist_jacobian(q, sole)[2] * moment
    return out


def test_socket_wrench_matches_the_hybrid_plants_F_f_at_a_static_pose(standing, full_sim):
    """At the settled standing state, the hybrid plant in ps (prosthesis sole pinned)
    given the same q, q̇ and torques, and as external forces the left foot's contact
    force and the moment of the prosthesis foot's about its sole (the pin carries the
    force itself), stays at rest (q̈ ≈ 0), and its F_f and λ_g of eq. 3 are the weld's
    reaction and the prosthesis foot's contact force."""
    plant, hold, root = standing
    context = plant.GetMyContextFromRoot(root)
    q, v = plant.qv(context)
    hold_context = hold.GetMyContextFromRoot(root)
    u_r, u_s = (hold.GetOutputPort(p).Eval(hold_context) for p in ("u_r", "u_s"))
    external = sum(_contact_generalized_forces(plant, context, full_sim, q).values())
    F_f_contact = plant.GetOutputPort("F_f").Eval(context)
    lam_contact = plant.GetOutputPort("foot_forces").Eval(context)[:2]
    for dynamics in ("drake", "reference"):
        hybrid = HumanProsthesisPlant(full_sim, PlantConfig(dynamics=dynamics))
        hc = hybrid.CreateDefaultContext()
        hybrid.set_initial_state(hc, q, v, PS)
        hybrid.GetInputPort("u_r").FixValue(hc, u_r)
        hybrid.GetInputPort("u_s").FixValue(hc, u_s)
        hybrid.GetInputPort("external_force").FixValue(hc, external)
        assert np.abs(hybrid.solution(hc).vdot).max() < 0.05, "the hybrid should be at rest"
        F_f, lam_g = hybrid.multipliers(hc)
        print(f"{dynamics}: F_f hybrid {np.round(F_f, 4)}, contact {np.round(F_f_contact, 4)}; "
              f"lambda_g hybrid {np.round(lam_g, 4)}, contact {np.round(lam_contact, 4)}")
        # 0.1 N, 0.01 N m: what is left of the settling after 3 s (|q̇| < 1e-3).
        np.testing.assert_allclose(F_f_contact[:2], F_f[:2], atol=0.1)
        assert F_f_contact[2] == pytest.approx(F_f[2], abs=0.01)
        np.testing.assert_allclose(lam_contact, lam_g, atol=0.1)
    assert F_f_contact[1] < -100.0, "the socket carries the body down onto the prosthesis"


def test_plant_kind_is_validated(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  kind: mujoco\n")
    with pytest.raises(UserError, match="plant.kind must be one of hybrid, multibody-contact"):
        load_scenario("paper-sim", bad)
    good = tmp_path / "good.yaml"
    good.write_text("plant:\n  kind: multibody-contact\ncontact:\n  time_step_s: 0.0005\n")
    config = load_scenario("paper-sim", good)
    assert config.plant.kind == "multibody-contact" and config.contact.time_step_s == 5e-4
    both = tmp_path / "both.yaml"   # the contact plant welds the socket: no compliant one
    both.write_text("plant:\n  kind: multibody-contact\n  socket: {kind: compliant}\n")
    with pytest.raises(UserError, match="socket.kind compliant needs plant.kind hybrid"):
        load_scenario("paper-sim", both)


def test_paper_sim_runs_on_the_contact_plant(tmp_path):
    """build_diagram wires the contact plant into the paper's loop (human, prosthesis with
    the F_f oracle, the true-force tap, loggers) and the summary names the plant."""
    config_file = tmp_path / "contact.yaml"
    config_file.write_text("plant:\n  kind: multibody-contact\nmax_sim_time_s: 0.05\n")
    config = load_scenario("paper-sim", config_file, controller="id-clf-qp-ff")
    result = simulate(config)
    s = result.summary
    assert s["error"] is None and not s["fell"] and s["stop_reason"] == "time limit"
    assert s["plant"].startswith("multibody-contact (lagged, k 500000 N/m")
    assert result.logs["foot_forces"].shape == (len(result.logs["t"]), 4)
    # the stance (prosthesis) foot carries the body: more than half its weight at the end
    assert result.logs["foot_forces"][-1, 1] > 0.5 * 777.0
