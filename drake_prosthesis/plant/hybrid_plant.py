"""The hybrid human-prosthesis plant as a Drake LeafSystem (paper §II, §IV).

Continuous state x = (q, q̇) of the full-order model; the hybrid part is a
discrete state vector (``HybridState``): the domain (ps = prosthesis stance,
pns = prosthesis non-stance), the stance foot's anchor on the ground, the
step count and a fall flag. In each domain the interface and the stance foot
are holonomic constraints (eq. 1-2). ``PlantConfig.dynamics`` picks how eq. 1-3
are solved, in a cache entry that the derivatives and the F_f / λ_g outputs share:
``drake`` (the default) by Drake's C++ on the domain's stance-pinned chain with the
interface welded (``stance_pinned``: forward dynamics, the joint reaction forces for
F_f and λ_g), ``reference`` by assembling and solving the KKT system of eq. 1-2 in
Python (``dynamics.solve_constrained``). Both give the same q̈, F_f and λ_g on the
constraint manifold (a test checks 1e-8).

Events, in the style of Drake's ``examples/compass_gait``:

* **foot strike** — a witness ``max(z_swing, ℓ_min − (x_swing − x_stance))``
  crossing zero (the swing foot reaches the ground past a minimum step
  length, so mid-swing scuffing cannot fire it); its unrestricted-update
  reset applies the rigid impact map and switches ps ↔ pns.
* **fall** — a witness on the lowest of the hip, the shoulder and the knees
  (hip or torso too low, or a knee on the ground); its reset raises the fall
  flag, which the simulation loop turns into a clean stop.

``PlantConfig.socket`` (``plant.socket``, issue 18): ``kind: rigid`` is the paper's
interface constraint above; ``kind: compliant`` removes the interface rows from the
plant's KKT system and its impact map and puts the spring-damper generalized force of
``plant.socket`` (stiffness, damping, travel limits with stiff end stops) on q_f
instead; ``F_f`` is then that force (same sign and frame). The Drake fast path welds
the interface, so a compliant socket always runs the ``reference`` KKT path
(``HumanProsthesisPlant.dynamics_path`` says which ran). The controllers keep the
rigid-socket model: ``constraints_per_domain`` is the rigid interface and the foot.

``PlantConfig.foot`` (``plant.foot``, issue 18 item 1): ``point`` (the default, the
paper's simulation) pins the stance foot's contact point; ``flat`` holds the stance
foot flat, heel and toe (``flat_foot``, the hardware's assumption; needs the full
model), its strike fires when the lower of heel and toe reaches the ground, and its
impact map stops the whole foot. A flat foot runs the ``reference`` KKT path (the
stance-pinned Drake chain pins a point).
"""


import dataclasses as dc

import numpy as np
from pydrake.common.containers import namedview
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    BasicVector,
    LeafSystem,
    UnrestrictedUpdateEvent,
    ValueProducer,
    WitnessFunctionDirection,
)

from drake_prosthesis.common.errors import UserError

# DOMAINS, PS, PNS are also importable from here (their home is models.names).
from drake_prosthesis.models.names import DOMAINS as DOMAINS
from drake_prosthesis.models.names import PNS, PS
from drake_prosthesis.plant.constraints import InterfaceConstraint, PointContact, stack
from drake_prosthesis.plant.dynamics import ConstrainedSolution, solve_constrained
from drake_prosthesis.plant.flat_foot import FOOT_MODELS, flat_foot_contact, ground_force
from drake_prosthesis.plant.impact_map import impact_map
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.socket import SocketConfig, SocketSpring
from drake_prosthesis.plant.stance_pinned import PinnedSolution, StancePinnedDynamics

HybridState = namedview("HybridState", ["domain", "stance_x", "stance_z", "steps", "fell",
                                        "t_last_impact", "t_fall", "fall_cause"])
_DOMAIN = HybridState._fields.index("domain")
_ANCHOR = slice(HybridState._fields.index("stance_x"), HybridState._fields.index("stance_z") + 1)
#: What a fall is, in the order of ``fall_cause``: the hip (torso frame
#: origin) or the shoulder below the hip limit, or a knee on the ground.
FALL_CAUSES = ("hip too low", "torso too low", "left knee on the ground",
               "prosthesis knee on the ground")
