"""The rate analysis: lag weights, the recursion's contraction factor in closed
forms, and the factor against one measured on a short run."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_prosthesis.experiments import rate_analysis as ra
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import subsystem_state_from_full
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import gait_initial_state


@pytest.mark.parametrize("period, human_rate, delay, expected", [
    (1e-3, 0.0, 0.0, [1.0]),              # continuous: reacts within the tick
    (1e-3, 1000.0, 0.0, [0.0, 1.0]),      # held at the same instants: one tick late
    (5e-3, 1000.0, 0.0, [0.8, 0.2]),      # 200 Hz prosthesis, 1 kHz human
    (1e-3, 0.0, 0.01, [0.0] * 10 + [1.0]),
])
def test_human_lag_weights(period, human_rate, delay, expected):
    assert ra.human_lag_weights(period, human_rate, delay) == pytest.approx(expected)


@pytest.mark.parametrize("rho", [0.2, 0.7, 1.0, 1.5, 1.9, 2.5])
def test_contraction_factor_closed_forms(rho):
    # Continuous human, ideal sensors, N = 1: e_k = (1 − ρ) e_{k−1}.
    assert ra.contraction_factor(1.0, rho, rho, [1.0]) == pytest.approx(abs(1 - rho))
    # The model's authority exact: eq. 12's average of N residuals cancels every lag.
    assert ra.contraction_factor(rho, rho, rho, [1.0], n_average=10) == pytest.approx(0.0,
                                                                                      abs=1e-6)
    # A human one tick late, model = held authority: e_k = −(c / a_held) e_{k−2}.
    held, react = 2.0, 2.0 - rho
    assert ra.contraction_factor(held, react, held, [0.0, 1.0]) == pytest.approx(
        np.sqrt(abs(react - held) / held))


def _walker(config):
    built = build_diagram(config)
    simulator = Simulator(built.diagram)
    root = simulator.get_mutable_context()
    plant = built.plant
    plant.set_initial_state(plant.GetMyMutableContextFromRoot(root),
                            *gait_initial_state(plant, built.gait))
    root.SetAccuracy(config.integrator.accuracy)
    simulator.Initialize()
    return built, simulator, root


def _held_torque(built, root) -> float:
    controller = built.controller
    return controller.GetOutputPort("u_s").Eval(controller.GetMyContextFromRoot(root))[0]


def test_contraction_factor_against_a_measured_one():
    """Two identical -fest-ri walks (lumped, s = 0.4, 1 kHz, continuous human); one
    has its held torque raised by δ at a mid-stance tick. The difference in the
    commanded torques then shrinks by the predicted factor 1 − a_react / a_m per
    tick (N = 1, ideal sensors)."""
    config = load_scenario("paper-sim", controller="id-clf-qp-fest-ri")
    config.human.rate_hz = 0.0
    config.prosthesis.reflected_inertia = dc.replace(config.prosthesis.reflected_inertia,
                                                     form="lumped", scale=0.4)
    period, t0, delta = config.prosthesis.period_s, 0.2, 5.0
    (ref, sim_ref, root_ref), (pert, sim_pert, root_pert) = _walker(config), _walker(config)
    sim_ref.AdvanceTo(t0)
    sim_pert.AdvanceTo(t0)
    held = pert.controller.GetMyMutableContextFromRoot(root_pert)
    held.get_mutable_discrete_state(0).get_mutable_value()[0] += delta
    errors = []
    for k in range(1, 5):
        for sim in (sim_ref, sim_pert):
            sim.AdvanceTo(t0 + k * period + 1e-9)
        errors.append(_held_torque(pert, root_pert) - _held_torque(ref, root_ref))
    plant = ref.plant
    q, v = plant.qv(plant.GetMyContextFromRoot(root_ref))
    sub = PlanarModel(ref.controller.model.urdf)
    gait = ref.gait.domain("ps").prosthesis_part()
    human = ref.diagram.GetSubsystemByName("human_controller")
    react, held_authority = ra.closed_loop_authority(plant, human, sub, gait, q, v)
    s = subsystem_state_from_full(plant.model, sub, q, v)
    a_m = ra.model_authority(ref.controller.qp.sub, gait, s.q, s.v)  # the QP's own model
    predicted = ra.contraction_factor(a_m, react, held_authority, [1.0])
    measured = np.array([errors[0] / delta, *(np.array(errors[1:]) / errors[:-1])])
    assert 0.5 < predicted < 0.95  # a case where the factor is neither 0 nor 1
    assert measured == pytest.approx(np.full(len(measured), predicted), abs=0.1)
