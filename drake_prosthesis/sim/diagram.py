"""``build_diagram(config)``: the paper's block diagram as a Drake Diagram.

    human controller ──u_r──► plant ──x──► sensors ──x̄──► force estimator
          ▲  ▲                 │  F_f         │ x̄, domain       │ 𝓕^avg
          │  └──────── u_s ────┼──────────────┼───────────┐     ▼
          │                    │              └──► prosthesis controller
          └──── x, domain ─────┘                  (ID-CLF-QP, OSQP) ──u_s──► plant
                               │ q
                               ▼
                     plant geometry ─► SceneGraph ─► Meshcat

A ``zero-torque`` scenario (passive) replaces both controllers by zero
sources. Loggers record the plant's outputs and the controller's ticks.
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Callable

import numpy as np
from pydrake.geometry import Box, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLogSink
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from drake_prosthesis.control.human_controller import HumanController
from drake_prosthesis.control.interaction_force_oracle import InteractionForceOracle
from drake_prosthesis.control.prosthesis_controller import ProsthesisController
from drake_prosthesis.control.reflected_inertia import ReflectedHumanModel
from drake_prosthesis.estimation.force_estimator import ForceEstimator
from drake_prosthesis.gait.gait_file import DEFAULT_GAIT_FILE, Gait, load_gait
from drake_prosthesis.hardware.hardware_sensors import HardwareSensors
from drake_prosthesis.hardware.ideal_sensors import IdealSensors
from drake_prosthesis.hardware.motor import MotorDrive
from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.model_error import true_plant_params
from drake_prosthesis.models.params import ModelParams, load_model_params
from drake_prosthesis.plant.hybrid_plant import HumanProsthesisPlant
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem
from drake_prosthesis.sim.disturbance import PushConfig, TorsoPush
from drake_prosthesis.sim.force_truth import ForceTruth
from drake_prosthesis.sim.scenarios import ScenarioConfig

LOGGED_PORTS = ("x", "domain", "steps", "F_f", "lambda_g", "constraint_residual")
#: Controller-side signals, logged at the controller's rate (system, port).
TICK_PORTS = (("prosthesis_controller", "diagnostics"), ("prosthesis_controller", "u_s"),
              ("prosthesis_controller", "Jh_T_lambda"), ("prosthesis_controller", "F_used"),
              ("prosthesis_controller", "F_socket"), ("force_truth", "joint_space_force"))
GROUND_RGBA = np.array([0.55, 0.6, 0.55, 1.0])


@dc.dataclass
class BuiltDiagram:
    diagram: Diagram
    plant: HumanProsthesisPlant
    loggers: dict[str, VectorLogSink]
    scene_graph: SceneGraph
    visualizer: MeshcatVisualizer | None = None
    gait: Gait | None = None
    controller: ProsthesisController | None = None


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


def prosthesis_torque_limits(params: ModelParams, sub: PlanarModel) -> np.ndarray:
    """u_max per prosthesis actuator: motor peak torque times the reduction."""
    limits = {"prosthesis_knee": params.prosthesis.knee_torque_limit,
              "prosthesis_ankle": params.prosthesis.ankle_torque_limit}
    return np.array([limits[a] for a in sub.actuator_names()])


def add_zero_torque(builder: DiagramBuilder, plant: HumanProsthesisPlant) -> None:
    for port, names in (("u_r", plant.human_actuators), ("u_s", plant.prosthesis_actuators)):
        name = "human_controller" if port == "u_r" else "prosthesis_controller"
        source = builder.AddNamedSystem(name, ConstantVectorSource(np.zeros(len(names))))
        builder.Connect(source.get_output_port(), plant.GetInputPort(port))


def add_controllers(builder: DiagramBuilder, plant: HumanProsthesisPlant, gait: Gait,
                    params: ModelParams, config: ScenarioConfig,
                    prosthesis_controller_factory: Callable | None = None,
                    ) -> ProsthesisController:
    """Sensors, force estimator, prosthesis controller and human controller (Fig. 2).

    ``prosthesis_controller_factory(subsystem, gait, u_max, config.prosthesis)``
    (default ``ProsthesisController``) makes the prosthesis controller: a
    LeafSystem with its ports (inputs ``x_bar``, ``domain``, ``swing_phase``,
    ``F_hat``, ``F_f``; outputs ``u_s``, ``Jh_T_lambda``, ``F_used``,
    ``diagnostics``). One without a RES-CLF (a ``clf`` attribute, which the
    exact-F_f oracle of ``id-clf-qp-ff`` needs) reads the plant's F_f instead.
    The scenario's controller faults (missed ticks) act on the default
    controller only; a controller of your own handles its own.
    """
    sub_urdf = model_path(params, "prosthesis", config.model_config)

    def full_model() -> PlanarModel:  # a context of its own for each system
        return PlanarModel(plant.model.urdf)

    def sub_model() -> PlanarModel:
        return PlanarModel(sub_urdf)

    pc = config.prosthesis
    reflected = pc.stance == "id-clf-qp-fest-ri"

    def stance_model() -> PlanarModel:  # -fest-ri: the human's inertia at the socket
        if not reflected:
            return sub_model()
        nominal_full = PlanarModel(model_path(params, "human_prosthesis", config.model_config))
        return ReflectedHumanModel(sub_urdf, nominal_full, gait.domain("ps"),
                                   pc.reflected_inertia)

    ideal = IdealSensors(full_model(), sub_model(), gait)
    if config.sensors == "hardware":
        sensors = builder.AddNamedSystem("sensors", HardwareSensors(
            full_model(), sub_model(), gait, config.hardware, params.prosthesis, config.faults))
        motor = builder.AddNamedSystem("motor_drive", MotorDrive(sub_model(), params.prosthesis,
                                                                 config.hardware))
        # The truth tap reads the true state, not the sensors' estimate.
        truth_sensors = builder.AddNamedSystem("true_state", ideal)
    else:
        sensors = truth_sensors = builder.AddNamedSystem("sensors", ideal)
        motor = None
    # Encoder velocities are position differences: the first after an impact straddles it.
    settle = 1 if config.sensors == "hardware" else 0
    estimator = builder.AddNamedSystem("force_estimator", ForceEstimator(
        stance_model(), pc.period_s, pc.estimator_n, sub_model() if reflected else None,
        settle))
    controller_model = sub_model()
    args = (ProsthesisSubsystem(controller_model), gait,
            prosthesis_torque_limits(params, controller_model), pc)
    controller = builder.AddNamedSystem("prosthesis_controller", (
        prosthesis_controller_factory(*args) if prosthesis_controller_factory
        else ProsthesisController(*args, faults=config.faults,
                                  stance_subsystem=ProsthesisSubsystem(stance_model()))))
    human = builder.AddNamedSystem("human_controller",
                                   HumanController(plant, gait, config.human))
    truth = builder.AddNamedSystem("force_truth", ForceTruth(sub_model()))

    connect = builder.Connect
    for s in {sensors, truth_sensors}:
        connect(plant.GetOutputPort("x"), s.GetInputPort("x"))
        connect(plant.GetOutputPort("domain"), s.GetInputPort("domain"))
    for port in ("x_bar", "domain"):
        connect(sensors.GetOutputPort(port), estimator.GetInputPort(port))
        connect(sensors.GetOutputPort(port), controller.GetInputPort(port))
        connect(truth_sensors.GetOutputPort(port), truth.GetInputPort(port))
    connect(sensors.GetOutputPort("swing_phase"), controller.GetInputPort("swing_phase"))
    connect(estimator.GetOutputPort("F_hat"), controller.GetInputPort("F_hat"))
    if controller.HasInputPort("net_force"):
        connect(estimator.GetOutputPort("net_force"), controller.GetInputPort("net_force"))
    if controller.HasInputPort("estimate_count"):
        connect(estimator.GetOutputPort("count"), controller.GetInputPort("estimate_count"))
    connect(controller.GetOutputPort("u_s"), estimator.GetInputPort("u_s"))
    connect(controller.GetOutputPort("Jh_T_lambda"), estimator.GetInputPort("Jh_T_lambda"))
    # ID-CLF-QP+F_f: F_f of eq. 3 under the full-order feedback-linearizing torque.
    if hasattr(controller, "clf"):
        oracle = builder.AddNamedSystem("interaction_force_oracle", InteractionForceOracle(
            plant, gait, human, controller.clf))
        connect(plant.GetOutputPort("x"), oracle.GetInputPort("x"))
        connect(plant.GetOutputPort("domain"), oracle.GetInputPort("domain"))
        connect(oracle.GetOutputPort("F_f"), controller.GetInputPort("F_f"))
    else:
        connect(plant.GetOutputPort("F_f"), controller.GetInputPort("F_f"))
    applied = controller.GetOutputPort("u_s")
    if motor is not None:
        connect(applied, motor.GetInputPort("u_command"))
        applied = motor.GetOutputPort("u_s")
    connect(applied, plant.GetInputPort("u_s"))
    connect(applied, human.GetInputPort("u_s"))
    connect(plant.GetOutputPort("x"), human.GetInputPort("x"))
    connect(plant.GetOutputPort("domain"), human.GetInputPort("domain"))
    connect(human.GetOutputPort("u_r"), plant.GetInputPort("u_r"))
    for port in ("F_f", "lambda_g"):
        connect(plant.GetOutputPort(port), truth.GetInputPort(port))
    return controller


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


def build_diagram(config: ScenarioConfig, meshcat: Meshcat | None = None,
                  prosthesis_controller_factory: Callable | None = None) -> BuiltDiagram:
    """The whole scenario: plant, controllers, geometry, loggers (and Meshcat).

    ``prosthesis_controller_factory``: see ``add_controllers`` (a controller of
    your own in place of ``ProsthesisController``).
    """
    builder = DiagramBuilder()
    params = load_model_params(config.params_file or None)
    true_params = true_plant_params(params, config.model_error)
    urdf = model_path(true_params, "human_prosthesis", config.model_config)
    plant = builder.AddNamedSystem("plant", HumanProsthesisPlant(PlanarModel(urdf), config.plant))
    gait, controller = None, None
    if config.controller == "zero-torque":
        add_zero_torque(builder, plant)
    else:
        gait = load_gait(config.gait_file or DEFAULT_GAIT_FILE)
        controller = add_controllers(builder, plant, gait, params, config,
                                     prosthesis_controller_factory)
        if config.push.active:
            add_push(builder, plant, gait, config.push)

    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    geometry = add_plant_geometry(builder, scene_graph, str(urdf))
    builder.Connect(plant.GetOutputPort("q"), geometry.get_input_port())

    loggers = {}
    for name in LOGGED_PORTS:
        loggers[name] = LogVectorOutput(plant.GetOutputPort(name), builder, config.log_period_s)
        loggers[name].set_name(f"log_{name}")
    if controller is not None:
        human = builder.GetSubsystemByName("human_controller")
        loggers["human_y"] = LogVectorOutput(human.GetOutputPort("y"), builder,
                                             config.log_period_s)
        loggers["human_y"].set_name("log_human_y")
        for system, port in TICK_PORTS:
            if not builder.GetSubsystemByName(system).HasOutputPort(port):
                continue
            key = f"{system}.{port}" if system != "prosthesis_controller" else port
            loggers[key] = LogVectorOutput(builder.GetSubsystemByName(system).GetOutputPort(
                port), builder, config.prosthesis.period_s)
            loggers[key].set_name(f"log_{port}")

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(publish_period=1 / 60))
        from drake_prosthesis.viz.replay_overlay import ReplayOverlay
        overlay = builder.AddNamedSystem("replay_overlay", ReplayOverlay(
            meshcat, plant.model, plant.feet, publish_period=1 / 60))
        for name in ("x", "domain", "F_f"):
            builder.Connect(plant.GetOutputPort(name), overlay.GetInputPort(name))
    diagram = builder.Build()
    diagram.set_name(f"drake_prosthesis[{config.name}]")
    return BuiltDiagram(diagram, plant, loggers, scene_graph, visualizer, gait, controller)