FALL_POINTS = ("shoulder", "left_shank", "prosthesis_shank")
#: How the plant solves eq. 1-3 (``PlantConfig.dynamics``).
DYNAMICS = ("drake", "reference")
#: Which true plant runs (``PlantConfig.kind``): this rigid hybrid one, or the discrete
#: MultibodyPlant with compliant foot contact behind the same ports (``contact_plant``).
PLANT_KINDS = ("hybrid", "multibody-contact")


@dc.dataclass
class PlantConfig:
    """Hybrid-plant settings; defaults reproduce the paper's simulation."""

    #: Foot point that contacts the ground ("sole": point feet).
    contact_point: str = "sole"
    #: Swing foot must be this far ahead of the stance foot for a strike (m).
    min_step_length_m: float = 0.15
    #: Baumgarte rate α (1/s) pulling constraint drift back; 0 disables.
    baumgarte_rate: float = 10.0
    #: A fall: the hip below this fraction of its standing height.
    fall_hip_height_fraction: float = 0.6
    #: How eq. 1-3 are solved: "drake" (Drake's C++ on the stance-pinned chain) or
    #: "reference" (the KKT system assembled in Python); the same physics.
    dynamics: str = "drake"
    #: The true plant: "hybrid" (this one) or "multibody-contact" (``contact_plant``).
    kind: str = "hybrid"
    #: The socket: rigid (the paper's q_f = 0) or a compliant spring-damper (issue 18;
    #: ``plant.socket.kind``; a compliant socket runs the ``reference`` dynamics).
    socket: SocketConfig = dc.field(default_factory=SocketConfig)
    #: The stance foot: "point" (``contact_point`` pinned, the paper's simulation) or
    #: "flat" (heel and toe held, the hardware's flat foot; full model; issue 18).
    foot: str = "point"

    def validate(self, path: str) -> None:
        if self.kind not in PLANT_KINDS:
            raise UserError(f"{path}kind must be one of {', '.join(PLANT_KINDS)}, "
                            f"not '{self.kind}'")
        if self.dynamics not in DYNAMICS:
            raise UserError(f"{path}dynamics must be one of {', '.join(DYNAMICS)}, "
                            f"not '{self.dynamics}'")
        if self.min_step_length_m < 0 or self.baumgarte_rate < 0:
            raise UserError(f"{path}min_step_length_m and baumgarte_rate must be >= 0")
        if not 0 < self.fall_hip_height_fraction < 1:
            raise UserError(f"{path}fall_hip_height_fraction must lie in (0, 1)")
        if self.foot not in FOOT_MODELS:
            raise UserError(f"{path}foot must be one of {', '.join(FOOT_MODELS)}, "
                            f"not '{self.foot}'")
        if self.kind != "hybrid" and self.foot == "flat":
            raise UserError(f"{path}foot flat needs {path}kind hybrid")
        if self.kind != "hybrid" and self.socket.compliant:
            raise UserError(f"{path}socket.kind compliant needs {path}kind hybrid (the "
                            f"{self.kind} plant welds the socket)")


