"""The force estimator of eq. 10-12 recovers the plant's J̄_fᵀ F_f."""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from drake_prosthesis.estimation.force_estimator import ForceEstimator
from drake_prosthesis.gait.gait_file import DomainGait, Gait
from drake_prosthesis.hardware.ideal_sensors import IdealSensors
from drake_prosthesis.plant.hybrid_plant import HumanProsthesisPlant, PlantConfig
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem
from drake_prosthesis.sim.scenarios import InitialPose
from drake_prosthesis.sim.simulation import initial_state


class _HeldContactTerm(LeafSystem):
    """Samples J̄_hᵀ λ_g of the true plant each tick and holds it (a 'last tick's λ̄_h')."""

    def __init__(self, plant, sub, sensors, period):
        super().__init__()
        self.plant, self.sub = plant, sub
        self.xb = self.DeclareVectorInputPort("x_bar", sub.nq + sub.nv)
        self.lam = self.DeclareVectorInputPort("lambda_g", 2)
        index = self.DeclareDiscreteState(sub.nv)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("Jh_T_lambda", index)

    def _update(self, context, state):
        x = self.xb.Eval(context)
        J = self.sub.point_jacobian(x[:self.sub.nq], "prosthesis_sole")
        state.get_mutable_vector(0).SetFromVector(J.T @ self.lam.Eval(context))


def _dummy_gait() -> Gait:
    d = [DomainGait(name, 0.4, foot, -0.3, 0.3, ["prosthesis_knee"], [[0.0, 0.0]])
         for name, foot in (("ps", "prosthesis_sole"), ("pns", "left_sole"))]
    return Gait(domains=d)


def test_estimator_with_exact_model_recovers_interaction_force(full_sim, sub_sim):
    dt = 1e-4
    builder = DiagramBuilder()
    plant = builder.AddSystem(HumanProsthesisPlant(full_sim, PlantConfig()))
    zero_r = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    u_s = np.array([5.0])
    src_s = builder.AddSystem(ConstantVectorSource(u_s * 1.0))
    builder.Connect(zero_r.get_output_port(), plant.GetInputPort("u_r"))
    builder.Connect(src_s.get_output_port(), plant.GetInputPort("u_s"))
    sensors = builder.AddSystem(IdealSensors(full_sim, sub_sim, _dummy_gait()))
    builder.Connect(plant.GetOutputPort("x"), sensors.GetInputPort("x"))
    builder.Connect(plant.GetOutputPort("domain"), sensors.GetInputPort("domain"))
    est = builder.AddSystem(ForceEstimator(sub_sim, dt, 1))
    held = builder.AddSystem(_HeldContactTerm(plant, sub_sim, sensors, dt))
    builder.Connect(sensors.GetOutputPort("x_bar"), held.GetInputPort("x_bar"))
    builder.Connect(plant.GetOutputPort("lambda_g"), held.GetInputPort("lambda_g"))
    builder.Connect(sensors.GetOutputPort("x_bar"), est.GetInputPort("x_bar"))
    builder.Connect(sensors.GetOutputPort("domain"), est.GetInputPort("domain"))
    builder.Connect(src_s.get_output_port(), est.GetInputPort("u_s"))
    builder.Connect(held.get_output_port(), est.GetInputPort("Jh_T_lambda"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    ctx = plant.GetMyMutableContextFromRoot(root)
    pose = InitialPose(torso_pitch_deg=3.0, left_hip_deg=4.0, left_knee_deg=8.0,
                       right_hip_deg=2.0, prosthesis_knee_deg=4.0)
    plant.set_initial_state(ctx, *initial_state(plant, pose))
    root.SetAccuracy(1e-8)
    sub = ProsthesisSubsystem(sub_sim)
    est_ctx = est.GetMyContextFromRoot(root)
    sens_ctx = sensors.GetMyContextFromRoot(root)
    errors, scales, previous = [], [], None
    for k in range(1, 1500):
        sim.AdvanceTo(k * dt)
        if previous is not None:
            errors.append(est.GetOutputPort("F_hat").Eval(est_ctx) - previous)
            scales.append(np.abs(previous).max())
        x_bar = sensors.GetOutputPort("x_bar").Eval(sens_ctx)
        Jf = sub.interaction_jacobian(x_bar[:sub_sim.nq], x_bar[sub_sim.nq:])
        previous = Jf.T @ plant.GetOutputPort("F_f").Eval(ctx)
    errors = np.array(errors)
    rms_true = np.sqrt(np.mean(np.square(scales)))
    nrmse = np.sqrt(np.mean(errors**2)) / rms_true
    assert rms_true > 100.0  # a real force, of the order of body weight
    print(f"estimator nrmse {nrmse:.2e} (true rms {rms_true:.1f})")
    assert nrmse < 1e-4, nrmse  # achieves 3.1e-5; H without Coriolis gives 0.014
