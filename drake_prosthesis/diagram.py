"""``build_diagram(config)``: the paper's block diagram as a Drake Diagram.

    human controller ──u_r──► plant ◄──u_s── prosthesis controller
                                │ q
                                ▼
                      plant geometry ─► SceneGraph ─► Meshcat
    plant outputs (x, domain, F_f, λ_g, residuals, steps) ─► loggers

This first version wires the passive scenario, whose controllers apply zero
torque; the model-dependent controllers plug into the same two ports.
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

from drake_prosthesis.hybrid_plant import HumanProsthesisPlant
from drake_prosthesis.model_generation import model_path
from drake_prosthesis.params import load_model_params
from drake_prosthesis.planar_model import PlanarModel
from drake_prosthesis.scenarios import ScenarioConfig

LOGGED_PORTS = ("x", "domain", "steps", "F_f", "lambda_g", "constraint_residual")
GROUND_RGBA = np.array([0.55, 0.6, 0.55, 1.0])


@dc.dataclass
class BuiltDiagram:
    diagram: Diagram
    plant: HumanProsthesisPlant
    loggers: dict[str, VectorLogSink]
    scene_graph: SceneGraph
    visualizer: MeshcatVisualizer | None = None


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


def build_diagram(config: ScenarioConfig, meshcat: Meshcat | None = None) -> BuiltDiagram:
    """The whole scenario: plant, controllers, geometry, loggers (and Meshcat)."""
    builder = DiagramBuilder()
    params = load_model_params(config.params_file or None)
    urdf = model_path(params, "human_prosthesis", config.model_config)
    plant = builder.AddNamedSystem("plant", HumanProsthesisPlant(PlanarModel(urdf), config.plant))

    human = builder.AddNamedSystem(
        "human_controller", ConstantVectorSource(np.zeros(len(plant.human_actuators))))
    prosthesis = builder.AddNamedSystem(
        "prosthesis_controller", ConstantVectorSource(np.zeros(len(plant.prosthesis_actuators))))
    builder.Connect(human.get_output_port(), plant.GetInputPort("u_r"))
    builder.Connect(prosthesis.get_output_port(), plant.GetInputPort("u_s"))

    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    geometry = add_plant_geometry(builder, scene_graph, str(urdf))
    builder.Connect(plant.GetOutputPort("q"), geometry.get_input_port())

    loggers = {}
    for name in LOGGED_PORTS:
        loggers[name] = LogVectorOutput(plant.GetOutputPort(name), builder, config.log_period_s)
        loggers[name].set_name(f"log_{name}")

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(publish_period=1 / 60))
    diagram = builder.Build()
    diagram.set_name(f"drake_prosthesis[{config.name}]")
    return BuiltDiagram(diagram, plant, loggers, scene_graph, visualizer)
