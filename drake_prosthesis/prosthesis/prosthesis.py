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
controller's ``force_source`` is "oracle" — the exact ``F_f`` (and, for a
controller with that input, ``id-clf-qp-ffx``, ``F_f_affine``: F_f as a
function of u_s). Its output
``u_s`` is the torque at the joints. Every part ticks at the one
``ProsthesisConfig.rate_hz``. The controller's ticks (``u_command``,
``Jh_T_lambda``, ``F_used``, ``F_socket`` where it has one, ``diagnostics``)
are exported for the loggers.

For ``id-clf-qp-fest-ri`` (beyond the paper) the controller's stance QP and
the estimator share a model of their own: the prosthesis with the human's
inertia reflected at the socket (``control.reflected_inertia``), built from
``human_urdf``, the nominal full model of the subject (height and weight);
the estimator also evaluates eq. 11 on the prosthesis alone, for the
physical socket force it reports (``net_force``).

The force source behind the controller's ``F_hat`` is the stance law's
(``FORCE_ESTIMATORS``; beyond the paper): eq. 10-12, the generalized-momentum
observer (``-mo``), or a socket load cell (``-lc``: the ``load_cell`` sensor
reading the true F_f at the ``socket_wrench`` input, its reading turned into
eq. 4's term by ``LoadCellForce``; for ``-lc-x`` also its answer to the torque,
``F_per_u``, from the human's reflected inertia). Each is the ``force_estimator`` system.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

from drake_prosthesis.control.prosthesis_controller import (
    AFFINE_SOURCE_LAWS,
    FORCE_ESTIMATORS,
    REFLECTED_LAWS,
    ProsthesisController,
)
from drake_prosthesis.control.reflected_inertia import ReflectedHumanModel
from drake_prosthesis.estimation.force_estimator import ForceEstimator
from drake_prosthesis.estimation.force_source import ForceSource
from drake_prosthesis.estimation.load_cell_force import LoadCellForce
from drake_prosthesis.estimation.momentum_observer import MomentumObserver
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.hardware.faults import FaultConfig
from drake_prosthesis.hardware.hardware_sensors import HardwareSensors
from drake_prosthesis.hardware.ideal_sensors import IdealSensors
from drake_prosthesis.hardware.imu import SocketImu
from drake_prosthesis.hardware.imu_filter import ImuFilter
from drake_prosthesis.hardware.load_cell import LoadCell
from drake_prosthesis.hardware.motor import MotorDrive, torque_limits
from drake_prosthesis.models.params import ProsthesisParams
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem
from drake_prosthesis.prosthesis.config import ProsthesisConfig
from drake_prosthesis.prosthesis.protocol import ControllerFactory, check_controller

#: The controller's outputs the Prosthesis exports (its ``u_s`` as ``u_command``).
TICK_OUTPUTS = {"u_command": "u_s", "Jh_T_lambda": "Jh_T_lambda", "F_used": "F_used",
                "diagnostics": "diagnostics"}
#: Exported when the controller has it: the physical socket force it assumed.
OPTIONAL_TICK_OUTPUTS = {"F_socket": "F_socket"}
#: The Prosthesis's input of the true socket wrench, which only a load cell reads.
SOCKET_WRENCH = "socket_wrench"


class Prosthesis(Diagram):
    """Inputs ``x``, ``domain`` (and ``F_f`` for an "oracle" controller); outputs
    ``u_s`` and the controller's ticks (``TICK_OUTPUTS``).

    ``full_urdf``/``sub_urdf``: the full model the sensors read the plant's
    state with, and the prosthesis model (eq. 4-5) of which every part gets a
    ``PlanarModel`` of its own, but for the models the controller and the force
    estimator share (``_stance_model``, ``_controller_model``). ``controller_factory`` (default
    ``ProsthesisController``): see ``prosthesis.protocol``. ``human_urdf``
    (default ``full_urdf``): the nominal full model -fest-ri's reflected
    inertia is computed from.
    """

    def __init__(self, full_urdf: Path | str, sub_urdf: Path | str, gait: Gait,
                 params: ProsthesisParams, config: ProsthesisConfig,
                 faults: FaultConfig | None = None,
                 controller_factory: ControllerFactory | None = None,
                 human_urdf: Path | str | None = None):
        super().__init__()
        self.config, self.faults = config, faults or FaultConfig()
        self.full_urdf, self.sub_urdf = full_urdf, sub_urdf
        self.human_urdf = human_urdf or full_urdf
        self.reflected = config.stance in REFLECTED_LAWS
        self.source = FORCE_ESTIMATORS.get(config.stance, "eq12")
        self._stance: PlanarModel | None = None
        self._controller_sub: PlanarModel | None = None
        builder = DiagramBuilder()
        self.sensors = builder.AddNamedSystem("sensors", self._sensors(gait, params))
        self.imu = self.imu_filter = None
        if config.sensors == "hardware" and config.hardware.imu.enabled:
            self._add_imu(builder)
        self.load_cell = (builder.AddNamedSystem("load_cell", LoadCell(config.load_cell))
                          if self.source == "load-cell" else None)
        self.estimator = builder.AddNamedSystem("force_estimator", self._estimator(gait))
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

    def _estimator(self, gait: Gait) -> ForceSource:
        """The stance law's force source (``FORCE_ESTIMATORS``): eq. 10-12, the
        momentum observer or the load cell's reading, on the stance model.

        Encoder velocities are position differences: the first after an impact
        straddles it, so the estimator and the observer let one more sample of a
        domain pass."""
        socket = self._controller_model() if self.reflected else None
        settle = 1 if self.config.sensors == "hardware" else 0
        model, period = self._stance_model(gait), self.config.period_s
        if self.source == "momentum-observer":
            return MomentumObserver(model, period, self.config.momentum_observer.cutoff_hz,
                                    socket, settle_samples=settle)
        if self.source == "load-cell":
            if self.config.stance not in AFFINE_SOURCE_LAWS:
                return LoadCellForce(self._sub())
            # -lc-x: with the human's reflected-inertia model (its Ĝ)
            return LoadCellForce(self._sub(), self._reflected_model(gait), period,
                                 LoadCell(self.config.load_cell).step_deficit(period))
        return ForceEstimator(model, period, self.config.estimator_n, socket,
                              settle_samples=settle)

    def _sub(self) -> PlanarModel:
        """A prosthesis model of its own for one part."""
        return PlanarModel(self.sub_urdf)

    def _controller_model(self) -> PlanarModel:
        """The controller's prosthesis model (its swing law, and its stance QP but for
        -fest-ri), shared with -fest-ri's estimator as its socket model: eq. 11 there at
        x̄_{k−1} reuses what the controller computed at the last tick (``_stance_model``)."""
        if self._controller_sub is None:
            self._controller_sub = self._sub()
        return self._controller_sub

    def _stance_model(self, gait: Gait) -> PlanarModel:
        """The stance QP's and the estimator's model: the prosthesis alone, or for
        -fest-ri the prosthesis with the human's reflected inertia.

        One model for both: the estimator's eq. 11 at tick k asks for D̄(q̄_{k−1}) and
        H̄(x̄_{k−1}), which the QP computed at tick k−1 from the same x̄; the model keeps
        what it computed at its last state (``PlanarModel.memoized``: exact, per state),
        so the residual reuses it instead of setting the state again and asking Drake
        (or, for -fest-ri, the reflected-inertia map) a second time."""
        if self._stance is None:
            self._stance = (self._reflected_model(gait) if self.reflected
                            else self._controller_model())
        return self._stance

    def _reflected_model(self, gait: Gait) -> ReflectedHumanModel:
        """A prosthesis model of its own with the human's inertia reflected at the socket
        (``control.reflected_inertia``), from the nominal human model."""
        return ReflectedHumanModel(self.sub_urdf, PlanarModel(self.human_urdf),
                                   gait.domain("ps"), self.config.reflected_inertia)

    def _sensors(self, gait: Gait, params: ProsthesisParams) -> LeafSystem:
        full = PlanarModel(self.full_urdf)
        if self.config.sensors == "hardware":
            return HardwareSensors(full, self._sub(), gait, self.config.hardware, params,
                                   self.config.period_s, self.faults)
        return IdealSensors(full, self._sub(), gait)

    def _add_imu(self, builder: DiagramBuilder) -> None:
        """The socket IMU and its filter (beyond the paper): the filter's x̄ replaces
        the sensors' for every consumer (``hardware.imu_filter``)."""
        imu_config = self.config.hardware.imu
        ratio = imu_config.samples_per_tick(self.config.period_s)
        period = self.config.period_s / ratio
        self.imu = builder.AddNamedSystem("imu", SocketImu(PlanarModel(self.full_urdf),
                                                           imu_config, period))
        joints = self.sensors.joints
        self.imu_filter = builder.AddNamedSystem("imu_filter", ImuFilter(
            self._sub(), joints, imu_config, period, ratio))
        for port in ("gyro", "accel"):
            builder.Connect(self.imu.GetOutputPort(port), self.imu_filter.GetInputPort(port))
        builder.Connect(self.sensors.GetOutputPort("x_bar"),
                        self.imu_filter.GetInputPort("x_bar_encoders"))
        builder.Connect(self.sensors.GetOutputPort("domain"),
                        self.imu_filter.GetInputPort("domain"))

    def _controller(self, gait: Gait, params: ProsthesisParams,
                    factory: ControllerFactory | None) -> LeafSystem:
        sub = self._controller_model()
        foot = self.config.foot   # its model of its stance foot: point or flat
        args = (ProsthesisSubsystem(sub, foot), gait,
                torque_limits(params, sub.actuator_names()), self.config)
        controller = (factory(*args) if factory is not None
                      else ProsthesisController(*args, faults=self.faults, stance_subsystem=(
                          ProsthesisSubsystem(self._stance_model(gait), foot) if self.reflected
                          else None)))
        check_controller(controller)
        return controller

    def _wire(self, builder: DiagramBuilder) -> None:
        """sensors → estimator → controller (→ motor drive); the ports exported."""
        sensors, estimator, controller = self.sensors, self.estimator, self.controller
        connect = builder.Connect
        for port in ("x", "domain"):
            builder.ExportInput(sensors.GetInputPort(port), port)
        if self.imu is not None:
            builder.ConnectInput("x", self.imu.GetInputPort("x"))
        x_bar = (self.imu_filter or sensors).GetOutputPort("x_bar")
        for source in (x_bar, sensors.GetOutputPort("domain")):
            name = source.get_name()
            connect(source, estimator.GetInputPort(name))
            connect(source, controller.GetInputPort(name))
        connect(sensors.GetOutputPort("swing_phase"), controller.GetInputPort("swing_phase"))
        connect(estimator.GetOutputPort("F_hat"), controller.GetInputPort("F_hat"))
        for source, sink in (("net_force", "net_force"), ("count", "estimate_count"),
                             ("F_per_u", "F_per_u")):
            if controller.HasInputPort(sink):
                connect(estimator.GetOutputPort(source), controller.GetInputPort(sink))
        connect(controller.GetOutputPort("u_s"), estimator.GetInputPort("u_s"))
        connect(controller.GetOutputPort("Jh_T_lambda"), estimator.GetInputPort("Jh_T_lambda"))
        if self.force_source == "oracle":
            builder.ExportInput(controller.GetInputPort("F_f"), "F_f")
        if self.load_cell is not None:
            builder.ExportInput(self.load_cell.GetInputPort("F_f"), SOCKET_WRENCH)
            for port in ("F_measured", "samples"):
                connect(self.load_cell.GetOutputPort(port), estimator.GetInputPort(port))
        if controller.HasInputPort("F_f_affine"):   # -ffx: F_f as a function of u_s
            builder.ExportInput(controller.GetInputPort("F_f_affine"), "F_f_affine")
        applied = controller.GetOutputPort("u_s")
        if self.motor is not None:
            connect(applied, self.motor.GetInputPort("u_command"))
            applied = self.motor.GetOutputPort("u_s")
        builder.ExportOutput(applied, "u_s")
        for name, port in TICK_OUTPUTS.items():
            builder.ExportOutput(controller.GetOutputPort(port), name)
        for name, port in OPTIONAL_TICK_OUTPUTS.items():
            if controller.HasOutputPort(port):
                builder.ExportOutput(controller.GetOutputPort(port), name)
        if controller.HasInputPort("base_acceleration"):   # swing_force: imu
            connect(self.imu_filter.GetOutputPort("base_acceleration"),
                    controller.GetInputPort("base_acceleration"))
        if self.imu is not None:  # the state it saw, the filter and the truth, for logs
            builder.ExportOutput(x_bar, "x_bar")
            builder.ExportOutput(self.imu_filter.GetOutputPort("estimate"), "imu_estimate")
            builder.ExportOutput(self.imu.GetOutputPort("truth"), "imu_truth")
