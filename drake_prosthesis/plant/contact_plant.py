"""The compliant-contact cross-check plant: a discrete Drake ``MultibodyPlant`` (SAP)
behind the hybrid plant's ports (issue 18, item 3).

The hybrid plant (``hybrid_plant``) is the paper's idealization: the stance foot and
the interface held by holonomic constraints (eq. 1-2), a rigid impact map at foot
strike. Here nothing is idealized but the socket: the same human-prosthesis tree
(the interface q_f welded: the URDF of ``generate_urdf(..., weld_interface=True)``)
is a discrete ``MultibodyPlant`` stepped by Drake's SAP solver, and each foot
touches the ground (the top face of a box, z = 0) through compliant point contact (a small sphere at
the sole point, Hunt-Crossley dissipation, Coulomb friction). There is no guard
and no reset: impacts, double support, slip and bounce are whatever the contact
model makes of them.

The ports are the hybrid plant's, in its coordinates, so the human controller,
the prosthesis and the metrics run unchanged:

* ``x`` = (q, q̇) of the *planar model* (η = 10 in the paper's configuration): the
  welded plant's coordinates by name, the interface q_f = 0, q̇_f = 0;
* ``domain``, ``steps`` from contact: a touchdown detector with hysteresis (a foot
  is loaded above ``touchdown_n``, unloaded below ``liftoff_n``) switches the stance
  leg when the swing foot is loaded past the minimum step length (the hybrid
  guard's ``max(z_swing, ℓ_min − Δx)``, with "on the ground" read from the contact
  force instead of the height);
* ``F_f``: the socket weld's reaction wrench, on the prosthesis partial thigh at
  the socket, socket frame (F_x, F_z, M_y): the sign of the hybrid plant's F_f,
  the multiplier of eq. 3;
* ``lambda_g``: the ground's contact force on the stance foot (world x, z);
* ``constraint_residual``: what the hybrid plant holds at zero and this one does
  not: the stance sole's distance from where it touched down (max |Δx|, |Δz|,
  sinking and slip) and its speed;
* inputs ``u_r``, ``u_s``, ``external_force`` (a generalized force in the planar
  model's coordinates; its interface rows act inside the weld and are dropped).

Timing: the plant steps at ``time_step_s``; every system whose output feeds it
(the human's law, continuous in paper-sim) is therefore sampled at that step. The
detector reads the contact forces of the step just taken, so the domain switches
one step (1 ms) after the contact force crosses its threshold.
"""


import dataclasses as dc

import numpy as np
from pydrake.common.containers import namedview
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    CollisionFilterDeclaration,
    GeometrySet,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.systems.framework import (
    BasicVector,
    Diagram,
    DiagramBuilder,
    LeafSystem,
)

from drake_prosthesis.common.config_io import require_positive
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.models.names import INTERFACE_JOINTS, PNS, PS, SOCKET_FRAME, XZ
from drake_prosthesis.plant.constraints import InterfaceConstraint, PointContact
from drake_prosthesis.plant.hybrid_plant import FALL_CAUSES, FALL_POINTS, HybridState, PlantConfig
from drake_prosthesis.plant.planar_model import PlanarModel

#: Drake's discrete contact approximations that the SAP solver solves.
SAP_APPROXIMATIONS = ("lagged", "similar", "sap")
#: The weld that replaces the interface q_f in ``generate_urdf(weld_interface=True)``.
SOCKET_WELD = "socket_weld"
#: The ground box (x, y, z extent, m): top face at z = 0, far longer than a walk.
GROUND_BOX_M = (200.0, 10.0, 1.0)
#: How much stiffer the floor is than the foot (the foot is the compliant body).
GROUND_STIFFNESS_RATIO = 1e4
#: The touchdown detector's own state: each foot's loaded flag (hysteresis).
DetectorState = namedview("DetectorState", ["left_loaded", "prosthesis_loaded"])


