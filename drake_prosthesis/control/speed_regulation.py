"""The human's step-to-step walking-speed regulation by torso lean (issue 18, item 2).

The paper's human law (§IV, ``human_controller``) tracks a time-free gait: its outputs are
functions of the phase variable τ(q), so nothing in it sets how fast the body moves; on the
rigid plant the gait's orbit is attractive and the speed comes back by itself. A compliant
socket dissipates 20-50 J per prosthesis stance in its dampers (docs/compliant_socket.md)
and the walk slows down step by step until it falls backward. Humans regulate their walking
speed; this module gives the human law that one thing, in the form an HZD walker is given it:

* **What is measured**, once per step (at each impact): the hip's mean forward speed over the
  step just ended, v̄_k = (x_hip(t_k) − x_hip(t_{k−1})) / (t_k − t_{k−1}) (``base_x``; a human
  senses it visually and vestibularly). Its target v*_d is the gait's own mean hip speed in the
  domain d just ended (``gait_domain_speeds``), or ``target_speed``.
* **The law**, event-based PI on the speed error e_k = v*_d − v̄_k (Westervelt, Grizzle &
  Canudas de Wit, "Switching and PI control of walking motions of planar biped walkers",
  IEEE TAC 48(2), 2003, who regulate a planar biped's average speed by updating the torso's
  desired angle at each impact; the same book, Westervelt et al. 2007, §6):

      I_k = I_{k−1} + e_k,   δ_k = k_p e_k + k_i I_k,   |δ_k| ≤ δ_max,

  the integral held while δ is at its limit (anti-windup).
* **How it acts**: a forward torso lean δ (rad, +pitch: the shoulder ahead of the hip). Both
  hips' desired angles get +δ (a hip angle is the thigh's pitch below the torso's, so this turns
  the torso forward over both legs and leaves the legs' angles in the world, the step's
  geometry and the phase variable as the gait has them). The lean moves the centre of mass
  ahead of the stance foot, and gravity's moment about the foot puts angular momentum, hence
  speed, back (L̇ = −m g (x_com − x_foot) about the stance foot for a point foot). Humans lean
  the trunk forward to speed up (gait initiation and acceleration); the lean is the
  physiologically motivated, not a measured human, law.
* **Smoothness**: a new δ_k is blended in from δ_{k−1} over the first ``blend`` of the new
  step's phase, δ(τ) = δ_{k−1} + (δ_k − δ_{k−1}) S(τ / blend), S the quintic smoothstep
  (C², so ÿ has no jump); until the regulator has seen the impact (up to one of its 1 kHz
  periods) the human holds δ_{k−1}. The offset enters the outputs as y = y_a − (y_d(τ) + δ(τ))
  with its τ-derivatives in J_y and J̇_y q̇ (``apply_lean``), so the law stays an exact
  feedback linearization of the shifted outputs.

Default off (``human.speed_regulation.kind: off``): no system, no port, the human law
bit-for-bit as before.
"""


import dataclasses as dc
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.gait.gait_file import DomainGait, Gait
from drake_prosthesis.gait.outputs import OutputTerms
from drake_prosthesis.gait.phase_variable import phase
from drake_prosthesis.models.names import DOMAINS
from drake_prosthesis.plant.planar_model import PlanarModel

#: ``SpeedRegulationConfig.kind``.
SPEED_REGULATION_KINDS = ("off", "torso-lean")
#: The joints whose desired angles the lean shifts (both hips: the torso turns, the legs don't).
LEAN_JOINTS = ("left_hip", "right_hip")
#: The regulator's discrete state: [domain, t_last, x_last, lean_from, lean_to, integral].
STATE_SIZE = 6
#: The ``lean`` port: [lean_from, lean_to, domain of the step they belong to].
LEAN_SIZE = 3


