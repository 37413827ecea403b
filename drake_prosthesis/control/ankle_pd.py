"""The prosthesis ankle's varying-set-point PD (paper §IV, §V; issue 18 item 1).

The paper's hardware does not track an ankle trajectory: "it is more comfortable
for the human user to have the prosthesis ankle have varying set point PD
control instead of following a trajectory" (§IV), and in the experiments "the
ankle had a PD controller with varying set point" (§V). The paper gives neither
the set points nor the gains. Here the set point is a schedule over the domain's
phase variable τ ∈ [0, 1] (``gait.phase_variable``, the same τ the knee's
controller uses), piecewise linear between set points θ_i at phases τ_i, and

    u_pa = sat( −K_p (θ_pa − θ_sp(τ)) − K_d θ̇_pa ),     θ_sp(τ) = interp(τ; τ_i, θ_i)

with θ_pa the ankle angle (dorsiflexion positive) and θ̇_pa its rate, saturated
at the ankle's torque limit (175 N m: the published 1 N m motor through 175:1).
The damping acts on θ̇_pa, not on θ̇_pa − θ̇_sp: the set point moves a spring's
rest angle, it is not a trajectory to follow (the paper's distinction). Outside
[τ_0, τ_last] the set point holds its end value.

Where the set points come from (``schedule_from_gait``, ``schedule_from_data``):
a gait's ankle output sampled at the phases, or the human data's ankle angle at
the domain's percent of the gait cycle (τ taken linear in percent over the
domain's half cycle, as the gait optimization's data targets do).
"""


import dataclasses as dc
import math

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.gait.gait_file import DomainGait
from drake_prosthesis.models.names import PNS, PS

#: The prosthesis ankle joint (the full model's).
ANKLE = "prosthesis_ankle"


@dc.dataclass
class AnkleSetPoints:
    """One domain's schedule: set points (deg, dorsiflexion positive) at phases τ."""

    phases: list[float] = dc.field(default_factory=lambda: [0.0, 1.0])
    set_points_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])

    def validate(self, path: str) -> None:
        if len(self.phases) != len(self.set_points_deg) or not self.phases:
            raise UserError(f"{path}phases and set_points_deg must be non-empty and of one "
                            f"length (got {len(self.phases)} and {len(self.set_points_deg)})")
        tau = np.asarray(self.phases, dtype=float)
        if not (np.all(np.isfinite(tau)) and tau.min() >= 0.0 and tau.max() <= 1.0
                and np.all(np.diff(tau) > 0.0)):
            raise UserError(f"{path}phases must increase strictly within [0, 1], "
                            f"got {self.phases}")
        if not all(-45.0 <= s <= 45.0 for s in self.set_points_deg):
            raise UserError(f"{path}set_points_deg must lie in [-45, 45] (ankle, degrees), "
                            f"got {self.set_points_deg}")

    def set_point(self, tau: float) -> float:
        """θ_sp(τ) in rad: linear between set points, the end values outside."""
        return math.radians(float(np.interp(tau, self.phases, self.set_points_deg)))


@dc.dataclass
class AnklePDConfig:
    """Gains, torque limit and a schedule per domain (ps: prosthesis stance; pns: its
    swing). The gains are ESTIMATES (not published): K_p near the human ankle's
    quasi-stiffness in stance (about 4-5 N m/deg for 75 kg), K_d a light damper."""

    kp_nm_per_rad: float = 250.0
    kd_nm_s_per_rad: float = 5.0
    torque_limit_nm: float = 175.0
    ps: AnkleSetPoints = dc.field(default_factory=AnkleSetPoints)
    pns: AnkleSetPoints = dc.field(default_factory=AnkleSetPoints)
    #: 0: the schedules ``ps`` and ``pns`` as given; n >= 2: n set points per domain
    #: sampled from the gait's ankle output instead (``schedule_from_gait``).
    from_gait_points: int = 0

    def validate(self, path: str) -> None:
        for name in ("kp_nm_per_rad", "kd_nm_s_per_rad", "torque_limit_nm"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise UserError(f"{path}{name} must be a finite number >= 0, got {value}")
        if self.from_gait_points == 1 or self.from_gait_points < 0:
            raise UserError(f"{path}from_gait_points must be 0 or >= 2, "
                            f"got {self.from_gait_points}")

    def with_gait(self, ps: DomainGait, pns: DomainGait) -> "AnklePDConfig":
        """This config with its schedules from the gait's ankle outputs when
        ``from_gait_points`` asks for it (unchanged otherwise)."""
        if not self.from_gait_points:
            return self
        n = self.from_gait_points
        return dc.replace(self, ps=schedule_from_gait(ps, n), pns=schedule_from_gait(pns, n),
                          from_gait_points=0)

    def schedule(self, domain: int) -> AnkleSetPoints:
        return {PS: self.ps, PNS: self.pns}[int(domain)]


def ankle_pd_torque(config: AnklePDConfig, domain: int, tau: float, theta: float,
                    theta_dot: float) -> float:
    """u_pa = sat(−K_p (θ − θ_sp(τ)) − K_d θ̇) (rad, rad/s → N m)."""
    u = (-config.kp_nm_per_rad * (theta - config.schedule(domain).set_point(tau))
         - config.kd_nm_s_per_rad * theta_dot)
    return float(np.clip(u, -config.torque_limit_nm, config.torque_limit_nm))


def _degrees(values) -> list[float]:
    return [float(f"{math.degrees(float(v)):.9g}") for v in values]


def schedule_from_gait(domain: DomainGait, count: int = 5, joint: str = ANKLE
                       ) -> AnkleSetPoints:
    """``count`` set points at equally spaced τ from the gait's output of ``joint``."""
    if joint not in domain.outputs:
        raise UserError(f"gait domain {domain.name} has no output {joint} (outputs: "
                        f"{', '.join(domain.outputs)}): a knee-only gait has no ankle schedule")
    tau = np.linspace(0.0, 1.0, count)
    row = domain.outputs.index(joint)
    values = [domain.curves.evaluate(t)[0][row] for t in tau]
    return AnkleSetPoints([float(t) for t in tau], _degrees(values))


def schedule_from_data(human, start_percent: float, count: int = 5,
                       span_percent: float = 50.0) -> AnkleSetPoints:
    """``count`` set points from the data's ankle angle over the domain's share of the
    cycle: τ ∈ [0, 1] ↦ ``start_percent`` + ``span_percent`` τ (``HumanGait``)."""
    tau = np.linspace(0.0, 1.0, count)
    ankle = human.angles(start_percent + span_percent * tau)[2]
    return AnkleSetPoints([float(t) for t in tau], _degrees(ankle))