@dc.dataclass
class ContactPlantConfig:
    """Settings of the compliant-contact plant (``plant.kind: multibody-contact``).

    Sources and estimates:

    * ``time_step_s`` 1 ms: Drake's ``MultibodyPlantConfig`` default time step, the rate
      of paper-sim's prosthesis; the body's vertical mode on one foot (k below, 79 kg:
      80 rad/s, a 79 ms period) is resolved 79-fold. A plant step at a controller's
      tick uses the torque held from before that tick's update (Drake updates
      simultaneous events from one state), so the loop has one plant step more delay
      than on the hybrid plant; ``time_step_s`` a fraction of the tick shrinks it.
    * ``approximation`` "lagged": Drake's default discrete contact approximation
      (``MultibodyPlantConfig.discrete_contact_approximation``), solved by SAP, with
      Hunt-Crossley dissipation (``sap`` would use a relaxation time instead).
    * ``point_stiffness_n_per_m`` 5e5 N/m and ``dissipation_s_per_m`` 10 s/m: Drake's own
      choice for this model when a geometry states none (``MultibodyPlant``'s
      ``EstimatePointContactParameters`` from ``MultibodyPlantConfig.penetration_allowance``
      = 1 mm: k = m_max g / δ = 50.85 kg · 9.81 / 1 mm = 4.99e5 N/m, the heaviest body
      being the torso; d = 1 / (δ √(g/δ)) = 10.1 s/m, critical damping of m_max on k).
      The foot then compresses 1.6 mm under the whole body (777 N) and a 0.3 m/s strike
      keeps no rebound (d v = 3 > 1: Hunt-Crossley's force k δ (1 + d δ̇) vanishes on
      the way out). A shod heel is softer (a few mm under body weight), so this is the
      stiff end of plausible; docs/contact_plant.md measures 2e5-1e6 N/m, 2-50 s/m.
    * ``friction`` 0.8 (static = dynamic): rubber sole on a dry floor, ESTIMATE; above
      the 0.6 that the gait was optimized within (``gait_design.optimization``), so
      the gait's stance does not rely on slipping.
    * ``sphere_radius_m`` 5 mm: the point foot made a sphere; its bottom is the sole
      point, so a foot rolling through θ moves its contact by r θ (≤ 3 mm in a stance).
    * ``touchdown_n``, ``liftoff_n``: 5 % and 1 % of the default subject's weight
      (~37 N, ~7 N): a force-sensing foot switch's thresholds, ESTIMATES.
    """

    time_step_s: float = 1e-3
    approximation: str = "lagged"
    point_stiffness_n_per_m: float = 5e5
    dissipation_s_per_m: float = 10.0
    friction: float = 0.8
    sphere_radius_m: float = 0.005
    touchdown_n: float = 37.0
    liftoff_n: float = 7.0

    def validate(self, path: str) -> None:
        if self.approximation not in SAP_APPROXIMATIONS:
            raise UserError(f"{path}approximation must be one of "
                            f"{', '.join(SAP_APPROXIMATIONS)}, not '{self.approximation}'")
        for name in ("time_step_s", "point_stiffness_n_per_m", "friction", "sphere_radius_m",
                     "touchdown_n", "liftoff_n"):
            require_positive(path, name, getattr(self, name))
        if self.dissipation_s_per_m < 0:
            raise UserError(f"{path}dissipation_s_per_m must be >= 0")
        if self.liftoff_n >= self.touchdown_n:
            raise UserError(f"{path}liftoff_n must be below touchdown_n (the hysteresis)")


def describe_plant(plant: PlantConfig, contact: ContactPlantConfig) -> str:
    """One line for a summary: which true plant ran (and, for the contact plant, the
    step that samples every law feeding it, a continuous human's included)."""
    if plant.kind != "multibody-contact":
        return "hybrid (rigid contact and impacts)"
    return (f"multibody-contact ({contact.approximation}, k {contact.point_stiffness_n_per_m:g} "
            f"N/m, d {contact.dissipation_s_per_m:g} s/m, mu {contact.friction:g}; "
            f"time step {contact.time_step_s * 1e3:g} ms, every input sampled at it)")


