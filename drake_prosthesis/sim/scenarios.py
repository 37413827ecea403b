"""Scenarios: a scenario is a typed config; the named ones are listed here.

A YAML file (``--config FILE``) overrides any field of the named scenario
it starts from; an unknown key or a bad value is a one-line UserError. The
prosthesis is one ``prosthesis:`` block (``ProsthesisConfig``) with one
``rate_hz``; the keys that used to sit elsewhere (``sensors``, ``hardware``,
``hardware.rate_hz``) are named with where they went.
"""


import dataclasses as dc
from pathlib import Path

from pydrake.common.yaml import yaml_load

from drake_prosthesis.common.config_io import (
    load_typed,
    read_config_text,
    require_positive,
    validate_tree,
)
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.ankle_pd import AnklePDConfig
from drake_prosthesis.control.human_controller import HumanControlConfig
from drake_prosthesis.control.prosthesis_controller import STANCE_LAWS, WHOLE_STRIDE_LAWS
from drake_prosthesis.control.reflected_inertia import ReflectedInertiaConfig
from drake_prosthesis.gait.gait_file import REPO_GAIT_DIR
from drake_prosthesis.hardware.faults import SENSOR_FAULTS, FaultConfig
from drake_prosthesis.hardware.hardware_config import HardwareConfig
from drake_prosthesis.models.model_error import ModelError
from drake_prosthesis.plant.contact_plant import ContactPlantConfig
from drake_prosthesis.plant.hybrid_plant import PlantConfig
from drake_prosthesis.prosthesis.config import ProsthesisConfig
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


#: ``integrator.scheme``: Drake's error-controlled schemes this project has used.
INTEGRATOR_SCHEMES = ("runge_kutta3", "radau3", "implicit_euler", "velocity_implicit_euler")


@dc.dataclass
class IntegratorConfig:
    """Error-controlled Runge-Kutta 3 with a cap on the step."""

    accuracy: float = 1e-5
    max_step_s: float = 2e-3
    #: Drake's integrator scheme (``runge_kutta3``; an implicit one, e.g. ``radau3``,
    #: for a stiff plant such as the compliant socket's damper on the socket link).
    scheme: str = "runge_kutta3"

    def validate(self, path: str) -> None:
        if self.scheme not in INTEGRATOR_SCHEMES:
            raise UserError(f"{path}scheme must be one of {', '.join(INTEGRATOR_SCHEMES)}, "
                            f"not '{self.scheme}'")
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
    #: The prosthesis: its laws, its one rate, its sensors and motor drive.
    prosthesis: ProsthesisConfig = dc.field(default_factory=ProsthesisConfig)
    human: HumanControlConfig = dc.field(default_factory=HumanControlConfig)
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
    #: The compliant-contact plant's settings (read when ``plant.kind: multibody-contact``).
    contact: ContactPlantConfig = dc.field(default_factory=ContactPlantConfig)
    initial: InitialPose = dc.field(default_factory=InitialPose)
    integrator: IntegratorConfig = dc.field(default_factory=IntegratorConfig)
    #: Stop after this many steps (impacts) or this much simulated time, whichever
    #: comes first; 0: no step limit (the run goes to ``max_sim_time_s`` or a fall).
    steps: int = 20
    max_sim_time_s: float = 10.0
    #: Period of the logs (s).
    log_period_s: float = 0.002
    #: Whether a fall is a failed run (exit code 1); the passive drop expects one.
    fall_is_failure: bool = True
    #: The true force sampled mid-tick for ``force_estimate_nrmse_tick_mean`` (an
    #: estimated-force law): "on", "off", or "auto", on up to 5 kHz (above, the extra
    #: integrator stop every tick doubles the cost; ``sim.diagram.force_truth_taps``).
    tick_mean_truth: str = "auto"

    def validate(self, path: str) -> None:
        if self.model_config not in ("sim", "full"):
            raise UserError(f"{path}model_config must be 'sim' or 'full'")
        if self.steps < 0:
            raise UserError(f"{path}steps must be >= 0, got {self.steps}")
        require_positive(path, "max_sim_time_s", self.max_sim_time_s)
        require_positive(path, "log_period_s", self.log_period_s)
        if self.tick_mean_truth not in ("auto", "on", "off"):
            raise UserError(f"{path}tick_mean_truth must be one of auto, on, off, not "
                            f"'{self.tick_mean_truth}'")
        sensor_faults = self.faults.of_kinds(SENSOR_FAULTS)
        if sensor_faults and self.prosthesis.sensors != "hardware":
            raise UserError(f"{path}faults: '{sensor_faults[0].kind}' is a hardware sensor "
                            "fault; it needs prosthesis.sensors: hardware")


