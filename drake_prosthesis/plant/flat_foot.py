"""The flat-foot stance of the knee-ankle model (paper §IV, the hardware; issue 18 item 1).

The paper's hardware walks on a prosthesis foot that is flat on the ground in
stance: "assuming the foot is flat on the ground" (§IV) is what lets the
prosthesis compute its base from the knee and ankle encoders. In the full
configuration (η = 12, ankles actuated, feet with heel and toe points) the
stance foot's holonomic constraint h(q) = 0 of eq. 1-2 is then

    h = ( p_heel,x − a_x − d_heel,   p_heel,z − a_z,   p_toe,z − a_z ),

the heel pinned and the toe on the ground, with ``a`` the anchor of the foot's
reference point (its sole, under the ankle) and d_heel the heel's offset from
it along the flat foot. Three rows, not four: the foot is rigid, so the toe's x
follows (four rows would make the KKT matrix of eq. 1-2 singular). The
multipliers λ_g = (λ_heel,x, λ_heel,z, λ_toe,z) are the ground forces on the
heel and the toe; their sum is the ground force on the foot (``ground_force``)
and their split its centre of pressure (``centre_of_pressure``), which must lie
between heel and toe for the flat foot to be physical (both normal forces ≥ 0).

A flat-foot strike (heel and toe reach the ground together) is the rigid
impact map of ``impact_map`` with this constraint among those after the impact:
[D −Jᵀ; J 0][q̇⁺; Λ] = [D q̇⁻; 0] zeroes the heel's velocity and the toe's
vertical velocity, so the whole foot stops.

The Drake stance-pinned path (``stance_pinned``) pins a point foot; a flat foot
runs the reference KKT path of ``dynamics.solve_constrained`` (the hybrid plant
says which in ``dynamics_path``).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_prosthesis.plant.planar_model import PlanarModel

#: Which foot model the hybrid plant's stance domains use (``PlantConfig.foot``).
FOOT_MODELS = ("point", "flat")


@dc.dataclass(frozen=True)
class FlatFootContact:
    """A foot flat on flat ground: heel (x, z) pinned, toe z on the ground.

    ``anchor`` is where the foot's reference point (``side``_sole, under the
    ankle) is on the ground; ``heel_dx`` the heel's x offset from it with the foot
    flat (negative: behind). λ = (heel x, heel z, toe z) ground forces on the foot.
    """

    side: str
    anchor: tuple[float, float] = (0.0, 0.0)
    heel_dx: float = 0.0
    name: str = "lambda_g"

    size = 3

    @property
    def heel(self) -> str:
        return f"{self.side}_heel"

    @property
    def toe(self) -> str:
        return f"{self.side}_toe"

    def evaluate(self, model: PlanarModel, q: np.ndarray, v: np.ndarray):
        p_h, J_h, b_h = model.point_kinematics(q, v, self.heel)
        p_t, J_t, b_t = model.point_kinematics(q, v, self.toe)
        ax, az = self.anchor
        h = np.array([p_h[0] - ax - self.heel_dx, p_h[1] - az, p_t[1] - az])
        return h, np.vstack([J_h, J_t[1:2]]), np.array([b_h[0], b_h[1], b_t[1]])


def flat_foot_contact(model: PlanarModel, side: str, anchor=(0.0, 0.0),
                      reference: str = "sole") -> FlatFootContact:
    """The flat-foot constraint of ``side`` ("prosthesis" or "left") anchored at
    ``anchor`` (the ``reference`` point's ground position), offsets read off the model
    (every joint at zero: both feet flat)."""
    if not model.has_joint(f"{side}_ankle"):
        raise ValueError(f"model {model.urdf.name} has no {side}_ankle joint: a flat foot "
                         "needs the full configuration (actuated ankles, heel and toe)")
    for point in ("heel", "toe", reference):
        if not model.plant.HasFrameNamed(f"{side}_{point}"):
            raise ValueError(f"model {model.urdf.name} has no frame {side}_{point}: a flat "
                             "foot needs the full configuration (heel and toe points)")
    q0 = np.zeros(model.nq)
    ref = model.point_position(q0, f"{side}_{reference}")
    heel, toe = (model.point_position(q0, f"{side}_{p}") for p in ("heel", "toe"))
    if abs(heel[1] - ref[1]) > 1e-9 or abs(toe[1] - ref[1]) > 1e-9:
        raise ValueError(f"{side} heel, toe and {reference} are not level in the model")
    return FlatFootContact(side, (float(anchor[0]), float(anchor[1])), float(heel[0] - ref[0]))


def ground_force(lam: np.ndarray) -> np.ndarray:
    """The ground force (x, z) on the foot from the flat foot's λ_g = (heel x, heel z,
    toe z)."""
    return np.array([lam[0], lam[1] + lam[2]])


def centre_of_pressure(model: PlanarModel, q: np.ndarray, contact: FlatFootContact,
                       lam: np.ndarray) -> float:
    """World x of the centre of pressure: the normal forces' moment balance between
    the heel and the toe."""
    xh = model.point_position(q, contact.heel)[0]
    xt = model.point_position(q, contact.toe)[0]
    return float((xh * lam[1] + xt * lam[2]) / (lam[1] + lam[2]))


def foot_pitch(model: PlanarModel, q: np.ndarray, side: str) -> float:
    """Pitch of ``side``_foot about world +y (0: flat)."""
    return model.frame_pitch(q, f"{side}_foot")
