"""The hybrid plant in a Drake Simulator: energy, constraints, impacts, falls."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_prosthesis.cli import main
from drake_prosthesis.plant.hybrid_plant import PNS, PS, HumanProsthesisPlant, PlantConfig
from drake_prosthesis.sim.scenarios import InitialPose, load_scenario
from drake_prosthesis.sim.simulation import initial_state, simulate


def _zero_torque_sim(model, plant_config: PlantConfig, pose: InitialPose, accuracy=1e-7,
                     v0_base_x: float = 0.0):
    builder = DiagramBuilder()
    plant = builder.AddSystem(HumanProsthesisPlant(model, plant_config))
    for port in ("u_r", "u_s"):
        n = plant.GetInputPort(port).size()
        src = builder.AddSystem(ConstantVectorSource(np.zeros(n)))
        builder.Connect(src.get_output_port(), plant.GetInputPort(port))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    q, v, domain = initial_state(plant, pose)
    v[model.v_index("base_x")] = v0_base_x
    plant.set_initial_state(ctx, q, v, domain)
    ResetIntegratorFromFlags(sim, "runge_kutta3", 1e-3)
    sim.get_mutable_integrator().set_target_accuracy(accuracy)
    sim.get_mutable_context().SetAccuracy(accuracy)
    return sim, plant, ctx


@pytest.mark.parametrize("baumgarte", [0.0, 10.0])
def test_zero_torque_stance_conserves_energy_and_constraints(full_sim, baumgarte):
    pose = InitialPose(torso_pitch_deg=3.0, left_hip_deg=4.0, left_knee_deg=8.0,
                       right_hip_deg=2.0, prosthesis_knee_deg=4.0)
    # No strike during the 1 s: the energy check is of the continuous dynamics.
    config = PlantConfig(min_step_length_m=1e3, baumgarte_rate=baumgarte)
    sim, plant, ctx = _zero_torque_sim(full_sim, config, pose)
    q, v = plant.qv(ctx)
    e0 = full_sim.energy(q, v)
    worst_e, worst_h, worst_hd, max_ke = 0.0, 0.0, 0.0, 0.0
    for t in np.linspace(0.01, 1.0, 100):
        sim.AdvanceTo(t)
        q, v = plant.qv(ctx)
        worst_e = max(worst_e, abs(full_sim.energy(q, v) - e0))
        max_ke = max(max_ke, full_sim.kinetic_energy(q, v))
        r = plant.GetOutputPort("constraint_residual").Eval(ctx)
        worst_h, worst_hd = max(worst_h, r[0]), max(worst_hd, r[1])
    assert max_ke > 50.0, "the walker should have collapsed and gained kinetic energy"
    assert worst_e / abs(e0) < 1e-6
    assert worst_h < 1e-6 and worst_hd < 1e-6


def test_foot_strike_applies_the_impact_map_and_switches_domain(full_sim):
    """Leaning forward with the left leg ahead, the left foot strikes: ps → pns."""
    pose = InitialPose(domain="ps", torso_pitch_deg=0.0, left_hip_deg=22.0, left_knee_deg=4.0,
                       right_hip_deg=-18.0, prosthesis_knee_deg=0.0)
    sim, plant, ctx = _zero_torque_sim(full_sim, PlantConfig(), pose, accuracy=1e-7,
                                       v0_base_x=0.6)
    assert plant.hybrid(ctx).domain == PS
    t = 0.0
    while plant.hybrid(ctx).steps == 0 and t < 1.0:
        t += 0.005
        sim.AdvanceTo(t)
    h = plant.hybrid(ctx)
    assert h.steps == 1 and h.domain == PNS
    q, v = plant.qv(ctx)
    foot = full_sim.point_position(q, "left_sole")
    # The strike was localized on the ground, past the minimum step length.
    assert abs(foot[1]) < 1e-4
    assert foot[0] - full_sim.point_position(q, "prosthesis_sole")[0] >= 0.15
    assert np.allclose([h.stance_x, h.stance_z], foot, atol=1e-6)
    assert np.abs(full_sim.point_velocity(q, v, "left_sole")).max() < 1e-3


def test_passive_scenario_falls_and_stops_cleanly():
    config = load_scenario("passive")
    result = simulate(config)
    s = result.summary
    assert s["fell"] and s["stop_reason"] == "fell"
    assert s["fall_message"].startswith("fell at t = ")
    # It stopped at the fall, not at the time limit.
    assert s["sim_time_s"] < config.max_sim_time_s
    assert s["sim_time_s"] == pytest.approx(s["fall_time_s"], abs=config.integrator.max_step_s)
    assert s["diagnostics"]["constraint_residual_max"] < 1e-6
    hip = result.logs["x"][:, 1]  # base_z
    assert hip[-1] < 0.7 * hip[0]


def test_simulate_cli_writes_summary_log_and_replay(tmp_path, capsys):
    paths = {k: tmp_path / f"run.{k}" for k in ("json", "npz", "html")}
    rc = main(["simulate", "--scenario", "passive", "--no-progress", "--summary",
               str(paths["json"]), "--log", str(paths["npz"]), "--html", str(paths["html"])])
    assert rc == 0
    summary = json.loads(paths["json"].read_text())
    for key in ("scenario", "controller", "steps_completed", "fell", "sim_time_s",
                "wall_time_s", "real_time_factor"):
        assert key in summary
    assert summary["diagnostics"]["constraint_residual_max"] < 1e-6
    log = np.load(paths["npz"])
    assert log["x"].shape == (len(log["t"]), 20) and log["F_f"].shape[1] == 3
    html = paths["html"].read_text()
    assert html.startswith("<!DOCTYPE html>") or "<html" in html[:500]
    assert "three" in html.lower() and len(html) > 100_000  # self-contained viewer
    assert "steps_completed" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--scenario", "marathon"], "unknown scenario 'marathon'"),
    (["simulate", "--controller", "magic"], "unknown controller 'magic'"),
    (["diagram", "--scenario", "nope"], "unknown scenario 'nope'"),
])
def test_cli_user_errors_are_one_line_exit_2(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_scenario_config_file_with_unknown_key_is_exit_2(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("plant: {min_step_lenght_m: 0.2}\n")
    assert main(["simulate", "--config", str(cfg), "--no-progress"]) == 2
    assert "unknown key 'plant.min_step_lenght_m'" in capsys.readouterr().err


def test_diagram_cli_writes_dot(tmp_path):
    assert main(["diagram", "--scenario", "passive", "--detail", "full",
                 "--out", str(tmp_path)]) == 0
    dot = (tmp_path / "passive-full.dot").read_text()
    for name in ("plant", "human_controller", "prosthesis_controller", "scene_graph",
                 "u_r", "u_s", "F_f", "lambda_g"):
        assert name in dot


def test_same_config_gives_identical_logs():
    """Determinism: two runs of one config (noise, a seed, a sensor fault) produce
    bit-identical logs, every one of them, whether or not the run makes a replay
    (a visualizer inside the diagram ended integrator steps at its publishes:
    ``viz.replay``); another seed does not."""
    from drake_prosthesis.hardware.faults import Fault
    config = load_scenario("paper-hardware", controller="id-clf-qp-fest", steps=1)
    config.max_sim_time_s = 0.3
    config.prosthesis.hardware.encoder_noise_rad = 1e-3
    config.prosthesis.hardware.imu_pitch_noise_rad = 1e-3
    config.prosthesis.hardware.seed = 7
    config.faults.events = [Fault("encoder-dropped", 0.1, 0.01)]
    from drake_prosthesis.control.prosthesis_controller import Diagnostics
    timing = Diagnostics._fields.index("qp_solve_us")  # wall-clock, not state

    def logs(result):
        out = dict(result.logs)
        out["diagnostics"] = np.delete(out["diagnostics"], timing, axis=1)
        return out

    replayed = simulate(config, html=True)
    assert replayed.html
    a, b = logs(simulate(config)), logs(replayed)
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    config.prosthesis.hardware.seed = 8
    c = logs(simulate(config))
    assert not np.array_equal(a["diagnostics"], c["diagnostics"])


def test_a_reused_diagram_runs_as_a_new_one():
    """A diagram simulated again (the stability return map reuses one) gives the run
    a new diagram gives, bit for bit: no state outside the Drake context (the QP's
    warm start) carries over from the first run."""
    from drake_prosthesis.sim.diagram import build_diagram
    from drake_prosthesis.sim.simulation import _simulator

    config = load_scenario("paper-sim", controller="id-clf-qp-fest-ri")

    def run(built) -> np.ndarray:
        simulator = _simulator(built, config)
        simulator.Initialize()
        simulator.AdvanceTo(0.12)
        plant = built.plant
        return plant.GetOutputPort("x").Eval(
            plant.GetMyContextFromRoot(simulator.get_context())).copy()

    reused = build_diagram(config, detail="loop")
    run(reused)
    assert np.array_equal(run(reused), run(build_diagram(config, detail="loop")))
