"""The human controller: the unknown human, as feedback linearization (paper §IV).

The human's outputs (left hip, left knee, right hip) track the gait's
desired outputs. With the full-order model in the current domain's
constraints (interface and stance foot), eq. 1-2 give

    q̈ = M₁ (B_r u_r + B_s u_s − H) − M₂ J̇_h q̇,     [M₁ M₂] = first rows of [D −J_hᵀ; J_h 0]⁻¹,

so ÿ = J_y q̈ + J̇_y q̇ = ν is linear in u_r, solved for u_r given the
prosthesis torque u_s the human feels. ν = −K_p y − K_d ẏ. The human
controller reads the full state: it stands for the human, whom the
prosthesis knows nothing about.

How it solves eq. 1-2 for q̈ = A u + a follows the plant's ``dynamics``: ``drake``
(the default) from Drake's C++ on the domain's stance-pinned chain of the human's own
model (``StancePinnedDynamics.affine_response``: its mass matrix, bias and the hip's
Jacobian), ``reference`` from the KKT system assembled in Python
(``dynamics.affine_in_torque``); the same u_r (a test checks 1e-8).

Its timing is a modelled choice (``HumanControlConfig``): continuous
(``rate_hz`` 0, the paper's simulation, where the law acts continuously)
or held at ``rate_hz``, and optionally with a neuromuscular delay
``delay_s`` on what it sees (x, u_s, domain): the law at t acts on the
sample of t − delay_s (a whole number of its periods; reflex models use
about 5-20 ms one-way, e.g. Geyer & Herr 2010, Thatte & Geyer 2016).

Its socket model (``socket``, issue 18): ``rigid`` (the default, the paper's) is
the law above with the interface held rigid in its model, evaluated at the state it
sees, which includes its residual limb's motion in the socket when the plant's socket
is compliant. ``felt-force`` drops the interface rows from its model and feeds the
socket wrench it feels forward instead (the ``F_f`` input, a generalized force on q_f):

    q̈ = M₁ (B u − H + S_fᵀ F_f) − M₂ J̇_h q̇,   J_h the stance foot alone,

the compensation a human with a socket it can feel has (pressure on the residuum, the
limb moving in the liner). With a compliant plant it is the plant's own dynamics at the
felt force; it needs a compliant socket (in a rigid one F_f depends on u_r).

The knee-ankle model (issue 18, flat feet): the human's outputs include its left ankle.
In ps it is the swing ankle, tracked with the rest. In pns it is the stance ankle, and
the phase variable (the socket about the left sole) is then a function of the four
human joints alone: tracking all four makes the decoupling matrix J_y A_r singular on
the gait (J_y B'(τ) = 0 where τ(B(τ)) = τ). So the stance ankle is not tracked: it is
a PD about the gait's ankle curve, u_a = −k_p y_a − k_d ẏ_a (``stance_ankle_kp``,
``stance_ankle_kd``; a human's stance ankle acts as a spring), and the other outputs
are linearized with the other torques, u_a fed forward. A gait without a human ankle
output (the paper's model) is unaffected.
"""


import collections
import dataclasses as dc
import math
from collections.abc import Mapping

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.linalg import solve
from drake_prosthesis.control.speed_regulation import (
    LEAN_JOINTS,
    LEAN_SIZE,
    SpeedRegulationConfig,
    apply_lean,
)
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.gait.outputs import OutputTerms, output_terms
from drake_prosthesis.models.names import DOMAINS, INTERFACE_JOINTS
from drake_prosthesis.plant.constraints import (
    HolonomicConstraint,
    InterfaceConstraint,
    PointContact,
    stack,
)
from drake_prosthesis.plant.dynamics import affine_in_torque, solve_kkt
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.stance_pinned import StancePinnedDynamics

#: How the law solves eq. 1-2 (the plant's ``PlantConfig.dynamics`` choices).
HUMAN_DYNAMICS = ("drake", "reference")


def stance_pinned_per_domain(model: PlanarModel,
                             constraints: Mapping[int, list[HolonomicConstraint]]
                             ) -> dict[int, StancePinnedDynamics]:
    """The stance-pinned chain of ``model`` for each domain whose constraints are the
    plant's (the rigid interface, then a stance sole pinned in x and z); a domain with
    other constraints has none (its law keeps the KKT path)."""
    pinned = {}
    for domain, cs in constraints.items():
        if (len(cs) == 2 and isinstance(cs[0], InterfaceConstraint)
                and tuple(cs[0].joints) == INTERFACE_JOINTS
                and isinstance(cs[1], PointContact) and cs[1].axes == "xz"):
            pinned[domain] = StancePinnedDynamics(model, cs[1].frame)
    return pinned