def _passive() -> ScenarioConfig:
    """Released from a slightly crouched standing pose with zero torque: it falls."""
    return ScenarioConfig(
        name="passive", controller="zero-torque", steps=20, max_sim_time_s=5.0,
        fall_is_failure=False,
        initial=InitialPose(domain="ps", torso_pitch_deg=3.0, left_hip_deg=4.0,
                            left_knee_deg=8.0, right_hip_deg=2.0, prosthesis_knee_deg=4.0))


def _paper_sim() -> ScenarioConfig:
    """The paper's simulation (§IV): ideal sensors, 1 kHz, N = 1, FL swing, and a
    continuous human (the feedback-linearizing law acts continuously, as in the
    paper). The default controller is the estimated-force one that walks at
    1 kHz: id-clf-qp-fest-ri (its reflected inertia: the ``tracking`` form); the
    paper's own id-clf-qp-fest needs about 20 kHz (``experiments.rate_analysis``)."""
    return ScenarioConfig(
        name="paper-sim", controller="id-clf-qp-fest-ri", steps=20, max_sim_time_s=30.0,
        initial=InitialPose(from_gait=True), log_period_s=1e-3,
        human=HumanControlConfig(rate_hz=0.0),
        prosthesis=ProsthesisConfig(stance="id-clf-qp-fest-ri", rate_hz=1000.0, estimator_n=1,
                                    swing="feedback-linearization",
                                    reflected_inertia=ReflectedInertiaConfig(form="tracking")))


def _paper_hardware() -> ScenarioConfig:
    """The paper's experiment (§V): 200 Hz, N = 10, encoders, IMU, motor limits, PD swing.

    The joint velocity is the motion controller's (§V: each ELMO drive gives
    position and velocity feedback; ``velocity: drive`` at 1 kHz): with the
    200 Hz tick's own encoder difference, half a tick late, the gait slows
    step by step for every controller (docs/estimated_force.md). The human is
    held at 1 kHz (its default); the default controller is id-clf-qp-fest-ri
    with the human lumped at the socket in its mid-stance posture (the
    ``lumped`` form), which solves the QP on the ticks after an impact with
    the last stance's first residual (``prior: last-stance``). A model-based
    swing law (``swing: feedback-linearization | clf-qp``) holds its torque
    extrapolated to the middle of the 5 ms hold (``swing_hold: midpoint``,
    ``control.swing_hold``): held at the tick it strikes early and slows the gait."""
    config = _paper_sim()
    config.name = "paper-hardware"
    config.log_period_s = 2e-3
    config.human = HumanControlConfig()
    config.prosthesis = ProsthesisConfig(stance="id-clf-qp-fest-ri", rate_hz=200.0,
                                         estimator_n=10, swing="pd",
                                         swing_force="none", sensors="hardware",
                                         swing_hold="midpoint",
                                         hardware=HardwareConfig(velocity="drive"),
                                         reflected_inertia=ReflectedInertiaConfig(
                                             form="lumped", prior="last-stance"))
    return config


def _paper_hardware_ankle() -> ScenarioConfig:
    """The paper's hardware (§V) with its knee-ankle prosthesis (issue 18): the full
    model (η = 12, ankles actuated), both stance feet flat (``plant.foot: flat``; the
    plant's reference KKT path), the knee-ankle gait (``models/gait/knee_ankle.yaml``),
    the prosthesis ankle under the varying-set-point PD (§IV; its set points those that
    reproduce the gait's ankle torque on the orbit, ``knee_ankle_ankle_pd.yaml``, written
    with the gait by ``gait_design.ankle_gait``), the knee's stance law on the
    prosthesis's flat-foot model with its base from the knee and ankle encoders (§IV:
    "assuming the foot is flat on the ground"), and the human's left ankle actuated by
    the human controller (tracked in swing, a PD about its curve in its stance)."""
    config = _paper_hardware()
    config.name = "paper-hardware-ankle"
    config.model_config = "full"
    config.gait_file = str(REPO_GAIT_DIR / "knee_ankle.yaml")
    config.plant.foot = "flat"
    config.prosthesis.foot = "flat"
    config.prosthesis.ankle = "pd"
    pd_file = REPO_GAIT_DIR / "knee_ankle_ankle_pd.yaml"
    if not pd_file.exists():
        raise UserError(f"{pd_file} not found: make it with `python -m "
                        "drake_prosthesis.gait_design.ankle_gait`")
    config.prosthesis.ankle_pd = load_typed(AnklePDConfig, filename=pd_file)
    config.prosthesis.hardware.base_pitch_from = "flat-foot"
    return config


