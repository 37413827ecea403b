"""Model parameters: the subject (from height and weight) and the AMPRO3 prosthesis.

AMPRO3's link masses and lengths are not published; the prosthesis values here
are ESTIMATES (a prosthesis of about 4-5 kg with its shank matched to the
subject), marked as such in every parameter file. What is published (paper
§V-A): MOOG BN23 motors of about 1 Nm peak through reductions of 120 (knee)
and 175 (ankle).
"""


import dataclasses as dc
from pathlib import Path

from drake_prosthesis.common.config_io import load_typed, require_positive
from drake_prosthesis.common.errors import UserError


@dc.dataclass
class SubjectParams:
    """The human: Winter's fractions scale these two numbers (paper ref. HumanParam)."""

    height_m: float = 1.75
    mass_kg: float = 75.0
    #: The paper's tester is able-bodied in a bent-knee (iWalk) adapter: the
    #: right shank and foot fold up under the thigh and ride with it. False
    #: models a transfemoral amputee whose residual limb ends at the socket.
    right_shank_foot_folded_into_thigh: bool = True

    def validate(self, path: str) -> None:
        require_positive(path, "height_m", self.height_m)
        require_positive(path, "mass_kg", self.mass_kg)
        if not 1.0 <= self.height_m <= 2.5:
            raise UserError(f"{path}height_m = {self.height_m} is outside 1.0-2.5 m")


@dc.dataclass
class ProsthesisParams:
    """AMPRO3 (paper §V-A). Masses and CoM fractions are ESTIMATES."""

    estimates_note: str = (
        "AMPRO3 link masses, CoM locations and inertias are not published: "
        "these are estimates")
    #: Socket (interface) location along the human right thigh, fraction of its length.
    socket_fraction_of_thigh: float = 0.5
    thigh_mass_kg: float = 1.1      # estimate: adapter, pylon, knee motor housing
    shank_mass_kg: float = 2.5      # estimate: ankle motor, gearbox, ELMO, battery
    foot_mass_kg: float = 0.6       # estimate
    shank_com_fraction: float = 0.35  # estimate: from the knee
    radius_of_gyration_fraction: float = 0.3  # estimate: of each link's length
    knee_reduction: float = 120.0   # published
    ankle_reduction: float = 175.0  # published
    motor_peak_torque_nm: float = 1.0  # published (about 1 Nm)

    def validate(self, path: str) -> None:
        for name in ("thigh_mass_kg", "shank_mass_kg", "foot_mass_kg", "knee_reduction",
                     "ankle_reduction", "motor_peak_torque_nm", "radius_of_gyration_fraction"):
            require_positive(path, name, getattr(self, name))
        for name in ("socket_fraction_of_thigh", "shank_com_fraction"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise UserError(f"{path}{name} must lie strictly between 0 and 1, got {value}")

    @property
    def mass_kg(self) -> float:
        return self.thigh_mass_kg + self.shank_mass_kg + self.foot_mass_kg

    @property
    def knee_torque_limit(self) -> float:
        return self.motor_peak_torque_nm * self.knee_reduction

    @property
    def ankle_torque_limit(self) -> float:
        return self.motor_peak_torque_nm * self.ankle_reduction


@dc.dataclass
class ModelParams:
    """Everything the generated models are made from."""

    subject: SubjectParams = dc.field(default_factory=SubjectParams)
    prosthesis: ProsthesisParams = dc.field(default_factory=ProsthesisParams)
    #: Human joint torque limit for the URDF actuators (Nm); generous, for the
    #: human controller, which stands for an unknown human.
    human_torque_limit_nm: float = 400.0

    def validate(self, path: str) -> None:
        require_positive(path, "human_torque_limit_nm", self.human_torque_limit_nm)


DEFAULT_PARAMS_FILE = Path(__file__).resolve().parents[2] / "models" / "params" / "default.yaml"


def load_model_params(path: Path | str | None = None) -> ModelParams:
    """Loads a parameter file (default: models/params/default.yaml); unknown keys
    and non-positive values are UserErrors."""
    if path is None:
        return ModelParams()
    return load_typed(ModelParams, filename=path)
