"""Running a scenario: initial pose, integrator, stop conditions, summary and logs."""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import EventStatus

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.plant.contact_plant import describe_plant
from drake_prosthesis.plant.hybrid_plant import DOMAINS, PS, HumanProsthesisPlant
from drake_prosthesis.plant.impact_map import impact_map
from drake_prosthesis.prosthesis.protocol import ControllerFactory
from drake_prosthesis.sim.ankle_metrics import ankle_tracking_metrics
from drake_prosthesis.sim.diagram import (
    LOGGED_PORTS,
    OPTIONAL_PLANT_PORTS,
    BuiltDiagram,
    build_diagram,
)
from drake_prosthesis.sim.metrics import (
    controller_metrics,
    ground_contact_metrics,
    swing_summary,
)
from drake_prosthesis.sim.scenarios import InitialPose, ScenarioConfig
from drake_prosthesis.viz.replay import replay_html

_POSE_JOINTS = {"torso_pitch_deg": "base_pitch", "left_hip_deg": "left_hip",
                "left_knee_deg": "left_knee", "right_hip_deg": "right_hip",
                "prosthesis_knee_deg": "prosthesis_knee"}


@dc.dataclass
class SimulationResult:
    summary: dict
    logs: dict[str, np.ndarray]
    html: str | None = None

    @property
    def fell(self) -> bool:
        return bool(self.summary["fell"])

    @property
    def failed(self) -> bool:
        """The run ended on an error inside the simulation (not a fall)."""
        return bool(self.summary.get("error"))


def gait_initial_state(plant: HumanProsthesisPlant, gait: Gait
                       ) -> tuple[np.ndarray, np.ndarray, int]:
    """The start of ps on the gait's orbit: the impact map of the pns guard state."""
    model = plant.model
    pns = gait.domain("pns")
    if not pns.guard_q:
        raise UserError("the gait file has no fixed point (guard_q) to start from")
    q, v = np.zeros(model.nq), np.zeros(model.nv)
    names = model.joint_names()
    for i, joint in enumerate(gait.joint_names):
        if joint not in names:
            raise UserError(f"gait joint '{joint}' is not in the model {model.urdf.name}")
        q[model.q_index(joint)] = pns.guard_q[i]
        v[model.v_index(joint)] = pns.guard_v[i]
    foot = model.point_position(q, plant.feet[PS])
    q[model.q_index("base_x")] -= foot[0]
    q[model.q_index("base_z")] -= foot[1]
    anchor = model.point_position(q, plant.feet[PS])
    v_plus = impact_map(model, plant.constraints(PS, anchor), q, v).v_plus
    return q, v_plus, PS


def initial_state(plant: HumanProsthesisPlant, pose: InitialPose
                  ) -> tuple[np.ndarray, np.ndarray, int]:
    """q from the pose's joint angles, with the stance foot moved to the origin."""
    model = plant.model
    q = np.zeros(model.nq)
    for field, joint in _POSE_JOINTS.items():
        q[model.q_index(joint)] = math.radians(getattr(pose, field))
    domain = DOMAINS.index(pose.domain)
    v = np.zeros(model.nv)
    foot = model.point_position(q, plant.feet[domain])
    q[model.q_index("base_x")] -= foot[0]
    q[model.q_index("base_z")] -= foot[1]
    return q, v, domain


def simulate(config: ScenarioConfig, *, html: bool = False, progress: bool = False,
             prosthesis_controller_factory: ControllerFactory | None = None
             ) -> SimulationResult:
    """Runs ``config`` until its step count, its time limit, a fall or Ctrl-C.

    ``prosthesis_controller_factory``: a prosthesis controller of your own in
    place of ``ProsthesisController`` (the protocol: ``prosthesis.protocol``).
    """
    # The replay is made from the logs afterwards (viz.replay): a visualizer in the
    # diagram would end integrator steps at its publishes and change the run.
    built = build_diagram(config, None, prosthesis_controller_factory)
    simulator = _simulator(built, config)
    root = simulator.get_mutable_context()
    plant = built.plant
    stop = {"reason": "time limit"}
    simulator.set_monitor(_stop_monitor(plant, config.steps, stop))
    wall0 = time.perf_counter()
    simulator.Initialize()
    interrupted = _advance(simulator, config.max_sim_time_s, stop, progress)
    wall = time.perf_counter() - wall0
    logs = collect_logs(built, root)
    html_text = replay_html(str(plant.model.urdf), plant.feet, logs) if html else None
    summary = summarize(config, plant, plant.GetMyContextFromRoot(root), logs, wall,
                        stop["reason"], interrupted)
    summary["error"] = stop.get("error")
    integrator = simulator.get_integrator()
    summary["diagnostics"]["derivative_evaluations"] = int(
        integrator.get_num_derivative_evaluations())
    summary["diagnostics"]["integrator_steps"] = int(integrator.get_num_steps_taken())
    if config.push.active:
        push = built.diagram.GetSubsystemByName("torso_push")
        t0 = push.start_time(push.GetMyContextFromRoot(root))
        summary["push_start_s"] = t0 if t0 >= 0 else None
    if built.controller is not None:
        summary.update(controller_metrics(
            logs, summary["steps_completed"], built.controller.u_max,
            config.prosthesis.period_s, built.gait.domain("ps").human_part().outputs,
            config.prosthesis.estimator_n))
        summary["swing"] = swing_summary(config.prosthesis)
        if config.prosthesis.ankle == "pd":   # the knee-ankle hardware (issue 18)
            summary.update(ankle_tracking_metrics(
                logs, config.prosthesis.ankle_pd, built.gait,
                plant.model.q_index("prosthesis_ankle"), config.prosthesis.period_s))
    return SimulationResult(summary, logs, html_text)