SCENARIOS = {"passive": _passive, "paper-sim": _paper_sim, "paper-hardware": _paper_hardware}
#: Built, not yet offered: paper-hardware-ankle needs its gait, which has not been solved
#: (docs/knee_ankle.md). It joins ``SCENARIOS`` once the gait's files are in models/gait/.
PENDING_SCENARIOS = {"paper-hardware-ankle": _paper_hardware_ankle}
if all((REPO_GAIT_DIR / f).exists() for f in ("knee_ankle.yaml", "knee_ankle_ankle_pd.yaml")):
    SCENARIOS.update(PENDING_SCENARIOS)
CONTROLLERS = {"passive": ("zero-torque",), "paper-sim": STANCE_LAWS,
               "paper-hardware": ("pd", "id-clf-qp", "id-clf-qp-fest", "id-clf-qp-fest-ri",
                                  "id-clf-qp-mo", "id-clf-qp-mo-ri", "id-clf-qp-lc",
                                  "id-clf-qp-lc-x", "impedance"),
               "paper-hardware-ankle": ("pd", "id-clf-qp", "id-clf-qp-fest",
                                        "id-clf-qp-fest-ri")}


def scenario_names() -> list[str]:
    return sorted(SCENARIOS)


def load_scenario(name: str, config_file: Path | str | None = None,
                  controller: str | None = None, steps: int | None = None) -> ScenarioConfig:
    """The named scenario, overridden by a YAML file and by CLI flags."""
    if name not in SCENARIOS and name not in PENDING_SCENARIOS:
        raise UserError(f"unknown scenario '{name}' (valid: {', '.join(scenario_names())})")
    config = SCENARIOS.get(name, PENDING_SCENARIOS.get(name))()  # pending: names what is missing
    if config_file:
        text = read_config_text(config_file)
        check_moved_keys(text, str(config_file))
        config = load_typed(ScenarioConfig, data=text, defaults=config, source=str(config_file))
    if controller is not None:
        config.controller = controller
    if config.controller in STANCE_LAWS:
        config.prosthesis.stance = config.controller
    if config.controller in WHOLE_STRIDE_LAWS:  # the clinic's FSM: the swing law too
        config.prosthesis.swing = config.controller
    if steps is not None:
        config.steps = steps
    valid = CONTROLLERS.get(config.name, CONTROLLERS[name])
    if config.controller not in valid:
        raise UserError(f"unknown controller '{config.controller}' for scenario "
                        f"'{config.name}' (valid: {', '.join(valid)})")
    validate_tree(config)
    return config


#: Keys of a scenario file that have moved: old dotted path → where it is now.
MOVED_KEYS = {
    "hardware.rate_hz": "the prosthesis has one rate for its sensors, estimator, controller "
                        "and motor drive: write it as 'prosthesis.rate_hz'",
    "prosthesis.hardware.rate_hz": "the prosthesis has one rate: write it as "
                                   "'prosthesis.rate_hz'",
    "sensors": "it is part of the prosthesis now: write it as 'prosthesis.sensors'",
    "hardware": "it is part of the prosthesis now: write it as 'prosthesis.hardware'",
}


def check_moved_keys(text: str, source: str) -> None:
    """A one-line UserError for a key of ``MOVED_KEYS`` in a scenario file's ``text``."""
    try:
        raw = yaml_load(data=text)
    except Exception:  # noqa: BLE001 - unreadable or bad YAML: load_typed names it
        return
    for key, hint in MOVED_KEYS.items():
        node = raw
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is not None:
            raise UserError(f"{source}: '{key}' has moved: {hint}")
