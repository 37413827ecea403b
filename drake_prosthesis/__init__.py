"""drake_prosthesis: Gehlhar & Ames's model-dependent prosthesis control on Drake.

What a script needs, from one place::

    import drake_prosthesis as dp

    config = dp.load_scenario("paper-sim", controller="id-clf-qp-ff", steps=2)
    result = dp.simulate(config)                     # summary and logs
    built = dp.build_diagram(config)                 # the Drake Diagram (Fig. 2)
    result = dp.simulate(config, prosthesis_controller_factory=MyController)

A prosthesis controller of your own implements ``ProsthesisControllerProtocol``
(its ports, its rate and the force it needs: ``drake_prosthesis.prosthesis.protocol``).
"""

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.report import format_summary
from drake_prosthesis.control.human_controller import HumanControlConfig
from drake_prosthesis.control.prosthesis_controller import (
    FORCE_SOURCES,
    Diagnostics,
    ProsthesisControlConfig,
    ProsthesisController,
    diagnostic,
    diagnostics_fields,
)
from drake_prosthesis.hardware.faults import Fault, FaultConfig
from drake_prosthesis.hardware.hardware_config import HardwareConfig
from drake_prosthesis.plant.hybrid_plant import PNS, PS, PlantConfig
from drake_prosthesis.prosthesis.config import ProsthesisConfig
from drake_prosthesis.prosthesis.prosthesis import Prosthesis
from drake_prosthesis.prosthesis.protocol import ControllerFactory, ProsthesisControllerProtocol
from drake_prosthesis.sim.diagram import BuiltDiagram, build_diagram
from drake_prosthesis.sim.disturbance import PushConfig
from drake_prosthesis.sim.scenarios import ScenarioConfig, load_scenario, scenario_names
from drake_prosthesis.sim.simulation import SimulationResult, simulate

__all__ = [
    "FORCE_SOURCES", "PNS", "PS", "BuiltDiagram", "ControllerFactory", "Diagnostics", "Fault",
    "FaultConfig", "HardwareConfig", "HumanControlConfig", "PlantConfig", "Prosthesis",
    "ProsthesisConfig", "ProsthesisControlConfig", "ProsthesisController",
    "ProsthesisControllerProtocol", "PushConfig", "ScenarioConfig", "SimulationResult",
    "UserError", "build_diagram", "diagnostic", "diagnostics_fields", "format_summary",
    "load_scenario", "scenario_names", "simulate",
]