#: The human's ankle: its stance ankle in pns (knee-ankle model).
STANCE_ANKLE = "left_ankle"

#: ``HumanControlConfig.socket``: how the human's model treats the socket.
HUMAN_SOCKET_MODELS = ("rigid", "felt-force")


@dc.dataclass
class HumanControlConfig:
    """Output PD gains of the human's feedback linearization (1/s², 1/s)."""

    kp: float = 400.0
    kd: float = 40.0
    #: Update rate (Hz) of the human's torque, held between updates; 0 makes the
    #: controller continuous (recomputed at every integrator stage: exact, slower).
    rate_hz: float = 1000.0
    #: Neuromuscular delay (s) on what the human sees; needs ``rate_hz`` > 0 (the
    #: delay line samples at that rate) and is rounded to whole periods.
    delay_s: float = 0.0
    #: The human's socket model: "rigid" (the interface a constraint, the paper's) or
    #: "felt-force" (the socket wrench it feels fed forward; a compliant plant socket).
    socket: str = "rigid"
    #: PD on the human's stance ankle about its gait curve (knee-ankle gait, pns; N m/rad,
    #: N m s/rad): the stance ankle is not a tracked output (see the module docstring).
    stance_ankle_kp: float = 400.0
    stance_ankle_kd: float = 10.0
    #: Step-to-step walking-speed regulation by torso lean (``control/speed_regulation``;
    #: issue 18, the compliant socket): ``kind: off`` (the default) is the paper's human.
    speed_regulation: SpeedRegulationConfig = dc.field(default_factory=SpeedRegulationConfig)

    def validate(self, path: str) -> None:
        if self.socket not in HUMAN_SOCKET_MODELS:
            raise UserError(f"{path}socket must be one of {', '.join(HUMAN_SOCKET_MODELS)}, "
                            f"not '{self.socket}'")
        if self.rate_hz < 0:
            raise UserError(f"{path}rate_hz must be >= 0 (0 = continuous)")
        if not (self.delay_s >= 0 and math.isfinite(self.delay_s)):
            raise UserError(f"{path}delay_s must be a finite number >= 0, got {self.delay_s}")
        if self.delay_s > 0 and self.rate_hz == 0:
            raise UserError(f"{path}delay_s needs rate_hz > 0 (the delay line samples at "
                            "the human's rate)")

    @property
    def delay_samples(self) -> int:
        """The delay in whole periods of ``rate_hz`` (0 when continuous)."""
        return round(self.delay_s * self.rate_hz) if self.rate_hz > 0 else 0

    def describe(self) -> str:
        """One line for a summary: how the human's law is timed."""
        if self.rate_hz == 0:
            text = "continuous"
        else:
            text = f"held at {self.rate_hz:g} Hz"
            if self.delay_s > 0:
                text += f", {self.delay_samples / self.rate_hz * 1e3:g} ms delay"
            if self.socket != "rigid":
                text += f", socket model: {self.socket}"
        if self.speed_regulation.active:
            text += f", speed regulation: {self.speed_regulation.describe()}"
        return text


