"""Scenarios: a scenario is a typed config; the named ones are listed here.

A YAML file (``--config FILE``) overrides any field of the named scenario
it starts from; an unknown key or a bad value is a one-line UserError.
"""


import dataclasses as dc
from pathlib import Path

from drake_prosthesis.common.config_io import load_typed, require_positive
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.human_controller import HumanControlConfig
from drake_prosthesis.control.prosthesis_controller import STANCE_LAWS, ProsthesisControlConfig
from drake_prosthesis.hardware.faults import SENSOR_FAULTS, FaultConfig
from drake_prosthesis.hardware.hardware_config import HardwareConfig
from drake_prosthesis.models.model_error import ModelError
from drake_prosthesis.plant.hybrid_plant import PlantConfig
from drake_prosthesis.sim.disturbance import PushConfig


@dc.dataclass
class InitialPose:
    """The starting pose, in degrees (flexion positive), stance foot at the origin.

    With ``from_gait`` the walk starts on the gait's periodic orbit instead:
    the post-impact state at the start of ps.
    """

    from_gait: bool = False
    domain: str = "ps"
    torso_pitch_deg: float = 0.0
    left_hip_deg: float = 0.0
    left_knee_deg: float = 0.0
    right_hip_deg: float = 0.0
    prosthesis_knee_deg: float = 0.0

    def validate(self, path: str) -> None:
        if self.domain not in ("ps", "pns"):
            raise UserError(f"{path}domain must be 'ps' or 'pns', got '{self.domain}'")


@dc.dataclass
class IntegratorConfig:
    """Error-controlled Runge-Kutta 3 with a cap on the step."""

    accuracy: float = 1e-5
    max_step_s: float = 2e-3

    def validate(self, path: str) -> None:
        require_positive(path, "accuracy", self.accuracy)
        require_positive(path, "max_step_s", self.max_step_s)


@dc.dataclass
class ScenarioConfig:
    name: str = "passive"
    #: "zero-torque", or the prosthesis's stance law (pd, id-clf-qp, id-clf-qp-ff,
    #: id-clf-qp-fest), which also switches on the human controller.
    controller: str = "zero-torque"
    #: Gait file ("" = models/gait/default.yaml).
    gait_file: str = ""
    prosthesis: ProsthesisControlConfig = dc.field(default_factory=ProsthesisControlConfig)
    human: HumanControlConfig = dc.field(default_factory=HumanControlConfig)
    #: "ideal" (the paper's simulation) or "hardware" (encoders, IMU, foot
    #: switch, motor drive: the paper's experiment, §V).
    sensors: str = "ideal"
    hardware: HardwareConfig = dc.field(default_factory=HardwareConfig)
    #: Model parameter file ("" = the defaults, models/params/default.yaml).
    params_file: str = ""
    #: The true plant against the nominal model the prosthesis controller is
    #: given (model-error studies); 1.0 everywhere = no model error.
    model_error: ModelError = dc.field(default_factory=ModelError)
    #: Faults injected into the sensors and the controller (``faults``).
    faults: FaultConfig = dc.field(default_factory=FaultConfig)
    #: A push on the torso in mid-stance (force 0 = none).
    push: PushConfig = dc.field(default_factory=PushConfig)
    #: Model configuration: "sim" (ankles locked, point feet) or "full".
    model_config: str = "sim"
    plant: PlantConfig = dc.field(default_factory=PlantConfig)
    initial: InitialPose = dc.field(default_factory=InitialPose)
    integrator: IntegratorConfig = dc.field(default_factory=IntegratorConfig)
    #: Stop after this many steps (impacts) or this much simulated time.
    steps: int = 20
    max_sim_time_s: float = 10.0
    #: Period of the logs (s).
    log_period_s: float = 0.002
    #: Whether a fall is a failed run (exit code 1); the passive drop expects one.
    fall_is_failure: bool = True

    def validate(self, path: str) -> None:
        if self.sensors not in ("ideal", "hardware"):
            raise UserError(f"{path}sensors must be 'ideal' or 'hardware', got '{self.sensors}'")
        if self.model_config not in ("sim", "full"):
            raise UserError(f"{path}model_config must be 'sim' or 'full'")
        if self.steps < 0:
            raise UserError(f"{path}steps must be >= 0, got {self.steps}")
        require_positive(path, "max_sim_time_s", self.max_sim_time_s)
        require_positive(path, "log_period_s", self.log_period_s)
        sensor_faults = self.faults.of_kinds(SENSOR_FAULTS)
        if sensor_faults and self.sensors != "hardware":
            raise UserError(f"{path}faults: '{sensor_faults[0].kind}' is a hardware sensor "
                            "fault; it needs sensors: hardware")


def _passive() -> ScenarioConfig:
    """Released from a slightly crouched standing pose with zero torque: it falls."""
    return ScenarioConfig(
        name="passive", controller="zero-torque", steps=20, max_sim_time_s=5.0,
        fall_is_failure=False,
        initial=InitialPose(domain="ps", torso_pitch_deg=3.0, left_hip_deg=4.0,
                            left_knee_deg=8.0, right_hip_deg=2.0, prosthesis_knee_deg=4.0))


def _paper_sim() -> ScenarioConfig:
    """The paper's simulation (§IV): ideal sensors, 1 kHz, N = 1, FL swing."""
    return ScenarioConfig(
        name="paper-sim", controller="id-clf-qp-fest", steps=20, max_sim_time_s=30.0,
        initial=InitialPose(from_gait=True), log_period_s=1e-3,
        prosthesis=ProsthesisControlConfig(rate_hz=1000.0, estimator_n=1,
                                           swing="feedback-linearization"))


def _paper_hardware() -> ScenarioConfig:
    """The paper's experiment (§V): 200 Hz, N = 10, encoders, IMU, motor limits, PD swing."""
    config = _paper_sim()
    config.name = "paper-hardware"
    config.sensors = "hardware"
    config.hardware = HardwareConfig(rate_hz=200.0)
    config.log_period_s = 2e-3
    config.prosthesis = ProsthesisControlConfig(rate_hz=200.0, estimator_n=10, swing="pd",
                                                swing_force="none")
    return config


SCENARIOS = {"passive": _passive, "paper-sim": _paper_sim, "paper-hardware": _paper_hardware}
CONTROLLERS = {"passive": ("zero-torque",), "paper-sim": STANCE_LAWS,
               "paper-hardware": ("pd", "id-clf-qp", "id-clf-qp-fest", "id-clf-qp-fest-ri")}


def scenario_names() -> list[str]:
    return sorted(SCENARIOS)


def load_scenario(name: str, config_file: Path | str | None = None,
                  controller: str | None = None, steps: int | None = None) -> ScenarioConfig:
    """The named scenario, overridden by a YAML file and by CLI flags."""
    if name not in SCENARIOS:
        raise UserError(f"unknown scenario '{name}' (valid: {', '.join(scenario_names())})")
    config = SCENARIOS[name]()
    if config_file:
        config = load_typed(ScenarioConfig, filename=config_file, defaults=config)
    if controller is not None:
        config.controller = controller
    if config.controller in STANCE_LAWS:
        config.prosthesis.stance = config.controller
    if steps is not None:
        config.steps = steps
    valid = CONTROLLERS.get(config.name, CONTROLLERS[name])
    if config.controller not in valid:
        raise UserError(f"unknown controller '{config.controller}' for scenario "
                        f"'{config.name}' (valid: {', '.join(valid)})")
    from drake_prosthesis.common.config_io import validate_tree
    validate_tree(config)
    return config
