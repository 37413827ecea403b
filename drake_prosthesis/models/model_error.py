"""Model error: the true plant differs from the model the controllers are given.

The plant is generated from the nominal parameters scaled by these factors;
the prosthesis controller, its force estimator and the truth taps keep the
nominal prosthesis model (what the prosthesis "knows"). The human controller
acts for the human, who knows its own body: it uses the true plant's model.
"""


import dataclasses as dc
import math

from drake_prosthesis.common.config_io import require_positive
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.models.params import ModelParams

#: The largest scale either way a user may ask for (a factor of 2).
_SCALE_RANGE = (0.5, 2.0)


@dc.dataclass
class ModelError:
    """Factors on the true plant's parameters (1.0 = no model error)."""

    #: Each prosthesis link's mass (its rotational inertia scales with it).
    prosthesis_mass_scale: float = 1.0
    #: The prosthesis thigh's and shank's rotational inertia, on top of the
    #: mass scale (the small foot keeps the human foot's radius of gyration).
    prosthesis_inertia_scale: float = 1.0
    #: The subject's body mass (every human segment, Winter's fractions).
    human_mass_scale: float = 1.0

    def validate(self, path: str) -> None:
        lo, hi = _SCALE_RANGE
        for field in dc.fields(self):
            value = getattr(self, field.name)
            require_positive(path, field.name, value)
            if not lo <= value <= hi:
                raise UserError(f"{path}{field.name} = {value} is outside {lo}-{hi}")

    @property
    def is_nominal(self) -> bool:
        return all(getattr(self, f.name) == 1.0 for f in dc.fields(self))


def true_plant_params(nominal: ModelParams, error: ModelError) -> ModelParams:
    """The parameters the plant is generated from: ``nominal`` scaled by ``error``.

    Inertia = m (r_g L)², so scaling the radius-of-gyration fraction by
    √(inertia scale) scales the prosthesis thigh's and shank's inertia by
    exactly that factor, on top of the mass scale.
    """
    if error.is_nominal:
        return nominal
    pr = nominal.prosthesis
    prosthesis = dc.replace(
        pr,
        thigh_mass_kg=pr.thigh_mass_kg * error.prosthesis_mass_scale,
        shank_mass_kg=pr.shank_mass_kg * error.prosthesis_mass_scale,
        foot_mass_kg=pr.foot_mass_kg * error.prosthesis_mass_scale,
        radius_of_gyration_fraction=(pr.radius_of_gyration_fraction
                                     * math.sqrt(error.prosthesis_inertia_scale)))
    subject = dc.replace(nominal.subject,
                         mass_kg=nominal.subject.mass_kg * error.human_mass_scale)
    return dc.replace(nominal, subject=subject, prosthesis=prosthesis)
