"""Why the residual-force estimate lags: the torque authority the QP believes in.

Eq. 9 holds 𝓕 fixed over a tick. The subsystem model then predicts that the
knee torque changes the knee output's acceleration by ∂ÿ/∂u_s of the light
prosthesis alone, pinned at the foot and pushed at the socket by a fixed
force. In the closed loop the human's reaction through F_f makes the true
∂ÿ/∂u_s far smaller. Each tick therefore corrects only the fraction
(true / model) of the acceleration error: at rate f the error decays like
exp(−f · true/model · t). ``torque_authority`` measures both numbers at a
state of the paper-sim walk.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.models.names import PS
from drake_prosthesis.plant.constraints import stack
from drake_prosthesis.plant.dynamics import solve_constrained, solve_kkt
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem, subsystem_state_from_full
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import ScenarioConfig
from drake_prosthesis.sim.simulation import gait_initial_state


@dc.dataclass
class TorqueAuthority:
    """∂ÿ_knee/∂u_s (1/(kg m²)): the QP's model, the closed loop, and the loop
    with the human's torque held (no human reaction)."""

    model: float
    closed_loop: float
    human_torque_held: float


def torque_authority(config: ScenarioConfig, t: float, du: float = 1.0) -> TorqueAuthority:
    """Runs ``config`` with id-clf-qp-ff to time ``t`` (in ps) and compares ∂ÿ/∂u_s."""

    config = dc.replace(config, controller="id-clf-qp-ff")
    config.prosthesis = dc.replace(config.prosthesis, stance="id-clf-qp-ff")
    built = build_diagram(config)
    sim = Simulator(built.diagram)
    root = sim.get_mutable_context()
    plant, ctx = built.plant, built.plant.GetMyMutableContextFromRoot(root)
    plant.set_initial_state(ctx, *gait_initial_state(plant, built.gait))
    root.SetAccuracy(config.integrator.accuracy)
    sim.AdvanceTo(t)
    q, v = plant.qv(ctx)
    human = built.diagram.GetSubsystemByName("human_controller")
    sub = built.controller.model
    g = built.controller.gait_ps
    anchor = plant.model.point_position(q, plant.feet[PS])
    u0 = built.controller.GetOutputPort("u_s").Eval(built.controller.GetMyContextFromRoot(root))

    def knee_accel(u_s: np.ndarray, u_r: np.ndarray) -> tuple[float, np.ndarray]:
        sol = solve_constrained(plant.model, plant.constraints(PS, anchor), q, v,
                                plant.torque_vector(u_r, u_s))
        s = subsystem_state_from_full(plant.model, sub, q, v, sol.vdot)
        o = output_terms(sub, s.q, s.v, g)
        return float((o.J @ s.vdot + o.Jdot_v)[0]), sol.multiplier("F_f")

    u1 = u0 + du
    ur0, ur1 = (human.torque(q, v, u, PS)[0] for u in (u0, u1))
    a0, F0 = knee_accel(u0, ur0)
    a1, _ = knee_accel(u1, ur1)
    a1_held, _ = knee_accel(u1, ur0)

    s = subsystem_state_from_full(plant.model, sub, q, v)
    force = ProsthesisSubsystem(sub).interaction_jacobian(s.q, s.v).T @ F0
    D, H, B = sub.mass_matrix(s.q), sub.bias(s.q, s.v), sub.B
    c = stack(sub, ProsthesisSubsystem(sub).stance_constraints(), s.q, s.v)
    o = output_terms(sub, s.q, s.v, g)

    def model_accel(u_s):
        qdd, _ = solve_kkt(D, c.J, B @ u_s + force - H, -c.Jdot_v)
        return float((o.J @ qdd + o.Jdot_v)[0])

    return TorqueAuthority(model=(model_accel(u1) - model_accel(u0)) / du,
                           closed_loop=(a1 - a0) / du, human_torque_held=(a1_held - a0) / du)