def build_contact_multibody_plant(builder: DiagramBuilder, welded_urdf: str,
                                  feet: dict[int, str], config: ContactPlantConfig
                                  ) -> MultibodyPlant:
    """The discrete MultibodyPlant of the welded model, its SceneGraph, the ground
    box (top face z = 0) and a contact sphere at each sole point (the two spheres do not
    collide with each other: the model is planar, its legs pass in one plane)."""
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=config.time_step_s, contact_model="point",
        discrete_contact_approximation=config.approximation), builder)
    Parser(plant).AddModelsFromString(welded_urdf, "urdf")
    # A discrete MultibodyPlant clamps its actuation to the URDF's effort limits; the
    # hybrid plant applies what it is given (the prosthesis's motor drive clamps its
    # own), so the human here must not meet a limit the rigid plant's human does not.
    for index in plant.GetJointActuatorIndices():
        plant.get_joint_actuator(index).set_effort_limit(np.inf)
    # Drake combines two point-contact stiffnesses in series (k₁k₂/(k₁+k₂)) and the
    # dissipations weighted by them: a floor GROUND_STIFFNESS_RATIO times stiffer than
    # the foot leaves the contact the foot's (k and d to 1e-4).
    friction = CoulombFriction(config.friction, config.friction)
    foot, ground = ProximityProperties(), ProximityProperties()
    AddContactMaterial(config.dissipation_s_per_m, config.point_stiffness_n_per_m,
                       friction, foot)
    AddContactMaterial(config.dissipation_s_per_m,
                       GROUND_STIFFNESS_RATIO * config.point_stiffness_n_per_m, friction, ground)
    # The ground: a box whose top face is z = 0 (a HalfSpace would do for point
    # contact, but Drake then warns that deformable contact cannot use it).
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.0, 0.0, -0.5]),
                                    Box(*GROUND_BOX_M), "ground", ground)
    spheres = []
    for sole in feet.values():
        spheres.append(plant.RegisterCollisionGeometry(
            plant.GetBodyByName(sole), RigidTransform([0.0, 0.0, config.sphere_radius_m]),
            Sphere(config.sphere_radius_m), f"{sole}_contact", foot))
    plant.Finalize()
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(GeometrySet(spheres)))
    return plant


