"""Human body-segment parameters from height and weight (Winter 2009).

Masses, centre-of-mass locations and radii of gyration come from Winter's
Table 4.1 (``data/winter_segment_parameters.tsv``); segment lengths as
fractions of standing height from Winter's Fig. 4.1 (Drillis and Contini),
quoted in ``data/README.md``. These give the human links of the paper's
amputee-prosthesis model (§IV "Amputee-Prosthesis Model").
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from drake_prosthesis.common.errors import UserError

#: Segment lengths as fractions of standing height H (Winter 2009, Fig. 4.1).
HEIGHT_FRACTIONS = {
    "hip_height": 0.530,
    "knee_height": 0.285,
    "ankle_height": 0.039,
    "shoulder_height": 0.818,
    "foot_length": 0.152,
}
#: Thigh: hip (0.530 H) to knee (0.285 H).
THIGH_LENGTH_FRACTION = HEIGHT_FRACTIONS["hip_height"] - HEIGHT_FRACTIONS["knee_height"]
#: Shank: knee (0.285 H) to ankle (0.039 H).
SHANK_LENGTH_FRACTION = HEIGHT_FRACTIONS["knee_height"] - HEIGHT_FRACTIONS["ankle_height"]
#: Head-arms-trunk: hip (0.530 H) to shoulder (0.818 H).
HAT_LENGTH_FRACTION = HEIGHT_FRACTIONS["shoulder_height"] - HEIGHT_FRACTIONS["hip_height"]

#: Winter's segment names used by the model, keyed by our link role.
WINTER_SEGMENTS = {"hat": "HAT", "thigh": "Thigh", "shank": "Leg", "foot": "Foot"}


@dataclass(frozen=True)
class SegmentFractions:
    """One row of Winter's Table 4.1: fractions of body mass and segment length."""

    mass: float
    com_proximal: float
    radius_of_gyration_com: float


@dataclass(frozen=True)
class Segment:
    """A human segment scaled to a subject: SI units, planar inertia about the CoM."""

    name: str
    mass: float
    length: float
    com_from_proximal: float
    inertia_com: float


def _data_path(name: str) -> Path:
    return Path(str(resources.files("drake_prosthesis") / "data" / name))


def read_winter_table(path: Path | None = None) -> dict[str, SegmentFractions]:
    """Reads Winter's Table 4.1 (tab separated) into fractions per segment name."""
    path = path or _data_path("winter_segment_parameters.tsv")
    table: dict[str, SegmentFractions] = {}
    try:
        with open(path, newline="") as f:
            for line_no, row in enumerate(csv.DictReader(f, delimiter="\t"), start=2):
                try:
                    table[row["Segment"]] = SegmentFractions(
                        mass=float(row["Mass"]),
                        com_proximal=float(row["CM prox"]),
                        radius_of_gyration_com=float(row["Rg CM"]),
                    )
                except (KeyError, TypeError, ValueError) as e:
                    raise UserError(f"{path}:{line_no}: malformed segment row ({e})") from None
    except OSError as e:
        raise UserError(f"cannot read segment table {path}: {e.strerror}") from None
    missing = [s for s in WINTER_SEGMENTS.values() if s not in table]
    if missing:
        raise UserError(f"{path}: missing segments {missing}")
    return table


def segment_lengths(height: float) -> dict[str, float]:
    """Thigh, shank, HAT and foot lengths and the ankle height, in metres."""
    return {
        "thigh": THIGH_LENGTH_FRACTION * height,
        "shank": SHANK_LENGTH_FRACTION * height,
        "hat": HAT_LENGTH_FRACTION * height,
        "foot": HEIGHT_FRACTIONS["foot_length"] * height,
        "ankle_height": HEIGHT_FRACTIONS["ankle_height"] * height,
    }


def human_segments(height: float, mass: float, table: dict[str, SegmentFractions] | None = None
                   ) -> dict[str, Segment]:
    """Scales Winter's fractions to a subject of ``height`` (m) and ``mass`` (kg).

    The foot's length for its mass distribution is the ankle-to-toe length
    (Winter's LMAL-MT2 definition); the CoM of every segment lies on the
    segment's long axis at ``com_from_proximal`` from its proximal joint.
    """
    table = table or read_winter_table()
    lengths = segment_lengths(height)
    segments = {}
    for role, winter_name in WINTER_SEGMENTS.items():
        fr = table[winter_name]
        length = lengths[role]
        m = fr.mass * mass
        segments[role] = Segment(
            name=role,
            mass=m,
            length=length,
            com_from_proximal=fr.com_proximal * length,
            inertia_com=m * (fr.radius_of_gyration_com * length) ** 2,
        )
    return segments
