"""The gait file: what the controllers load (human-readable YAML in models/gait/).

Per domain (ps, then pns): its duration, the stance foot, the phase
variable's θ⁺ and θ⁻ (see ``phase_variable``), the output joints and their
Bézier coefficients, and the fixed point at the domain's guard (q⁻, q̇⁻ of
the full-order model, by joint name).
"""

import dataclasses as dc
from pathlib import Path

import numpy as np

from drake_prosthesis.common.config_io import dump_typed, load_typed
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_text
from drake_prosthesis.gait.bezier import BezierCurves
from drake_prosthesis.models.names import is_prosthesis

PHASE_DEFINITION = (
    "theta = atan2(x_socket - x_sole, z_socket - z_sole) for the stance foot's sole and the "
    "socket (prosthesis_thigh frame origin); tau = (theta - theta_plus) / "
    "(theta_minus - theta_plus), saturated to [0, 1]")
REPO_GAIT_DIR = Path(__file__).resolve().parents[2] / "models" / "gait"
DEFAULT_GAIT_FILE = REPO_GAIT_DIR / "default.yaml"


@dc.dataclass
class DomainGait:
    name: str = "ps"
    duration_s: float = 0.0
    stance_foot: str = "prosthesis_sole"
    theta_plus: float = 0.0
    theta_minus: float = 0.0
    outputs: list[str] = dc.field(default_factory=list)
    #: One row of Bézier coefficients (rad) per output.
    bezier: list[list[float]] = dc.field(default_factory=list)
    #: Full-order state at this domain's guard, before the impact.
    guard_q: list[float] = dc.field(default_factory=list)
    guard_v: list[float] = dc.field(default_factory=list)

    @property
    def alpha(self) -> np.ndarray:
        return np.array(self.bezier, dtype=float)

    @property
    def curves(self) -> BezierCurves:
        """The Bézier curves of the outputs (coefficients and derivatives, built once)."""
        key = tuple(map(tuple, self.bezier))
        cached = self.__dict__.get("_curves")
        if cached is None or cached[0] != key:
            cached = (key, BezierCurves(np.array(self.bezier, dtype=float)))
            self.__dict__["_curves"] = cached
        return cached[1]

    def subset(self, joints: list[str]) -> "DomainGait":
        """The same domain with only the outputs of ``joints`` (e.g. the prosthesis's)."""
        rows = [self.outputs.index(j) for j in joints]
        return dc.replace(self, outputs=list(joints), bezier=[self.bezier[i] for i in rows])

    def prosthesis_part(self) -> "DomainGait":
        """The prosthesis's own outputs (what the prosthesis controller tracks)."""
        return self.subset([j for j in self.outputs if is_prosthesis(j)])

    def human_part(self) -> "DomainGait":
        return self.subset([j for j in self.outputs if not is_prosthesis(j)])

    def validate(self, path: str) -> None:
        if self.name not in ("ps", "pns"):
            raise UserError(f"{path}name must be 'ps' or 'pns', got '{self.name}'")
        if len(self.bezier) != len(self.outputs):
            raise UserError(f"{path}bezier has {len(self.bezier)} rows for "
                            f"{len(self.outputs)} outputs")
        if len({len(r) for r in self.bezier}) > 1 or (self.bezier and len(self.bezier[0]) < 2):
            raise UserError(f"{path}bezier rows must share one degree >= 1")
        if self.theta_plus == self.theta_minus:
            raise UserError(f"{path}theta_plus and theta_minus must differ")


@dc.dataclass
class Gait:
    description: str = ""
    phase_variable: str = PHASE_DEFINITION
    #: The URDF the gait was made for (file name in models/) and its joints.
    model: str = "human_prosthesis_sim.urdf"
    joint_names: list[str] = dc.field(default_factory=list)
    domains: list[DomainGait] = dc.field(default_factory=list)
    step_length_m: float = 0.0
    speed_mps: float = 0.0
    source: str = ""

    def domain(self, name: str) -> DomainGait:
        for d in self.domains:
            if d.name == name:
                return d
        raise UserError(f"gait has no domain '{name}'")

    def validate(self, path: str) -> None:
        if [d.name for d in self.domains] != ["ps", "pns"]:
            raise UserError(f"{path}domains must be ps then pns")
        for d in self.domains:
            if d.guard_q and len(d.guard_q) != len(self.joint_names):
                raise UserError(f"{path}domain {d.name}: guard_q has {len(d.guard_q)} values "
                                f"for {len(self.joint_names)} joints")


def load_gait(path: Path | str = DEFAULT_GAIT_FILE) -> Gait:
    if not Path(path).exists():
        raise UserError(f"gait file {path} not found (make one with `drake-prosthesis gait`)")
    return load_typed(Gait, filename=path)


def save_gait(gait: Gait, path: Path | str) -> Path:
    header = "# Gait file written by `drake-prosthesis gait`: Bézier outputs per domain.\n"
    return write_text(path, header + dump_typed(gait))