class HumanController(LeafSystem):
    """u_r from the full state and the prosthesis torque (held at ``rate_hz``, or
    continuous with feedthrough).

    Inputs: ``x`` (full state), ``u_s`` (prosthesis torque), ``domain``.
    Outputs: ``u_r`` and ``y`` (the human's output errors, for the logs).

    ``model`` is this system's own full-order model (not the plant's);
    ``constraints`` the plant's holonomic constraints per domain
    (``HumanProsthesisPlant.constraints_per_domain``); ``dynamics`` how eq. 1-2 are
    solved (``HUMAN_DYNAMICS``, as the plant's ``PlantConfig.dynamics``).
    """

    def __init__(self, model: PlanarModel,
                 constraints: Mapping[int, list[HolonomicConstraint]], gait: Gait,
                 config: HumanControlConfig, dynamics: str = "drake"):
        super().__init__()
        if dynamics not in HUMAN_DYNAMICS:
            raise UserError(f"human controller dynamics must be one of "
                            f"{', '.join(HUMAN_DYNAMICS)}, not '{dynamics}'")
        self.model, self.constraints, self.config = model, dict(constraints), config
        self.gaits = {i: gait.domain(name).human_part() for i, name in enumerate(DOMAINS)}
        self._r, self._s = model.actuator_split()
        # The stance ankle's row in the domain's outputs and its column in u_r (pns of a
        # knee-ankle gait only): PD, not tracked.
        names = model.actuator_names()
        self._ankle_pd = {}
        for i, name in enumerate(DOMAINS):
            outputs = self.gaits[i].outputs
            if name == "pns" and STANCE_ANKLE in outputs and STANCE_ANKLE in names:
                self._ankle_pd[i] = (outputs.index(STANCE_ANKLE),
                                     [names[c] for c in self._r].index(STANCE_ANKLE))
        self.x_port = self.DeclareVectorInputPort("x", self.model.nq + self.model.nv)
        self.u_s_port = self.DeclareVectorInputPort("u_s", len(self._s))
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self._felt = config.socket == "felt-force"
        if self._felt:   # its model: the stance foot alone, the felt socket wrench on q_f
            self.F_f_port = self.DeclareVectorInputPort("F_f", 3)
            self.constraints = {d: [c for c in cs if not isinstance(c, InterfaceConstraint)]
                                for d, cs in self.constraints.items()}
            self._q_f_v = model.coordinate_indices(InterfaceConstraint().joints)[1]
        self._lean = config.speed_regulation.active
        if self._lean:   # the speed regulator's torso lean on both hips' desired angles
            self.lean_port = self.DeclareVectorInputPort("lean", LEAN_SIZE)
            self._lean_rows = {i: [k for k, j in enumerate(g.outputs) if j in LEAN_JOINTS]
                               for i, g in self.gaits.items()}
        # The felt-force model has no interface rows: no stance-pinned chain, the KKT path.
        self._pinned = (stance_pinned_per_domain(model, self.constraints)
                        if dynamics == "drake" else {})
        n_r, n_out = len(self._r), len(self.gaits[0].outputs)
        if config.rate_hz > 0:
            # Held: state [u_r | y], updated periodically; the delay line of what
            # the human has seen, (t, q, v, u_s, domain), oldest first.
            self._held = self.DeclareDiscreteState(n_r + n_out)
            self._seen = self.DeclareAbstractState(AbstractValue.Make(
                collections.deque(maxlen=config.delay_samples + 1)))
            self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / config.rate_hz, 0.0,
                                                        self._update)
            self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
            def law(c):
                return np.split(c.get_discrete_state(0).get_value(), [n_r])
            prerequisites = {self.xd_ticket()}
        else:
            cache = self.DeclareCacheEntry(
                "feedback linearization", ValueProducer(
                    allocate=lambda: AbstractValue.Make((np.zeros(0), np.zeros(0))),
                    calc=lambda c, value: value.set_value(self._law(c))))
            law = cache.Eval
            prerequisites = {self.all_sources_ticket()}
        self.DeclareVectorOutputPort("u_r", n_r, lambda c, o: o.SetFromVector(law(c)[0]),
                                     prerequisites)
        self.DeclareVectorOutputPort("y", n_out, lambda c, o: o.SetFromVector(law(c)[1]),
                                     prerequisites)

    def outputs(self, q: np.ndarray, v: np.ndarray, domain: int,
                lean: np.ndarray | None = None) -> OutputTerms:
        """The human's output terms, with the speed regulator's lean (``lean``: its port's
        value) on the hips' desired angles when it is on."""
        out = output_terms(self.model, q, v, self.gaits[domain])
        if self._lean and lean is not None:
            out = apply_lean(self.model, q, v, self.gaits[domain], out, lean, domain,
                             self.config.speed_regulation.blend, self._lean_rows[domain])
        return out

    def torque(self, q: np.ndarray, v: np.ndarray, u_s: np.ndarray, domain: int,
               F_f: np.ndarray | None = None, lean: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """u_r and the output errors y of the human's outputs (``F_f``: the felt socket
        wrench, for the ``felt-force`` model; ``lean``: the speed regulator's port)."""
        out = self.outputs(q, v, domain, lean)
        A_u, a = self.affine_response(q, v, domain)
        qdd_drift = A_u[:, self._s] @ u_s + a
        if self._felt:
            qdd_drift = qdd_drift + self._felt_response(q, v, domain, F_f)
        nu = self.output_acceleration(out)
        if domain in self._ankle_pd:
            return self._with_stance_ankle_pd(out, A_u, qdd_drift, nu, domain), out.y
        A = out.J @ A_u[:, self._r]
        return solve(A, nu - out.J @ qdd_drift - out.Jdot_v), out.y

    def _with_stance_ankle_pd(self, out: OutputTerms, A_u: np.ndarray, qdd_drift: np.ndarray,
                              nu: np.ndarray, domain: int) -> np.ndarray:
        """u_r with the stance ankle's torque by PD on its output and the other outputs
        linearized by the other torques (the ankle's torque in their drift)."""
        row, col = self._ankle_pd[domain]
        u_a = -self.config.stance_ankle_kp * out.y[row] - self.config.stance_ankle_kd * \
            out.y_dot[row]
        rows = [i for i in range(len(out.y)) if i != row]
        r = np.asarray(self._r)
        rest = [c for c in range(len(r)) if c != col]
        drift = qdd_drift + A_u[:, r[col]] * u_a
        u = np.zeros(len(r))
        u[col] = u_a
        u[rest] = solve(out.J[rows] @ A_u[:, r[rest]],
                        nu[rows] - out.J[rows] @ drift - out.Jdot_v[rows])
        return u

    def affine_response(self, q: np.ndarray, v: np.ndarray, domain: int
                        ) -> tuple[np.ndarray, np.ndarray]:
        """(A, a) with q̈ = A u + a under the domain's constraints (eq. 1-2), from the
        stance-pinned chain or the KKT reference; once per state (read-only)."""
        pinned = self._pinned.get(domain)
        if pinned is None:
            r = affine_in_torque(self.model, self.constraints[domain], q, v)
            return r.A, r.a
        return self.model.memoized(("pinned affine_in_torque", domain),
                                   lambda: pinned.affine_response(q, v), q, v)

    def _felt_response(self, q: np.ndarray, v: np.ndarray, domain: int,
                       F_f: np.ndarray) -> np.ndarray:
        """q̈ from the felt socket wrench as a generalized force on q_f (eq. 1-2 with the
        stance foot alone): [D −J_hᵀ; J_h 0][q̈; λ] = [S_fᵀ F_f; 0]."""
        tau = np.zeros(self.model.nv)
        tau[self._q_f_v] = F_f
        c = stack(self.model, self.constraints[domain], q, v)
        return solve_kkt(self.model.mass_matrix(q), c.J, tau, np.zeros(c.J.shape[0]))[0]

    def torque_response(self, q: np.ndarray, v: np.ndarray, domain: int,
                        lean: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(K, k) with u_r = K u_s + k: the law of ``torque`` as the affine function
        of the prosthesis torque it is (the same solve, for every u_s at once)."""
        out = self.outputs(q, v, domain, lean)
        A_u, a = self.affine_response(q, v, domain)
        if domain in self._ankle_pd:   # affine in u_s: the law at u_s = 0 and at each unit
            base = self._with_stance_ankle_pd(out, A_u, a, self.output_acceleration(out),
                                              domain)
            K = np.column_stack([self._with_stance_ankle_pd(
                out, A_u, a + A_u[:, self._s] @ e, self.output_acceleration(out), domain) - base
                for e in np.eye(len(self._s))])
            return K, base
        A = out.J @ A_u[:, self._r]
        rhs = np.column_stack([-out.J @ A_u[:, self._s],
                               self.output_acceleration(out) - out.J @ a - out.Jdot_v])
        solved = solve(A, rhs)
        return solved[:, :-1], solved[:, -1]

    def output_acceleration(self, out: OutputTerms) -> np.ndarray:
        """ν = −K_p y − K_d ẏ on the human's outputs."""
        return -self.config.kp * out.y - self.config.kd * out.y_dot

    def _law(self, context) -> tuple[np.ndarray, np.ndarray]:
        x = self.x_port.Eval(context)
        nq = self.model.nq
        domain = int(round(self.domain_port.Eval(context)[0]))
        F_f = self.F_f_port.Eval(context) if self._felt else None
        lean = self.lean_port.Eval(context) if self._lean else None
        return self.torque(x[:nq], x[nq:], self.u_s_port.Eval(context), domain, F_f, lean)

    def _update(self, context, state) -> None:
        """The law on the sample seen ``delay_samples`` periods ago (this one without
        a delay; the oldest there is while the line fills). The initialization
        event and the first periodic one share t = 0: one sample."""
        nq, t = self.model.nq, context.get_time()
        x = self.x_port.Eval(context)
        sample = (t, x[:nq].copy(), x[nq:].copy(), self.u_s_port.Eval(context).copy(),
                  int(round(self.domain_port.Eval(context)[0])),
                  self.F_f_port.Eval(context).copy() if self._felt else None,
                  self.lean_port.Eval(context).copy() if self._lean else None)
        seen = collections.deque(context.get_abstract_state(int(self._seen)).get_value(),
                                 maxlen=self.config.delay_samples + 1)
        if seen and seen[-1][0] == t:
            seen.pop()
        seen.append(sample)
        u_r, y = self.torque(*seen[0][1:])
        state.get_mutable_discrete_state(0).SetFromVector(np.concatenate([u_r, y]))
        state.get_mutable_abstract_state(int(self._seen)).set_value(seen)