class HumanProsthesisPlant(LeafSystem):
    """The two-domain hybrid plant of the full-order model.

    Inputs: ``u_r`` (human torques, m_r) and ``u_s`` (prosthesis torques, m_s);
    optional ``external_force`` (a generalized force, nv: a disturbance such
    as a push; zero when left unconnected).
    Outputs: ``x`` (q, q̇), ``q``, ``domain`` (0 = ps, 1 = pns), ``F_f``
    (interaction wrench F_x, F_z, M_y on the prosthesis at the socket, socket
    frame), ``lambda_g`` (ground force on the stance foot, world x, z),
    ``constraint_residual`` (max |h|, max |J_h q̇|), ``steps``.
    """

    def __init__(self, model: PlanarModel, config: PlantConfig | None = None):
        super().__init__()
        self.model = model
        self.config = config or PlantConfig()
        names = model.actuator_names()
        self._u_r_idx, self._u_s_idx = (np.array(i, dtype=int) for i in model.actuator_split())
        self.human_actuators = [names[i] for i in self._u_r_idx]
        self.prosthesis_actuators = [names[i] for i in self._u_s_idx]
        self.feet = {PS: f"prosthesis_{self.config.contact_point}",
                     PNS: f"left_{self.config.contact_point}"}
        self.nq, self.nv = model.nq, model.nv

        self._xc = self.DeclareContinuousState(model.nq, model.nv, 0)
        self._xd = self.DeclareDiscreteState(len(HybridState._fields))
        self.u_r_port = self.DeclareVectorInputPort("u_r", len(self.human_actuators))
        self.u_s_port = self.DeclareVectorInputPort("u_s", len(self.prosthesis_actuators))
        # Optional: a generalized force from a disturbance (zero when unconnected).
        self.external_port = self.DeclareVectorInputPort("external_force", model.nv)
        self._solution = self.DeclareCacheEntry(
            "constrained dynamics (eq. 3)",
            ValueProducer(allocate=lambda: AbstractValue.Make(None), calc=self._calc_solution))
        self._multipliers = self.DeclareCacheEntry(
            "F_f and lambda_g (eq. 3)",
            ValueProducer(allocate=lambda: AbstractValue.Make(None),
                          calc=self._calc_multipliers),
            {self._solution.ticket()})
        self.socket = (SocketSpring(self.config.socket) if self.config.socket.compliant
                       else None)
        #: The flat foot's constraint per domain (anchor at the origin), or None (point).
        self.flat_foot = None
        if self.config.foot == "flat":
            try:
                self.flat_foot = {d: flat_foot_contact(model, side, (0.0, 0.0),
                                                       self.config.contact_point)
                                  for d, side in ((PS, "prosthesis"), (PNS, "left"))}
            except ValueError as e:
                raise UserError(f"plant.foot flat: {e}") from None
        self._q_f, self._v_f = (np.array(i, dtype=int) for i in
                                model.coordinate_indices(InterfaceConstraint().joints))
        #: "drake" or "reference": the path eq. 1-3 are solved by (a compliant socket
        #: has no weld for the Drake chain: always the reference KKT system).
        self.dynamics_path = ("reference" if self.socket is not None or self.flat_foot
                              else self.config.dynamics)
        self._pinned = ({d: StancePinnedDynamics(model, self.feet[d]) for d in (PS, PNS)}
                        if self.dynamics_path == "drake" else {})

        xc_only = {self.xc_ticket()}
        self.DeclareVectorOutputPort("x", model.nq + model.nv, self._output_x, xc_only)
        self.DeclareVectorOutputPort("q", model.nq, self._output_q, xc_only)
        self.DeclareVectorOutputPort("domain", 1, self._output_domain, {self.xd_ticket()})
        self.DeclareVectorOutputPort("steps", 1, self._output_steps, {self.xd_ticket()})
        # A compliant socket's F_f is the spring-damper's, a function of the state alone
        # (no feedthrough from the torques: a human may feel it without a loop).
        if self.socket is not None:
            self.DeclareVectorOutputPort("F_f", 3, self._output_F_f, xc_only)
        else:
            self.DeclareVectorOutputPort("F_f", 3, self._output_F_f)
        self.DeclareVectorOutputPort("lambda_g", 2, self._output_lambda_g)
        self.DeclareVectorOutputPort("constraint_residual", 2, self._output_residual)

        self._strike = self.MakeWitnessFunction(
            "foot strike", WitnessFunctionDirection.kPositiveThenNonPositive, self._strike_guard,
            UnrestrictedUpdateEvent(self._impact_reset))
        self._fall = self.MakeWitnessFunction(
            "fall", WitnessFunctionDirection.kPositiveThenNonPositive, self._fall_guard,
            UnrestrictedUpdateEvent(self._fall_reset))
        self.standing_hip_height = self._standing_hip_height()

    # --- state access --------------------------------------------------------
    def hybrid(self, context) -> HybridState:
        return HybridState(context.get_discrete_state(0).get_value().copy())

    def qv(self, context) -> tuple[np.ndarray, np.ndarray]:
        x = context.get_continuous_state_vector().CopyToVector()
        return x[: self.nq], x[self.nq:]

    def torque_vector(self, u_r: np.ndarray, u_s: np.ndarray) -> np.ndarray:
        """u in the model's actuator order (the columns of B) from (u_r, u_s)."""
        u = np.zeros(len(self._u_r_idx) + len(self._u_s_idx))
        u[self._u_r_idx], u[self._u_s_idx] = u_r, u_s
        return u

    def actuation(self, context) -> np.ndarray:
        return self.torque_vector(self.u_r_port.Eval(context), self.u_s_port.Eval(context))

    def stance_constraint(self, domain: int, anchor):
        """The stance foot's constraint: its point pinned at ``anchor``, or (flat foot)
        heel and toe held with the reference point's ground position at ``anchor``."""
        if self.flat_foot is not None:
            return dc.replace(self.flat_foot[domain],
                              anchor=(float(anchor[0]), float(anchor[1])))
        return PointContact(self.feet[domain], tuple(anchor))

    def constraints(self, domain: int, anchor) -> list:
        """The plant's holonomic constraints in a domain: interface (rigid socket only),
        then stance foot."""
        foot = self.stance_constraint(domain, anchor)
        return [foot] if self.socket is not None else [InterfaceConstraint(), foot]

    def constraints_per_domain(self) -> dict[int, list]:
        """Each domain's rigid-socket constraints (interface, then the stance foot
        anchored at the origin): their J_h and J̇_h q̇ (all that feedback linearization
        needs) do not depend on the anchor, so a controller can hold these. With a
        compliant socket this is the controllers' model, not the plant's."""
        return {d: [InterfaceConstraint(), self.stance_constraint(d, (0.0, 0.0))]
                for d in (PS, PNS)}

    def socket_force(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The compliant socket's F_f (its generalized force on q_f) at (q, q̇)."""
        return self.socket.force(q[self._q_f], v[self._v_f])

    def set_initial_state(self, context, q: np.ndarray, v: np.ndarray, domain: int) -> None:
        """Sets (q, q̇) and anchors the stance foot where it is."""
        context.SetContinuousState(np.concatenate([q, v]))
        h = HybridState(np.zeros(len(HybridState._fields)))
        h.domain = domain
        h.stance_x, h.stance_z = self.model.point_position(q, self.feet[domain])
        context.SetDiscreteState(0, h[:])

    def _standing_hip_height(self) -> float:
        """Hip above the sole with every joint at zero (standing straight)."""
        q = np.zeros(self.nq)
        return float(self.model.point_position(q, "torso")[1]
                     - self.model.point_position(q, self.feet[PS])[1])

    # --- dynamics ------------------------------------------------------------
    def _calc_solution(self, context, value) -> None:
        x = context.get_continuous_state_vector().CopyToVector()
        q, v = x[: self.nq], x[self.nq:]
        h = context.get_discrete_state(0).get_value()     # read only, not copied
        domain, anchor = int(h[_DOMAIN]), h[_ANCHOR].copy()
        external = (self.external_port.Eval(context) if self.external_port.HasValue(context)
                    else None)
        if self._pinned:
            sol = self._pinned[domain].solve(q, v, self.actuation(context), anchor,
                                             self.config.baumgarte_rate, external)
        else:
            if self.socket is not None:   # the spring-damper on q_f (eq. 1's J_fᵀ F_f)
                tau = np.zeros(self.nv) if external is None else np.array(external)
                tau[self._v_f] += self.socket_force(q, v)
                external = tau
            sol = solve_constrained(self.model, self.constraints(domain, anchor), q, v,
                                    self.actuation(context), self.config.baumgarte_rate,
                                    external)
        value.set_value(sol)

    def solution(self, context) -> ConstrainedSolution | PinnedSolution:
        """q̈ (``.vdot``) of eq. 1-3 at the context's state and inputs."""
        return self._solution.Eval(context)

    def _calc_multipliers(self, context, value) -> None:
        sol = self.solution(context)
        lambda_g = sol.multiplier("lambda_g") if isinstance(sol, ConstrainedSolution) else None
        if self.flat_foot is not None:   # heel x, heel z, toe z: their sum on the foot
            lambda_g = ground_force(lambda_g)
        if self.socket is not None:
            q, v = self.qv(context)
            value.set_value((self.socket_force(q, v), lambda_g))
        elif isinstance(sol, ConstrainedSolution):
            value.set_value((sol.multiplier("F_f"), lambda_g))
        else:
            value.set_value(self._pinned[int(self.hybrid(context).domain)].multipliers(sol))

    def multipliers(self, context) -> tuple[np.ndarray, np.ndarray]:
        """(F_f, λ_g) of eq. 3 at the context's state and inputs."""
        return self._multipliers.Eval(context)

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        vdot = self.solution(context).vdot
        v = context.get_continuous_state_vector().CopyToVector()[self.nq:]
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([v, vdot]))

    # --- outputs -------------------------------------------------------------
    def _output_x(self, context, output: BasicVector) -> None:
        output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

    def _output_q(self, context, output: BasicVector) -> None:
        output.SetFromVector(self.qv(context)[0])

    def _output_domain(self, context, output: BasicVector) -> None:
        output.SetAtIndex(0, self.hybrid(context).domain)

    def _output_steps(self, context, output: BasicVector) -> None:
        output.SetAtIndex(0, self.hybrid(context).steps)

    def _output_F_f(self, context, output: BasicVector) -> None:
        if self.socket is not None:
            output.SetFromVector(self.socket_force(*self.qv(context)))
        else:
            output.SetFromVector(self.multipliers(context)[0])

    def _output_lambda_g(self, context, output: BasicVector) -> None:
        output.SetFromVector(self.multipliers(context)[1])

    def _output_residual(self, context, output: BasicVector) -> None:
        q, v = self.qv(context)
        h = self.hybrid(context)
        c = stack(self.model, self.constraints(int(h.domain), (h.stance_x, h.stance_z)), q, v)
        output.SetFromVector([np.abs(c.h).max(), np.abs(c.J @ v).max()])

    # --- hybrid events -------------------------------------------------------
    def DoGetWitnessFunctions(self, context):
        return [self._strike, self._fall]

    def swing_and_stance(self, context) -> tuple[np.ndarray, np.ndarray]:
        q, _ = self.qv(context)
        h = self.hybrid(context)
        swing = self.model.point_position(q, self.feet[1 - int(h.domain)])
        if self.flat_foot is not None:   # the lower of heel and toe meets the ground
            c = self.flat_foot[1 - int(h.domain)]
            swing[1] = min(self.model.point_position(q, c.heel)[1],
                           self.model.point_position(q, c.toe)[1])
        return swing, np.array([h.stance_x, h.stance_z])

    def _strike_guard(self, context) -> float:
        """≤ 0 when the swing foot is on the ground past the minimum step length."""
        swing, stance = self.swing_and_stance(context)
        return max(swing[1] - stance[1],
                   self.config.min_step_length_m - (swing[0] - stance[0]))

    def _impact_reset(self, context, event, state) -> None:
        q, v_minus = self.qv(context)
        h = self.hybrid(context)
        new = 1 - int(h.domain)
        anchor = self.model.point_position(q, self.feet[new])
        if self.flat_foot is not None:   # on the ground, the heel where it struck
            c = self.flat_foot[new]
            anchor = np.array([self.model.point_position(q, c.heel)[0] - c.heel_dx,
                               h.stance_z])
        result = impact_map(self.model, self.constraints(new, anchor), q, v_minus)
        state.get_mutable_continuous_state().SetFromVector(np.concatenate([q, result.v_plus]))
        h.domain, (h.stance_x, h.stance_z) = new, anchor
        h.steps += 1
        h.t_last_impact = context.get_time()
        state.get_mutable_discrete_state(0).set_value(h[:])

    def fall_margins(self, context) -> np.ndarray:
        """Heights above their limits, in the order of FALL_CAUSES (≤ 0: fallen)."""
        q, _ = self.qv(context)
        hip = self.model.point_position(q, "torso")[1]
        hip_limit = self.config.fall_hip_height_fraction * self.standing_hip_height
        shoulder, left_knee, prosthesis_knee = (self.model.point_position(q, p)[1]
                                                for p in FALL_POINTS)
        return np.array([hip - hip_limit, shoulder - hip_limit, left_knee, prosthesis_knee])

    def _fall_guard(self, context) -> float:
        return float(self.fall_margins(context).min())

    def _fall_reset(self, context, event, state) -> None:
        h = self.hybrid(context)
        h.fell = 1.0
        h.t_fall = context.get_time()
        h.fall_cause = float(np.argmin(self.fall_margins(context)))
        state.get_mutable_discrete_state(0).set_value(h[:])

    def fall_message(self, context) -> str:
        """'fell at t = 0.33 s, step 0 (hip too low)' once fallen, else ''."""
        h = self.hybrid(context)
        if not h.fell:
            return ""
        return (f"fell at t = {h.t_fall:.3f} s, step {int(h.steps)} "
                f"({FALL_CAUSES[int(h.fall_cause)]})")