@dc.dataclass
class SpeedRegulationConfig:
    """The human's speed regulation (``human.speed_regulation``); ``kind: off`` is the paper's
    human."""

    kind: str = "off"
    #: Proportional gain on the last step's speed error (rad of lean per m/s). The defaults
    #: are the set that walked 20 steps in every run of docs/compliant_socket.md (k_p 0.5,
    #: k_i 0.25 overshot on the rigid socket under PD).
    kp: float = 0.3
    #: Integral gain (rad of lean per m/s of error, summed over steps).
    ki: float = 0.1
    #: The lean's limit (rad).
    max_lean: float = 0.25
    #: Target mean hip speed (m/s); 0 = the gait's own, per domain (``gait_domain_speeds``).
    target_speed: float = 0.0
    #: Fraction of the new step's phase over which a new lean is blended in (0, 1].
    blend: float = 0.3
    #: How often the regulator samples the state for an impact (Hz).
    rate_hz: float = 1000.0

    @property
    def active(self) -> bool:
        return self.kind != "off"

    def validate(self, path: str) -> None:
        if self.kind not in SPEED_REGULATION_KINDS:
            raise UserError(f"{path}kind must be one of {', '.join(SPEED_REGULATION_KINDS)}, "
                            f"not '{self.kind}'")
        for name in ("kp", "ki", "target_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise UserError(f"{path}{name} must be a finite number >= 0, got {value}")
        if not (math.isfinite(self.max_lean) and 0 < self.max_lean < math.pi / 2):
            raise UserError(f"{path}max_lean must be in (0, pi/2) rad, got {self.max_lean}")
        if not (0 < self.blend <= 1):
            raise UserError(f"{path}blend must be in (0, 1], got {self.blend}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise UserError(f"{path}rate_hz must be a finite number > 0, got {self.rate_hz}")

    def describe(self) -> str:
        if not self.active:
            return "off"
        target = (f"{self.target_speed:g} m/s" if self.target_speed > 0
                  else "the gait's speed")
        return (f"{self.kind}: kp {self.kp:g} rad/(m/s), ki {self.ki:g}, |lean| <= "
                f"{self.max_lean:g} rad, target {target}")


def gait_domain_speeds(model: PlanarModel, gait: Gait) -> np.ndarray:
    """The gait's mean hip speed in each domain (ps, pns), m/s: the hip's displacement over
    the stance foot from the domain's start (the other domain's guard: positions are
    continuous through the impact) to its guard, over the domain's duration."""
    domains = [gait.domain(name) for name in DOMAINS]

    def hip_over_foot(q: list[float], foot: str) -> float:
        q = np.asarray(q, float)
        return float(q[model.q_index("base_x")] - model.point_position(q, foot)[0])

    return np.array([(hip_over_foot(d.guard_q, d.stance_foot)
                      - hip_over_foot(domains[i - 1].guard_q, d.stance_foot)) / d.duration_s
                     for i, d in enumerate(domains)])


def smoothstep(s: float) -> tuple[float, float, float]:
    """The quintic smoothstep S(s) = 6s⁵ − 15s⁴ + 10s³ on [0, 1] (0 below, 1 above) and its
    first two derivatives."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    return (s**3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2,
            60 * s * (1 - s) * (1 - 2 * s))


def lean_at(lean: np.ndarray, domain: int, tau: float, blend: float
            ) -> tuple[float, float, float]:
    """δ(τ), dδ/dτ, d²δ/dτ² from the ``lean`` port [from, to, domain of the step]: the
    blend from ``from`` to ``to`` over τ ∈ [0, blend] in that step; the last ``to`` held
    while the regulator has not yet seen this step's impact (its domain differs)."""
    start, end, tag = float(lean[0]), float(lean[1]), int(round(float(lean[2])))
    if tag != domain:
        return end, 0.0, 0.0
    S, dS, ddS = smoothstep(tau / blend)
    return start + (end - start) * S, (end - start) * dS / blend, (end - start) * ddS / blend**2


def apply_lean(model: PlanarModel, q: np.ndarray, v: np.ndarray, domain_gait: DomainGait,
               out: OutputTerms, lean: np.ndarray, domain: int, blend: float,
               rows: list[int] | None = None) -> OutputTerms:
    """``out`` with δ(τ) added to the desired angle of each hip among its outputs
    (``rows``: their indices, by default found by name): y = y_a − y_d − δ, J_y gets
    −δ'(τ) J_τ and J̇_y q̇ gets −δ'' τ̇² − δ' J̇_τ q̇ (``gait.outputs``' formulas for one more
    τ-dependent term)."""
    if rows is None:
        rows = [i for i, j in enumerate(domain_gait.outputs) if j in LEAN_JOINTS]
    key = ("phase", domain_gait.stance_foot, domain_gait.theta_plus, domain_gait.theta_minus)
    ph = model.memoized(key, lambda: phase(model, q, v, domain_gait.stance_foot,
                                           domain_gait.theta_plus, domain_gait.theta_minus),
                        q, v)
    d0, d1, d2 = lean_at(lean, domain, ph.tau, blend)
    y, J = out.y.copy(), out.J.copy()
    Jdot_v, yd = out.Jdot_v.copy(), out.y_desired.copy()
    y[rows] -= d0
    yd[rows] += d0
    J[rows] -= d1 * ph.J
    Jdot_v[rows] -= d2 * ph.tau_dot**2 + d1 * ph.Jdot_v
    return dc.replace(out, y=y, y_dot=J @ v, J=J, Jdot_v=Jdot_v, y_desired=yd)


def next_lean(config: SpeedRegulationConfig, speed: float, target: float, integral: float
              ) -> tuple[float, float]:
    """(δ_k, I_k) from the step's mean speed and the previous integral (module docstring)."""
    error = target - speed
    candidate = integral + error
    lean = config.kp * error + config.ki * candidate
    if abs(lean) > config.max_lean:   # at the limit: hold the integral (anti-windup)
        lean = math.copysign(config.max_lean, lean)
        candidate = integral
    return lean, candidate


class SpeedRegulator(LeafSystem):
    """The human's step-to-step speed regulation: inputs ``x`` (full state), ``domain``;
    output ``lean`` ([from, to, domain of the step], for ``apply_lean``) and ``state``
    (its discrete state, for the logs). A periodic update at ``rate_hz`` notices each
    impact (the domain changes) and sets the next lean by ``next_lean``."""

    def __init__(self, model: PlanarModel, gait: Gait, config: SpeedRegulationConfig):
        super().__init__()
        self.model, self.config = model, config
        self.targets = (np.full(2, config.target_speed) if config.target_speed > 0
                        else gait_domain_speeds(model, gait))
        self._x_index = model.q_index("base_x")
        self.x_port = self.DeclareVectorInputPort("x", model.nq + model.nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self._state = self.DeclareDiscreteState(STATE_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / config.rate_hz, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclareVectorOutputPort(
            "lean", LEAN_SIZE, lambda c, o: o.SetFromVector(
                c.get_discrete_state(self._state).get_value()[[3, 4, 0]]),
            {self.xd_ticket()})
        self.DeclareVectorOutputPort(
            "state", STATE_SIZE, lambda c, o: o.SetFromVector(
                c.get_discrete_state(self._state).get_value()), {self.xd_ticket()})

    def _initialize(self, context, state) -> None:
        x = self.x_port.Eval(context)
        domain = float(round(self.domain_port.Eval(context)[0]))
        state.get_mutable_vector(self._state).SetFromVector(
            [domain, context.get_time(), x[self._x_index], 0.0, 0.0, 0.0])

    def _update(self, context, state) -> None:
        s = context.get_discrete_state(self._state).get_value()
        domain = int(round(self.domain_port.Eval(context)[0]))
        if domain == int(round(s[0])):   # no impact: ``state`` already holds the current one
            return
        t, x_hip = context.get_time(), self.x_port.Eval(context)[self._x_index]
        ended = int(round(s[0]))
        speed = (x_hip - s[2]) / max(t - s[1], 1e-9)
        lean, integral = next_lean(self.config, speed, float(self.targets[ended]), s[5])
        state.get_mutable_vector(self._state).SetFromVector(
            [domain, t, x_hip, s[4], lean, integral])