class ContactAdapter(LeafSystem):
    """The welded MultibodyPlant's signals in the planar model's coordinates, and the
    touchdown detector that makes a domain of contact.

    Inputs ``u_r``, ``u_s``, ``external_force`` (planar model) and the plant's
    ``state``, ``contact_results``, ``reaction_forces``; outputs the hybrid plant's
    ports and ``actuation``, ``applied_generalized_force`` back to the plant.
    """

    def __init__(self, model: PlanarModel, mbp: MultibodyPlant, feet: dict[int, str],
                 plant_config: PlantConfig, config: ContactPlantConfig):
        super().__init__()
        self.model, self.mbp, self.feet = model, mbp, feet
        self.plant_config, self.config = plant_config, config
        names = model.actuator_names()
        u_r_idx, u_s_idx = model.actuator_split()
        self.human_actuators = [names[i] for i in u_r_idx]
        self.prosthesis_actuators = [names[i] for i in u_s_idx]
        by_name = {mbp.get_joint_actuator(a).name(): mbp.get_joint_actuator(a).input_start()
                   for a in mbp.GetJointActuatorIndices()}
        self._act_r = np.array([by_name[n] for n in self.human_actuators], dtype=int)
        self._act_s = np.array([by_name[n] for n in self.prosthesis_actuators], dtype=int)
        # The welded plant's coordinates in the planar model's (by joint name).
        joints = [mbp.get_joint(j) for j in mbp.GetJointIndices()]
        joints = [j for j in joints if j.num_positions() == 1]
        self.q_rows = np.array([model.q_index(j.name()) for j in joints], dtype=int)
        self.v_rows = np.array([model.v_index(j.name()) for j in joints], dtype=int)
        self._mbp_q = np.array([j.position_start() for j in joints], dtype=int)
        self._mbp_v = np.array([j.velocity_start() for j in joints], dtype=int)
        self.nq_mbp, self.nv_mbp = mbp.num_positions(), mbp.num_velocities()
        self._weld = mbp.GetJointByName(SOCKET_WELD)
        if self._weld.child_body().name() != SOCKET_FRAME:
            raise ValueError(f"{SOCKET_WELD}'s child must be {SOCKET_FRAME}")
        self._foot_body = {d: int(mbp.GetBodyByName(s).index()) for d, s in feet.items()}
        self.standing_hip_height = _standing_hip_height(model, feet[PS])

        self.hybrid_index = self.DeclareDiscreteState(len(HybridState._fields))
        self.detector_index = self.DeclareDiscreteState(len(DetectorState._fields))
        self.u_r_port = self.DeclareVectorInputPort("u_r", len(self.human_actuators))
        self.u_s_port = self.DeclareVectorInputPort("u_s", len(self.prosthesis_actuators))
        self.external_port = self.DeclareVectorInputPort("external_force", model.nv)
        self.state_port = self.DeclareVectorInputPort("state", self.nq_mbp + self.nv_mbp)
        self.contact_port = self.DeclareAbstractInputPort(
            "contact_results", mbp.get_contact_results_output_port().Allocate())
        self.reaction_port = self.DeclareAbstractInputPort(
            "reaction_forces", mbp.get_reaction_forces_output_port().Allocate())

        state = {self.state_port.ticket()}
        u = {self.u_r_port.ticket(), self.u_s_port.ticket()}
        self.DeclareVectorOutputPort("actuation", mbp.num_actuated_dofs(), self._actuation, u)
        self.DeclareVectorOutputPort("applied_generalized_force", self.nv_mbp,
                                     self._generalized_force, {self.external_port.ticket()})
        self.DeclareVectorOutputPort("x", model.nq + model.nv, self._output_x, state)
        self.DeclareVectorOutputPort("q", model.nq, self._output_q, state)
        self.DeclareVectorOutputPort("domain", 1, self._output_domain, {self.xd_ticket()})
        self.DeclareVectorOutputPort("steps", 1, self._output_steps, {self.xd_ticket()})
        self.DeclareVectorOutputPort("F_f", 3, self._output_F_f, {self.reaction_port.ticket()})
        self.DeclareVectorOutputPort("lambda_g", 2, self._output_lambda_g,
                                     {self.contact_port.ticket(), self.xd_ticket()})
        self.DeclareVectorOutputPort("foot_forces", 4, self._output_foot_forces,
                                     {self.contact_port.ticket()})
        self.DeclareVectorOutputPort("constraint_residual", 2, self._output_residual,
                                     {self.state_port.ticket(), self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(config.time_step_s, 0.0, self._detect)

    # --- coordinates -----------------------------------------------------------
    def planar_state(self, mbp_state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) of the planar model from the welded plant's state (q_f = 0)."""
        q, v = np.zeros(self.model.nq), np.zeros(self.model.nv)
        q[self.q_rows] = mbp_state[self._mbp_q]
        v[self.v_rows] = mbp_state[self.nq_mbp + self._mbp_v]
        return q, v

    def mbp_state(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The welded plant's state from the planar model's (q, q̇); q_f must be 0."""
        q_f, v_f = (self.model.coordinate_indices(INTERFACE_JOINTS)[i] for i in (0, 1))
        if np.any(np.abs(q[q_f]) > 1e-12) or np.any(np.abs(v[v_f]) > 1e-12):
            raise UserError("the contact plant welds the interface: its q_f and q̇_f must be 0")
        x = np.zeros(self.nq_mbp + self.nv_mbp)
        x[self._mbp_q] = q[self.q_rows]
        x[self.nq_mbp + self._mbp_v] = v[self.v_rows]
        return x

    def qv(self, context) -> tuple[np.ndarray, np.ndarray]:
        x = self.state_port.Eval(context)
        if not np.all(np.isfinite(x)):   # a clean stop: a NaN state aborts Drake's queries
            raise RuntimeError(f"the contact plant's state is not finite at t = "
                               f"{context.get_time():.4f} s")
        return self.planar_state(x)

    def hybrid(self, context) -> HybridState:
        return HybridState(context.get_discrete_state(self.hybrid_index).get_value().copy())

    # --- contact -----------------------------------------------------------------
    def foot_forces(self, context) -> dict[int, np.ndarray]:
        """The ground's force (world x, z) on each foot, by domain whose stance foot it is."""
        results = self.contact_port.Eval(context)
        forces = {d: np.zeros(2) for d in self.feet}
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            f = np.asarray(info.contact_force())[XZ]      # on body B, world
            for d, body in self._foot_body.items():
                if int(info.bodyB_index()) == body:
                    forces[d] += f
                elif int(info.bodyA_index()) == body:
                    forces[d] -= f
        return forces

    def _detect(self, context, discrete_state) -> None:
        """The touchdown detector (hysteresis per foot), the stance switch past the
        minimum step length, and the fall check (the hybrid plant's fall margins)."""
        h = self.hybrid(context)
        det = DetectorState(context.get_discrete_state(self.detector_index).get_value().copy())
        if h.fell:
            return
        forces = self.foot_forces(context)
        for d, field in ((PNS, "left_loaded"), (PS, "prosthesis_loaded")):
            threshold = self.config.liftoff_n if getattr(det, field) else self.config.touchdown_n
            setattr(det, field, float(forces[d][1] > threshold))
        q, _ = self.qv(context)
        t = context.get_time()
        swing = 1 - int(h.domain)
        swing_loaded = det.left_loaded if swing == PNS else det.prosthesis_loaded
        swing_x = self.model.point_position(q, self.feet[swing])[0]
        if swing_loaded and swing_x - h.stance_x >= self.plant_config.min_step_length_m:
            h.domain = swing
            h.stance_x, h.stance_z = self.model.point_position(q, self.feet[swing])
            h.steps += 1
            h.t_last_impact = t
        margins = fall_margins(self.model, q, self.plant_config, self.standing_hip_height)
        if margins.min() <= 0.0:
            h.fell, h.t_fall, h.fall_cause = 1.0, t, float(np.argmin(margins))
        discrete_state.get_mutable_vector(self.hybrid_index).SetFromVector(h[:])
        discrete_state.get_mutable_vector(self.detector_index).SetFromVector(det[:])

    # --- outputs -----------------------------------------------------------------
    def _actuation(self, context, output: BasicVector) -> None:
        u = np.zeros(self.mbp.num_actuated_dofs())
        u[self._act_r] = self.u_r_port.Eval(context)
        u[self._act_s] = self.u_s_port.Eval(context)
        if not np.all(np.isfinite(u)):
            raise RuntimeError(f"the contact plant's torque input is not finite at t = "
                               f"{context.get_time():.4f} s: {u}")
        output.SetFromVector(u)

    def _generalized_force(self, context, output: BasicVector) -> None:
        tau = np.zeros(self.nv_mbp)
        if self.external_port.HasValue(context):
            tau[self._mbp_v] = self.external_port.Eval(context)[self.v_rows]
        output.SetFromVector(tau)

    def _output_x(self, context, output: BasicVector) -> None:
        output.SetFromVector(np.concatenate(self.qv(context)))

    def _output_q(self, context, output: BasicVector) -> None:
        output.SetFromVector(self.qv(context)[0])

    def _output_domain(self, context, output: BasicVector) -> None:
        output.SetAtIndex(0, self.hybrid(context).domain)

    def _output_steps(self, context, output: BasicVector) -> None:
        output.SetAtIndex(0, self.hybrid(context).steps)

    def _output_F_f(self, context, output: BasicVector) -> None:
        """The weld's reaction: the wrench on its child (the socket) at the joint's
        child frame, which is the socket frame (the URDF's joint frame is the child
        link's), expressed in it."""
        F = self.reaction_port.Eval(context)[int(self._weld.index())]
        output.SetFromVector([F.translational()[0], F.translational()[2], F.rotational()[1]])

    def _output_lambda_g(self, context, output: BasicVector) -> None:
        output.SetFromVector(self.foot_forces(context)[int(self.hybrid(context).domain)])

    def _output_foot_forces(self, context, output: BasicVector) -> None:
        f = self.foot_forces(context)
        output.SetFromVector(np.concatenate([f[PS], f[PNS]]))

    def _output_residual(self, context, output: BasicVector) -> None:
        q, v = self.qv(context)
        h = self.hybrid(context)
        foot = self.feet[int(h.domain)]
        drift = self.model.point_position(q, foot) - np.array([h.stance_x, h.stance_z])
        output.SetFromVector([np.abs(drift).max(),
                              np.abs(self.model.point_velocity(q, v, foot)).max()])


def _standing_hip_height(model: PlanarModel, sole: str) -> float:
    """Hip above the sole with every joint at zero (as ``HumanProsthesisPlant``)."""
    q = np.zeros(model.nq)
    return float(model.point_position(q, "torso")[1] - model.point_position(q, sole)[1])


def fall_margins(model: PlanarModel, q: np.ndarray, config: PlantConfig,
                 standing_hip_height: float) -> np.ndarray:
    """Heights above their limits in the order of ``FALL_CAUSES`` (≤ 0: fallen), as
    ``HumanProsthesisPlant.fall_margins``; the ground is at z = 0 here."""
    hip = model.point_position(q, "torso")[1]
    limit = config.fall_hip_height_fraction * standing_hip_height
    shoulder, left_knee, prosthesis_knee = (model.point_position(q, p)[1]
                                            for p in FALL_POINTS)
    return np.array([hip - limit, shoulder - limit, left_knee, prosthesis_knee])


class ContactPlant(Diagram):
    """The welded human-prosthesis ``MultibodyPlant`` with compliant foot contact,
    behind the ports of ``HumanProsthesisPlant`` (module docstring).

    ``model`` is the planar model (the interface URDF) whose coordinates the ports
    use; ``welded_urdf`` the same model's URDF text with the interface welded.
    """

    def __init__(self, model: PlanarModel, welded_urdf: str,
                 plant_config: PlantConfig | None = None,
                 config: ContactPlantConfig | None = None):
        super().__init__()
        self.model = model
        self.plant_config = plant_config or PlantConfig()
        self.contact_config = config or ContactPlantConfig()
        self.feet = {PS: f"prosthesis_{self.plant_config.contact_point}",
                     PNS: f"left_{self.plant_config.contact_point}"}
        builder = DiagramBuilder()
        self.mbp = build_contact_multibody_plant(builder, welded_urdf, self.feet,
                                                 self.contact_config)
        self.mbp.set_name("contact_multibody_plant")
        self.adapter = builder.AddNamedSystem("contact_adapter", ContactAdapter(
            model, self.mbp, self.feet, self.plant_config, self.contact_config))
        a, p = self.adapter, self.mbp
        builder.Connect(p.get_state_output_port(), a.GetInputPort("state"))
        builder.Connect(p.get_contact_results_output_port(), a.GetInputPort("contact_results"))
        builder.Connect(p.get_reaction_forces_output_port(), a.GetInputPort("reaction_forces"))
        builder.Connect(a.GetOutputPort("actuation"), p.get_actuation_input_port())
        builder.Connect(a.GetOutputPort("applied_generalized_force"),
                        p.get_applied_generalized_force_input_port())
        for name in ("u_r", "u_s", "external_force"):
            builder.ExportInput(a.GetInputPort(name), name)
        for name in ("x", "q", "domain", "steps", "F_f", "lambda_g", "foot_forces",
                     "constraint_residual"):
            builder.ExportOutput(a.GetOutputPort(name), name)
        builder.BuildInto(self)
        self.human_actuators = self.adapter.human_actuators
        self.prosthesis_actuators = self.adapter.prosthesis_actuators
        self.nq, self.nv = model.nq, model.nv
        self.standing_hip_height = self.adapter.standing_hip_height

    # --- the hybrid plant's API (sim.simulation, sim.diagram) ---------------------
    def constraints(self, domain: int, anchor) -> list:
        """The holonomic constraints the controllers model a domain with (interface,
        stance foot): this plant does not impose them, its human and oracle assume them."""
        return [InterfaceConstraint(), PointContact(self.feet[domain], tuple(anchor))]

    def constraints_per_domain(self) -> dict[int, list]:
        return {d: self.constraints(d, (0.0, 0.0)) for d in (PS, PNS)}

    def adapter_context(self, context):
        return self.GetSubsystemContext(self.adapter, context)

    def hybrid(self, context) -> HybridState:
        return self.adapter.hybrid(self.adapter_context(context))

    def qv(self, context) -> tuple[np.ndarray, np.ndarray]:
        return self.adapter.qv(self.adapter_context(context))

    def set_initial_state(self, context, q: np.ndarray, v: np.ndarray, domain: int) -> None:
        """Sets the plant to the planar (q, q̇) and the detector to ``domain``, its stance
        foot anchored where it is and loaded."""
        mbp_context = self.GetMutableSubsystemContext(self.mbp, context)
        self.mbp.SetPositionsAndVelocities(mbp_context, self.adapter.mbp_state(q, v))
        adapter_context = self.GetMutableSubsystemContext(self.adapter, context)
        h = HybridState(np.zeros(len(HybridState._fields)))
        h.domain = domain
        h.stance_x, h.stance_z = self.model.point_position(q, self.feet[domain])
        adapter_context.SetDiscreteState(int(self.adapter.hybrid_index), h[:])
        det = DetectorState(np.zeros(len(DetectorState._fields)))
        det.prosthesis_loaded, det.left_loaded = float(domain == PS), float(domain == PNS)
        adapter_context.SetDiscreteState(int(self.adapter.detector_index), det[:])

    def fall_message(self, context) -> str:
        h = self.hybrid(context)
        if not h.fell:
            return ""
        return (f"fell at t = {h.t_fall:.3f} s, step {int(h.steps)} "
                f"({FALL_CAUSES[int(h.fall_cause)]})")
