"""The human's step-to-step speed regulation by torso lean (issue 18, item 2;
control/speed_regulation.py): the PI law against hand arithmetic, the regulator's lean from
a step's mean hip speed, the shifted outputs' derivatives against finite differences, the
human law linearizing the shifted outputs, the lean's geometry, the default off, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.human_controller import HumanControlConfig, HumanController
from drake_prosthesis.control.speed_regulation import (
    SpeedRegulationConfig,
    SpeedRegulator,
    apply_lean,
    gait_domain_speeds,
    lean_at,
    next_lean,
)
from drake_prosthesis.gait.gait_file import load_gait
from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.models.names import PNS, PS
from drake_prosthesis.plant.hybrid_plant import HumanProsthesisPlant, PlantConfig
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import load_scenario

LEAN_ON = SpeedRegulationConfig(kind="torso-lean", kp=0.5, ki=0.25, max_lean=0.25)


def test_next_lean_is_pi_on_the_last_steps_speed_error_with_anti_windup():
    """δ_k = k_p e_k + k_i Σ e, e = v* − v̄, by hand; at the limit the integral is held."""
    lean, integral = next_lean(LEAN_ON, speed=1.1, target=1.3, integral=0.0)
    assert lean == pytest.approx(0.5 * 0.2 + 0.25 * 0.2)           # 0.15 rad
    assert integral == pytest.approx(0.2)
    lean, integral = next_lean(LEAN_ON, speed=1.2, target=1.3, integral=integral)
    assert lean == pytest.approx(0.5 * 0.1 + 0.25 * 0.3)           # 0.125 rad
    assert integral == pytest.approx(0.3)
    lean, held = next_lean(LEAN_ON, speed=0.7, target=1.3, integral=integral)
    assert lean == pytest.approx(0.25)                             # 0.3 + 0.225 clipped
    assert held == pytest.approx(0.3)                              # not wound up
    lean, _ = next_lean(LEAN_ON, speed=1.5, target=1.3, integral=0.0)
    assert lean == pytest.approx(-0.5 * 0.2 - 0.25 * 0.2)          # too fast: lean back


def test_gait_domain_speeds_are_the_periods_step_lengths_over_its_time(full_sim):
    """Over a period the hip moves two step lengths (each the feet's distance at the guard
    where the swing foot strikes): the per-domain speeds weighted by the durations give it."""
    gait = load_gait()
    speeds = gait_domain_speeds(full_sim, gait)
    ps, pns = gait.domain("ps"), gait.domain("pns")
    x = {f: lambda q, f=f: full_sim.point_position(np.asarray(q), f)[0]
         for f in ("left_sole", "prosthesis_sole")}
    lengths = (x["left_sole"](ps.guard_q) - x["prosthesis_sole"](ps.guard_q)
               + x["prosthesis_sole"](pns.guard_q) - x["left_sole"](pns.guard_q))
    assert speeds @ [ps.duration_s, pns.duration_s] == pytest.approx(lengths, rel=1e-9)
    assert 1.0 < speeds.min() and speeds.max() < 1.6    # a walk's speed, m/s


def test_regulator_sets_the_lean_from_the_steps_mean_hip_speed(full_sim):
    """Hip from x = 0.2 m at t = 0 to 0.8 m at the impact near 0.5 s (ps → pns): v̄ is
    Δx/Δt, and the lean the regulator outputs is k_p e + k_i e for e = 1.3 − v̄, blended
    from the previous lean (0) in the new step (domain pns)."""
    config = SpeedRegulationConfig(kind="torso-lean", kp=0.5, ki=0.25, target_speed=1.3)
    regulator = SpeedRegulator(full_sim, load_gait(), config)
    sim = Simulator(regulator)
    ctx = sim.get_mutable_context()
    x = np.zeros(full_sim.nq + full_sim.nv)
    x[full_sim.q_index("base_x")] = 0.2
    regulator.GetInputPort("x").FixValue(ctx, x)
    regulator.GetInputPort("domain").FixValue(ctx, [PS])
    sim.Initialize()
    sim.AdvanceTo(0.4995)
    np.testing.assert_allclose(regulator.GetOutputPort("lean").Eval(ctx), [0, 0, PS])
    x[full_sim.q_index("base_x")] = 0.8
    regulator.GetInputPort("x").FixValue(ctx, x)
    regulator.GetInputPort("domain").FixValue(ctx, [PNS])
    sim.AdvanceTo(0.5008)                     # the regulator's first tick after it: 0.5 s
    v_bar = 0.6 / 0.5
    e = 1.3 - v_bar
    np.testing.assert_allclose(regulator.GetOutputPort("lean").Eval(ctx),
                               [0.0, 0.75 * e, PNS], atol=1e-12)


def test_lean_blend_is_continuous_across_the_regulators_tick():
    """Before the regulator sees the impact the human holds the old lean; after, the blend
    starts there (δ(0) = from) and reaches the new lean at τ = blend."""
    assert lean_at(np.array([0.0, 0.05, PS]), PNS, 0.0, 0.3) == (0.05, 0.0, 0.0)
    assert lean_at(np.array([0.05, 0.12, PNS]), PNS, 0.0, 0.3)[0] == pytest.approx(0.05)
    assert lean_at(np.array([0.05, 0.12, PNS]), PNS, 0.15, 0.3)[0] == pytest.approx(0.085)
    assert lean_at(np.array([0.05, 0.12, PNS]), PNS, 0.3, 0.3) == (0.12, 0.0, 0.0)


def test_apply_lean_shifts_both_hips_and_its_derivatives_match_differences(full_sim):
    """y = y_a − y_d(τ) − δ(τ) on the hips only; J_y = ∂y/∂q and J̇_y q̇ = (d/dt J_y) q̇ by
    central differences, mid-blend (δ' and δ'' nonzero)."""
    from conftest import random_state
    gait = load_gait()
    g = gait.domain("ps").human_part()
    lean = np.array([0.02, 0.15, PS])
    hips = [g.outputs.index("left_hip"), g.outputs.index("right_hip")]
    knee = g.outputs.index("left_knee")
    states = [random_state(full_sim, seed) for seed in range(20)]
    states = [(q, v) for q, v in states if output_terms(full_sim, q, v, g).tau > 0.02][:3]
    assert len(states) == 3
    for q, v in states:
        blend = 2.0 * output_terms(full_sim, q, v, g).tau     # mid-blend: τ / blend = 0.5

        def shifted(q, v, blend=blend):
            return apply_lean(full_sim, q, v, g, output_terms(full_sim, q, v, g), lean, PS,
                              blend)
        out, plain = shifted(q, v), output_terms(full_sim, q, v, g)
        d = lean_at(lean, PS, out.tau, blend)[0]
        np.testing.assert_allclose(out.y[hips], plain.y[hips] - d, atol=1e-12)
        assert out.y[knee] == plain.y[knee]
        h = 1e-6
        J_fd = np.column_stack([(shifted(q + h * e, v).y - shifted(q - h * e, v).y) / (2 * h)
                                for e in np.eye(full_sim.nq)])
        np.testing.assert_allclose(out.J, J_fd, atol=1e-6)
        Jdot_fd = (shifted(q + h * v, v).J - shifted(q - h * v, v).J) @ v / (2 * h)
        np.testing.assert_allclose(out.Jdot_v, Jdot_fd, atol=1e-5)


def test_lean_turns_the_torso_forward_over_fixed_legs(full_sim):
    """+δ on both hips with the torso +δ in pitch leaves both thighs' pitch where it was
    and moves the shoulder forward of the hip: a forward lean over the same legs."""
    q = np.asarray(load_gait().domain("ps").guard_q, float)
    leaned = q.copy()
    delta = 0.1
    for j in ("base_pitch", "left_hip", "right_hip"):
        leaned[full_sim.q_index(j)] += delta
    for thigh in ("left_thigh", "prosthesis_thigh"):
        assert full_sim.frame_pitch(leaned, thigh) == pytest.approx(
            full_sim.frame_pitch(q, thigh), abs=1e-12)
    assert (full_sim.point_position(leaned, "shoulder")[0]
            > full_sim.point_position(q, "shoulder")[0] + 0.03)


def test_human_with_lean_linearizes_the_shifted_outputs(full_sim):
    """On the rigid plant the human's u_r with the lean gives ÿ = −K_p y − K_d ẏ for the
    shifted outputs (an exact feedback linearization of y − δ(τ)), not the unshifted ones."""
    from conftest import random_state
    from drake_prosthesis.plant.dynamics import solve_constrained
    plant = HumanProsthesisPlant(full_sim, PlantConfig())
    gait = load_gait()
    human = HumanController(PlanarModel(full_sim.urdf), plant.constraints_per_domain(), gait,
                            HumanControlConfig(rate_hz=0.0, speed_regulation=LEAN_ON))
    g = gait.domain("ps").human_part()
    lean = np.array([0.0, 0.2, PS])
    for seed in range(2):
        q, v = random_state(full_sim, seed)
        u_s = np.array([17.0])
        u_r = human.torque(q, v, u_s, PS, None, lean)[0]
        anchor = full_sim.point_position(q, "prosthesis_sole")
        vdot = solve_constrained(full_sim, plant.constraints(PS, anchor), q, v,
                                 plant.torque_vector(u_r, u_s)).vdot
        out = human.outputs(q, v, PS, lean)
        nu = -400.0 * out.y - 40.0 * out.y_dot
        assert np.abs(out.J @ vdot + out.Jdot_v - nu).max() < 1e-6
        plain = output_terms(full_sim, q, v, g)
        assert np.abs(plain.J @ vdot + plain.Jdot_v
                      - (-400.0 * plain.y - 40.0 * plain.y_dot)).max() > 1.0


def test_default_human_has_no_regulator_and_the_lean_reaches_human_and_oracle():
    config = load_scenario("paper-sim", controller="id-clf-qp-ff")
    built = build_diagram(config, detail="loop")
    assert not built.diagram.HasSubsystemNamed("speed_regulator")
    assert not built.diagram.GetSubsystemByName("human_controller").HasInputPort("lean")
    config.human.speed_regulation = LEAN_ON
    built = build_diagram(config, detail="loop")
    assert built.diagram.HasSubsystemNamed("speed_regulator")
    for name in ("human_controller", "interaction_force_oracle"):
        port = built.diagram.GetSubsystemByName(name).GetInputPort("lean")
        assert port.size() == 3


@pytest.mark.parametrize("text, message", [
    ("{kind: lean}", "human.speed_regulation.kind must be one of off, torso-lean"),
    ("{kind: torso-lean, kp: -1.0}", "human.speed_regulation.kp must be a finite number"),
    ("{kind: torso-lean, max_lean: 0.0}", r"human.speed_regulation.max_lean must be in"),
    ("{kind: torso-lean, blend: 0.0}", r"human.speed_regulation.blend must be in"),
])
def test_bad_speed_regulation_config_is_a_one_line_user_error(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(f"human:\n  speed_regulation: {text}\n")
    with pytest.raises(UserError, match=message):
        load_scenario("paper-sim", path)


def test_bad_speed_regulation_config_exits_2(tmp_path, capsys):
    from drake_prosthesis.cli import main
    path = tmp_path / "bad.yaml"
    path.write_text("human:\n  speed_regulation: {kind: torso-lean, rate_hz: 0.0}\n")
    assert main(["simulate", "--scenario", "paper-sim", "--steps", "1", "--config",
                 str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "human.speed_regulation.rate_hz must be a finite number > 0" in err
    assert "\n" not in err
