"""``build_diagram(config)``: the paper's Fig. 2 as a Drake Diagram.

    human controller ──u_r──► plant ──x, domain──► Prosthesis ──u_s──► plant
          ▲      ▲              │                   (sensors → force estimator
          │      └──── u_s ─────┼──────────────────  → ID-CLF-QP → motor drive)
          └──── x, domain ──────┤                          ▲
                                └──► F_f oracle ── F_f ────┘  (id-clf-qp-ff only)

The plant (eq. 1-3, hybrid), the human (feedback linearization), the
``Prosthesis`` sub-Diagram (``prosthesis/``), the exact-F_f oracle where
the prosthesis controller asks for it (``force_source == "oracle"``) and
the torso push. Then, in ``add_taps_and_loggers``: the evaluation taps
(the true force, the true subsystem state; only where a metric reads them,
``force_truth_taps``), the loggers and the geometry
for SceneGraph/Meshcat. ``detail="loop"`` leaves those out: the block
diagram of the loop alone. A ``zero-torque`` scenario (passive) replaces
the human and the prosthesis by zero sources.

Every system has a ``PlanarModel`` of its own (the plant's, the human's,
the oracle's, each part of the prosthesis's), but the prosthesis controller and its
force estimator, which share theirs (``Prosthesis._stance_model``).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.geometry import Box, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLogSink
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.human_controller import HumanController
from drake_prosthesis.control.interaction_force_oracle import InteractionForceOracle
from drake_prosthesis.control.prosthesis_controller import (
    STANCE_FORCE,
    ProsthesisControlConfig,
    stance_clf,
)
from drake_prosthesis.control.speed_regulation import SpeedRegulator
from drake_prosthesis.gait.gait_file import DEFAULT_GAIT_FILE, Gait, load_gait
from drake_prosthesis.hardware.ideal_sensors import IdealSensors
from drake_prosthesis.models.generation import generate_urdf, model_path
from drake_prosthesis.models.model_error import true_plant_params
from drake_prosthesis.models.params import ModelParams, load_model_params
from drake_prosthesis.plant.contact_plant import ContactPlant
from drake_prosthesis.plant.hybrid_plant import HumanProsthesisPlant
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.prosthesis.prosthesis import SOCKET_WRENCH, Prosthesis
from drake_prosthesis.prosthesis.protocol import ControllerFactory
from drake_prosthesis.sim.disturbance import PushConfig, TorsoPush
from drake_prosthesis.sim.force_truth import ForceTruth
from drake_prosthesis.sim.replay_overlay import ReplayOverlay
from drake_prosthesis.sim.scenarios import ScenarioConfig

#: "loop": plant, human, prosthesis, oracle, push; "full": and taps, loggers, geometry.
DETAILS = ("loop", "full")
LOGGED_PORTS = ("x", "domain", "steps", "F_f", "lambda_g", "constraint_residual")
#: Logged too where the plant has them (the contact plant: each foot's ground force).
OPTIONAL_PLANT_PORTS = ("foot_forces",)
#: Signals logged at the prosthesis's rate: log key → (system, port).
TICK_LOGS = {"diagnostics": ("prosthesis", "diagnostics"), "u_s": ("prosthesis", "u_command"),
             "Jh_T_lambda": ("prosthesis", "Jh_T_lambda"), "F_used": ("prosthesis", "F_used"),
             "F_socket": ("prosthesis", "F_socket"),
             "x_bar": ("prosthesis", "x_bar"), "imu_estimate": ("prosthesis", "imu_estimate"),
             "imu_truth": ("prosthesis", "imu_truth"),
             "force_truth.joint_space_force": ("force_truth", "joint_space_force"),
             "force_truth.tick_mid_force": ("force_truth", "tick_mid_force")}
GROUND_RGBA = np.array([0.55, 0.6, 0.55, 1.0])


@dc.dataclass
class BuiltDiagram:
    diagram: Diagram
    plant: HumanProsthesisPlant | ContactPlant
    loggers: dict[str, VectorLogSink]
    scene_graph: SceneGraph | None = None
    visualizer: MeshcatVisualizer | None = None
    gait: Gait | None = None
    prosthesis: Prosthesis | None = None

    @property
    def controller(self):
        """The prosthesis controller (inside the Prosthesis), None when passive."""
        return None if self.prosthesis is None else self.prosthesis.controller


def build_diagram(config: ScenarioConfig, meshcat: Meshcat | None = None,
                  prosthesis_controller_factory: ControllerFactory | None = None,
                  detail: str = "full") -> BuiltDiagram:
    """The scenario's diagram: the loop of Fig. 2, then (``detail="full"``) taps,
    loggers, geometry and Meshcat. ``prosthesis_controller_factory``: a
    controller of your own (``prosthesis.protocol``) in place of ``ProsthesisController``.
    """
    if detail not in DETAILS:
        raise UserError(f"unknown diagram detail '{detail}' (valid: {', '.join(DETAILS)})")
    builder = DiagramBuilder()
    params = load_model_params(config.params_file or None)
    true_params = true_plant_params(params, config.model_error)
    urdf = model_path(true_params, "human_prosthesis", config.model_config)
    plant = builder.AddNamedSystem("plant", make_plant(config, true_params, urdf))
    built = BuiltDiagram(None, plant, {})
    if config.controller == "zero-torque":
        add_zero_torque(builder, plant)
    else:
        built.gait = load_gait(config.gait_file or DEFAULT_GAIT_FILE)
        human = add_human(builder, plant, built.gait, config)
        built.prosthesis = add_prosthesis(builder, plant, built.gait, config, params,
                                          prosthesis_controller_factory)
        for system in (plant, human):
            builder.Connect(built.prosthesis.GetOutputPort("u_s"), system.GetInputPort("u_s"))
        if built.prosthesis.force_source == "oracle":
            add_oracle(builder, plant, built.gait, human, built.prosthesis)
        if built.prosthesis.HasInputPort(SOCKET_WRENCH):  # a load cell at the socket
            builder.Connect(plant.GetOutputPort("F_f"),
                            built.prosthesis.GetInputPort(SOCKET_WRENCH))
        if config.push.active:
            add_push(builder, plant, built.gait, config.push)
    if detail == "full":
        add_taps_and_loggers(builder, built, config, meshcat)
    built.diagram = builder.Build()
    built.diagram.set_name(f"drake_prosthesis[{config.name}]")
    return built


def make_plant(config: ScenarioConfig, true_params: ModelParams, urdf
               ) -> HumanProsthesisPlant | ContactPlant:
    """The true plant of ``config.plant.kind``: the rigid hybrid one, or the
    compliant-contact MultibodyPlant (the same model, the interface welded)."""
    if config.plant.kind == "multibody-contact":
        welded = generate_urdf(true_params, "human_prosthesis", config.model_config,
                               weld_interface=True)
        return ContactPlant(PlanarModel(urdf), welded, config.plant, config.contact)
    return HumanProsthesisPlant(PlanarModel(urdf), config.plant)


def add_zero_torque(builder: DiagramBuilder, plant: HumanProsthesisPlant) -> None:
    for port, names in (("u_r", plant.human_actuators), ("u_s", plant.prosthesis_actuators)):
        name = "human_controller" if port == "u_r" else "prosthesis_controller"
        source = builder.AddNamedSystem(name, ConstantVectorSource(np.zeros(len(names))))
        builder.Connect(source.get_output_port(), plant.GetInputPort(port))


def add_human(builder: DiagramBuilder, plant: HumanProsthesisPlant, gait: Gait,
              config: ScenarioConfig) -> HumanController:
    """The human: u_r from the full state x and the prosthesis torque u_s (§IV); eq. 1-2
    solved as the plant solves them (``plant.dynamics``)."""
    human = builder.AddNamedSystem("human_controller", HumanController(
        PlanarModel(plant.model.urdf), plant.constraints_per_domain(), gait, config.human,
        dynamics=config.plant.dynamics))
    for port in ("x", "domain"):
        builder.Connect(plant.GetOutputPort(port), human.GetInputPort(port))
    if human.HasInputPort("F_f"):   # the felt-force socket model (issue 18)
        if not config.plant.socket.compliant:
            raise UserError("human.socket: felt-force needs a compliant plant socket "
                            "(plant.socket.kind: compliant)")
        builder.Connect(plant.GetOutputPort("F_f"), human.GetInputPort("F_f"))
    if human.HasInputPort("lean"):   # the human's speed regulation (issue 18)
        regulator = builder.AddNamedSystem("speed_regulator", SpeedRegulator(
            PlanarModel(plant.model.urdf), gait, config.human.speed_regulation))
        for port in ("x", "domain"):
            builder.Connect(plant.GetOutputPort(port), regulator.GetInputPort(port))
        builder.Connect(regulator.GetOutputPort("lean"), human.GetInputPort("lean"))
    builder.Connect(human.GetOutputPort("u_r"), plant.GetInputPort("u_r"))
    return human


def add_prosthesis(builder: DiagramBuilder, plant: HumanProsthesisPlant, gait: Gait,
                   config: ScenarioConfig, params: ModelParams,
                   factory: ControllerFactory | None = None) -> Prosthesis:
    """The Prosthesis, reading the plant's x and domain through its sensors.

    Its prosthesis model is the nominal one (``params``): with model error
    the plant differs from what the prosthesis was given.
    """
    sub_urdf = model_path(params, "prosthesis", config.model_config)
    human_urdf = model_path(params, "human_prosthesis", config.model_config)
    prosthesis = builder.AddSystem(Prosthesis(plant.model.urdf, sub_urdf, gait, params.prosthesis,
                                              config.prosthesis, config.faults, factory,
                                              human_urdf))
    for port in ("x", "domain"):
        builder.Connect(plant.GetOutputPort(port), prosthesis.GetInputPort(port))
    return prosthesis


def add_oracle(builder: DiagramBuilder, plant: HumanProsthesisPlant, gait: Gait,
               human: HumanController, prosthesis: Prosthesis) -> InteractionForceOracle:
    """ID-CLF-QP+F_f: F_f of eq. 3 under the full-order feedback-linearizing torque
    (and for -ffx F_f as the affine function of u_s it is under the human's law)."""
    n_outputs = len(gait.domain("ps").prosthesis_part().outputs)
    oracle = builder.AddNamedSystem("interaction_force_oracle", InteractionForceOracle(
        PlanarModel(plant.model.urdf), plant.constraints_per_domain(), gait, human,
        stance_clf(prosthesis.config, n_outputs)))
    for port in ("x", "domain"):
        builder.Connect(plant.GetOutputPort(port), oracle.GetInputPort(port))
    if oracle.HasInputPort("lean"):   # the human's speed regulation: the same lean
        builder.Connect(builder.GetSubsystemByName("speed_regulator").GetOutputPort("lean"),
                        oracle.GetInputPort("lean"))
    builder.Connect(oracle.GetOutputPort("F_f"), prosthesis.GetInputPort("F_f"))
    if prosthesis.HasInputPort("F_f_affine"):
        builder.Connect(oracle.GetOutputPort("F_f_affine"),
                        prosthesis.GetInputPort("F_f_affine"))
    return oracle


def add_push(builder: DiagramBuilder, plant: HumanProsthesisPlant, gait: Gait,
             push: PushConfig) -> TorsoPush:
    """The torso push, into the plant's ``external_force`` input."""
    system = builder.AddNamedSystem("torso_push", TorsoPush(PlanarModel(plant.model.urdf),
                                                            gait, push))
    for port in ("x", "domain", "steps"):
        builder.Connect(plant.GetOutputPort(port), system.GetInputPort(port))
    builder.Connect(system.GetOutputPort("external_force"),
                    plant.GetInputPort("external_force"))
    return system


def add_taps_and_loggers(builder: DiagramBuilder, built: BuiltDiagram, config: ScenarioConfig,
                         meshcat: Meshcat | None) -> None:
    """What the paper's figure does not draw: the true-force tap, the loggers,
    the geometry for SceneGraph and, with a Meshcat, the visualizer and overlay."""
    plant = built.plant
    joint_space, mid_tick = (force_truth_taps(built.prosthesis.config, config.tick_mean_truth)
                             if built.prosthesis is not None else (False, False))
    if joint_space:
        add_force_truth(builder, plant, built.gait, built.prosthesis, mid_tick)
    log = _logger(builder)
    for name in LOGGED_PORTS + tuple(p for p in OPTIONAL_PLANT_PORTS if plant.HasOutputPort(p)):
        built.loggers[name] = log(plant.GetOutputPort(name), f"log_{name}", config.log_period_s)
    if built.prosthesis is not None:
        human = builder.GetSubsystemByName("human_controller")
        built.loggers["human_y"] = log(human.GetOutputPort("y"), "log_human_y",
                                       config.log_period_s)
        if builder.HasSubsystemNamed("speed_regulator"):   # its state, per log sample
            built.loggers["speed_regulator"] = log(
                builder.GetSubsystemByName("speed_regulator").GetOutputPort("state"),
                "log_speed_regulator", config.log_period_s)
        for key, (system, port) in TICK_LOGS.items():
            if (not builder.HasSubsystemNamed(system)
                    or not builder.GetSubsystemByName(system).HasOutputPort(port)):
                continue  # F_socket: only a controller that reports one; the truth taps
            source = builder.GetSubsystemByName(system).GetOutputPort(port)
            built.loggers[key] = log(source, f"log_{key.split('.')[-1]}",
                                     config.prosthesis.period_s)
    built.scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    geometry = add_plant_geometry(builder, built.scene_graph, str(plant.model.urdf))
    builder.Connect(plant.GetOutputPort("q"), geometry.get_input_port())
    if meshcat is not None:
        add_meshcat(builder, built, meshcat)


def _logger(builder: DiagramBuilder):
    def log(port, name: str, period_s: float) -> VectorLogSink:
        logger = LogVectorOutput(port, builder, period_s)
        logger.set_name(name)
        return logger
    return log


#: ``tick_mean_truth: auto`` samples the true force mid-tick up to this prosthesis rate.
TICK_MEAN_AUTO_MAX_HZ = 5000.0


def force_truth_taps(config: ProsthesisControlConfig, tick_mean: str = "on"
                     ) -> tuple[bool, bool]:
    """Which of the ``ForceTruth`` tap's outputs a run's metrics read (``sim.metrics``):
    the joint-space force for every QP stance law (``force_estimate_nrmse`` compares
    the interaction term the QP assumed with it; a PD stance has none), and the
    mid-tick sample only for the estimated-force laws (``force_estimate_nrmse_tick_mean``:
    an estimate measures the tick's mean force) and as ``tick_mean``
    (``ScenarioConfig.tick_mean_truth``) asks: "on", "off", or "auto" (on up to
    ``TICK_MEAN_AUTO_MAX_HZ``). The mid-tick sample is a periodic event at t_k + T/2, a
    second stop of the integrator every tick, after which every cache is recomputed (the
    plant's solution and the continuous human law included): 2 s of -ff walking took
    13.1 s of CPU with it, 9.6 s without; at 20 kHz it doubles the derivative evaluations
    (6.0 → 3.0 per tick). At such rates the tick's mean and its end differ little
    (``force_estimate_nrmse_same_tick`` remains)."""
    joint_space = config.stance != "pd"
    mid = joint_space and STANCE_FORCE.get(config.stance) == "estimator"
    if tick_mean == "off" or (tick_mean == "auto" and config.rate_hz > TICK_MEAN_AUTO_MAX_HZ):
        mid = False
    return joint_space, mid


def add_force_truth(builder: DiagramBuilder, plant: HumanProsthesisPlant, gait: Gait,
                    prosthesis: Prosthesis, mid_tick: bool = True) -> ForceTruth:
    """The true joint-space force on the prosthesis at its true state (an
    evaluation tap, Fig. 4b), read through ideal sensors of its own; ``mid_tick``:
    also sampled in the middle of every tick (``ForceTruth.tick_mid_force``)."""
    sub_urdf = prosthesis.sub_urdf
    true_state = builder.AddNamedSystem("true_state", IdealSensors(
        PlanarModel(plant.model.urdf), PlanarModel(sub_urdf), gait))
    truth = builder.AddNamedSystem("force_truth", ForceTruth(
        PlanarModel(sub_urdf), prosthesis.config.period_s if mid_tick else None))
    for port in ("x", "domain"):
        builder.Connect(plant.GetOutputPort(port), true_state.GetInputPort(port))
    for port in ("x_bar", "domain"):
        builder.Connect(true_state.GetOutputPort(port), truth.GetInputPort(port))
    for port in ("F_f", "lambda_g"):
        builder.Connect(plant.GetOutputPort(port), truth.GetInputPort(port))
    return truth


def add_plant_geometry(builder: DiagramBuilder, scene_graph: SceneGraph, urdf: str,
                       ) -> MultibodyPositionToGeometryPose:
    """A visual copy of the model registered with SceneGraph, posed from q."""
    visual = MultibodyPlant(0.0)
    visual.RegisterAsSourceForSceneGraph(scene_graph)
    Parser(visual).AddModels(urdf)
    visual.RegisterVisualGeometry(visual.world_body(), RigidTransform([0.0, 0.0, -0.025]),
                                  Box(40.0, 1.0, 0.05), "ground", GROUND_RGBA)
    visual.Finalize()
    to_pose = builder.AddNamedSystem("plant_geometry", MultibodyPositionToGeometryPose(visual))
    builder.Connect(to_pose.get_output_port(),
                    scene_graph.get_source_pose_port(visual.get_source_id()))
    to_pose.visual_plant = visual  # keep the plant alive with the system
    return to_pose


def add_meshcat(builder: DiagramBuilder, built: BuiltDiagram, meshcat: Meshcat) -> None:
    """The Meshcat visualizer and the replay overlay (contact marker, F_f arrow)."""
    plant = built.plant
    built.visualizer = MeshcatVisualizer.AddToBuilder(
        builder, built.scene_graph, meshcat, MeshcatVisualizerParams(publish_period=1 / 60))
    overlay = builder.AddNamedSystem("replay_overlay", ReplayOverlay(
        meshcat, PlanarModel(plant.model.urdf), plant.feet, publish_period=1 / 60))
    for name in ("x", "domain", "F_f"):
        builder.Connect(plant.GetOutputPort(name), overlay.GetInputPort(name))
