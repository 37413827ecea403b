"""The ``Prosthesis`` sub-Diagram: what the paper's Fig. 2 draws as the prosthesis.

    plant x, domain ──► sensors ──x̄, domain, τ──► force estimator (eq. 10-12)
                          │                             │ 𝓕^avg
                          └──────────► prosthesis controller ◄── F_f (oracle only)
                                       (ID-CLF-QP eq. 8-9 / PD; swing law)
                                               │ u_command
                                               ▼
                                         motor drive (hardware) ──► u_s

Its input ports are what the prosthesis touches: the plant's state ``x``
and ``domain``, which only its sensors read (ideal sensors: the exact
subsystem state; hardware: encoders, IMU, foot switch), and — only when the
controller's ``force_source`` is "oracle" — the exact ``F_f``. Its output
``u_s`` is the torque at the joints. Every part ticks at the one
``ProsthesisConfig.rate_hz``. The controller's ticks (``u_command``,
``Jh_T_lambda``, ``F_used``, ``diagnostics``) are exported for the loggers.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

from drake_prosthesis.control.prosthesis_controller import ProsthesisController
from drake_prosthesis.estimation.force_estimator import ForceEstimator
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.hardware.faults import FaultConfig
from drake_prosthesis.hardware.hardware_sensors import HardwareSensors
from drake_prosthesis.hardware.ideal_sensors import IdealSensors
from drake_prosthesis.hardware.motor import MotorDrive, torque_limits
from drake_prosthesis.models.params import ProsthesisParams
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem
from drake_prosthesis.prosthesis.config import ProsthesisConfig
from drake_prosthesis.prosthesis.protocol import ControllerFactory, check_controller

#: The controller's outputs the Prosthesis exports (its ``u_s`` as ``u_command``).
TICK_OUTPUTS = {"u_command": "u_s", "Jh_T_lambda": "Jh_T_lambda", "F_used": "F_used",
                "diagnostics": "diagnostics"}


class Prosthesis(Diagram):
    """Inputs ``x``, ``domain`` (and ``F_f`` for an "oracle" controller); outputs
    ``u_s`` and the controller's ticks (``TICK_OUTPUTS``).

    ``full_urdf``/``sub_urdf``: the full model the sensors read the plant's
    state with, and the prosthesis model (eq. 4-5) of which every part gets a
    ``PlanarModel`` of its own. ``controller_factory`` (default
    ``ProsthesisController``): see ``prosthesis.protocol``.
    """

    def __init__(self, full_urdf: Path | str, sub_urdf: Path | str, gait: Gait,
                 params: ProsthesisParams, config: ProsthesisConfig,
                 faults: FaultConfig | None = None,
                 controller_factory: ControllerFactory | None = None):
        super().__init__()
        self.config, self.faults = config, faults or FaultConfig()
        self.full_urdf, self.sub_urdf = full_urdf, sub_urdf
        builder = DiagramBuilder()
        self.sensors = builder.AddNamedSystem("sensors", self._sensors(gait, params))
        self.estimator = builder.AddNamedSystem("force_estimator", ForceEstimator(
            self._sub(), config.period_s, config.estimator_n))
        self.controller = builder.AddNamedSystem("prosthesis_controller", self._controller(
            gait, params, controller_factory))
        self.motor = None
        if config.sensors == "hardware":
            self.motor = builder.AddNamedSystem("motor_drive", MotorDrive(
                self._sub(), params, config.hardware, config.period_s))
        self.force_source = self.controller.force_source
        self._wire(builder)
        builder.BuildInto(self)
        self.set_name("prosthesis")

    def _sub(self) -> PlanarModel:
        """A prosthesis model of its own for one part."""
        return PlanarModel(self.sub_urdf)

    def _sensors(self, gait: Gait, params: ProsthesisParams) -> LeafSystem:
        full = PlanarModel(self.full_urdf)
        if self.config.sensors == "hardware":
            return HardwareSensors(full, self._sub(), gait, self.config.hardware, params,
                                   self.config.period_s, self.faults)
        return IdealSensors(full, self._sub(), gait)

    def _controller(self, gait: Gait, params: ProsthesisParams,
                    factory: ControllerFactory | None) -> LeafSystem:
        sub = self._sub()
        args = (ProsthesisSubsystem(sub), gait, torque_limits(params, sub.actuator_names()),
                self.config)
        controller = (factory(*args) if factory is not None
                      else ProsthesisController(*args, faults=self.faults))
        check_controller(controller)
        return controller

    def _wire(self, builder: DiagramBuilder) -> None:
        """sensors → estimator → controller (→ motor drive); the ports exported."""
        sensors, estimator, controller = self.sensors, self.estimator, self.controller
        connect = builder.Connect
        for port in ("x", "domain"):
            builder.ExportInput(sensors.GetInputPort(port), port)
        for port in ("x_bar", "domain"):
            connect(sensors.GetOutputPort(port), estimator.GetInputPort(port))
            connect(sensors.GetOutputPort(port), controller.GetInputPort(port))
        connect(sensors.GetOutputPort("swing_phase"), controller.GetInputPort("swing_phase"))
        connect(estimator.GetOutputPort("F_hat"), controller.GetInputPort("F_hat"))
        connect(controller.GetOutputPort("u_s"), estimator.GetInputPort("u_s"))
        connect(controller.GetOutputPort("Jh_T_lambda"), estimator.GetInputPort("Jh_T_lambda"))
        if self.force_source == "oracle":
            builder.ExportInput(controller.GetInputPort("F_f"), "F_f")
        applied = controller.GetOutputPort("u_s")
        if self.motor is not None:
            connect(applied, self.motor.GetInputPort("u_command"))
            applied = self.motor.GetOutputPort("u_s")
        builder.ExportOutput(applied, "u_s")
        for name, port in TICK_OUTPUTS.items():
            builder.ExportOutput(controller.GetOutputPort(port), name)