def _simulator(built: BuiltDiagram, config: ScenarioConfig) -> Simulator:
    """A Simulator of the diagram, the plant at its initial state, RK3 set up."""
    simulator = Simulator(built.diagram)
    root = simulator.get_mutable_context()
    plant = built.plant
    if config.initial.from_gait:
        q0, v0, domain = gait_initial_state(plant, built.gait)
    else:
        q0, v0, domain = initial_state(plant, config.initial)
    plant.set_initial_state(plant.GetMyMutableContextFromRoot(root), q0, v0, domain)
    ResetIntegratorFromFlags(simulator, config.integrator.scheme, config.integrator.max_step_s)
    simulator.get_mutable_integrator().set_target_accuracy(config.integrator.accuracy)
    root.SetAccuracy(config.integrator.accuracy)
    return simulator


def _stop_monitor(plant: HumanProsthesisPlant, steps: int, stop: dict):
    """The Simulator monitor that ends the run on a fall or after ``steps`` steps."""
    def monitor(context):
        h = plant.hybrid(plant.GetMyContextFromRoot(context))
        if h.fell:
            stop["reason"] = "fell"
            return EventStatus.ReachedTermination(plant, "fell")
        if steps and h.steps >= steps:
            stop["reason"] = "steps"
            return EventStatus.ReachedTermination(plant, "steps completed")
        return EventStatus.Succeeded()
    return monitor


def _advance(simulator: Simulator, t_end: float, stop: dict, progress: bool) -> bool:
    """Advances in slices (for the progress bar); returns True on Ctrl-C.

    An exception inside the simulation (a failing system) ends the run too:
    ``stop`` gets reason "error" and the message, and the logs so far stay.
    """
    from tqdm import tqdm

    bar = tqdm(total=round(t_end, 3), unit="sim s", disable=not progress, leave=False)
    context = simulator.get_context()
    try:
        while context.get_time() < t_end and stop["reason"] == "time limit":
            simulator.AdvanceTo(min(t_end, context.get_time() + 0.05))
            bar.n = round(context.get_time(), 3)
            bar.refresh()
    except KeyboardInterrupt:
        stop["reason"] = "interrupted"
        return True
    except Exception as e:  # noqa: BLE001 - any failure of a system ends the run cleanly
        stop["reason"] = "error"
        stop["error"] = (f"the simulation failed at t = {context.get_time():.4f} s: "
                         f"{type(e).__name__}: {' '.join(str(e).split())}")
    finally:
        bar.close()
    return False


def collect_logs(built: BuiltDiagram, root) -> dict[str, np.ndarray]:
    logs = {}
    for name, logger in built.loggers.items():
        log = logger.FindLog(root)
        plant_rate = (name in LOGGED_PORTS or name in OPTIONAL_PLANT_PORTS
                      or name in ("human_y", "speed_regulator"))
        time_key = "t" if plant_rate else "t_ticks"
        logs.setdefault(time_key, log.sample_times().copy())
        logs[name] = log.data().T.copy()
    model = built.plant.model
    logs["joint_names"] = np.array(model.joint_names())
    return logs


def _socket_summary(config: ScenarioConfig, plant: HumanProsthesisPlant,
                    logs: dict[str, np.ndarray]) -> dict:
    """A compliant socket's settings, the dynamics path it ran on, and its largest
    deflection |q_f| (mm, mm, deg) over the run (issue 18)."""
    q_f = logs["x"][:, plant._q_f] if len(logs["x"]) else np.zeros((1, 3))
    peak = np.abs(q_f).max(axis=0)
    return {"socket": config.plant.socket.describe(), "plant_dynamics": plant.dynamics_path,
            "socket_deflection_max": [round(peak[0] * 1e3, 2), round(peak[1] * 1e3, 2),
                                      round(math.degrees(peak[2]), 2)]}


def _weight(plant: HumanProsthesisPlant) -> float:
    """The walker's weight, N (the model's total mass times its plant's |g|)."""
    mbp = plant.model.plant
    return (mbp.CalcTotalMass(plant.model.context)
            * float(np.linalg.norm(mbp.gravity_field().gravity_vector())))


def summarize(config: ScenarioConfig, plant: HumanProsthesisPlant, plant_context,
              logs: dict[str, np.ndarray], wall: float, reason: str, interrupted: bool) -> dict:
    h = plant.hybrid(plant_context)
    t = plant_context.get_time()
    residual = logs["constraint_residual"]
    return {
        "scenario": config.name,
        "controller": config.controller,
        "human_timing": config.human.describe() if config.controller != "zero-torque" else None,
        "plant": describe_plant(config.plant, config.contact),
        **(_socket_summary(config, plant, logs) if config.plant.socket.compliant else {}),
        "steps_completed": int(h.steps),
        "fell": bool(h.fell),
        "fall_time_s": float(h.t_fall) if h.fell else None,
        "fall_message": plant.fall_message(plant_context) or None,
        "stop_reason": reason,
        "interrupted": interrupted,
        "sim_time_s": t,
        "wall_time_s": wall,
        "real_time_factor": t / wall if wall > 0 else math.inf,
        "diagnostics": {
            "constraint_residual_max": float(residual[:, 0].max()) if len(residual) else 0.0,
            "constraint_velocity_residual_max":
                float(residual[:, 1].max()) if len(residual) else 0.0,
            "log_samples": int(len(logs["t"])),
            **ground_contact_metrics(logs["lambda_g"], config.log_period_s,
                                     _weight(plant)),
        },
    }
