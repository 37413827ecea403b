"""A domain's constrained dynamics (eq. 1-3) computed by Drake's C++: the stance-pinned tree.

In a domain the stance sole does not move and the interface is rigid, so the
full-order model (floating base, interface and stance-foot constraints, η = 10
in the paper's configuration) is a plain open chain rooted at the sole: world →
pin (revolute about y) → stance foot → ... → swing foot, the interface welded.
Drake's articulated-body forward dynamics of that ``MultibodyPlant`` gives the
constrained q̈ of eq. 1-3 without assembling them, and its joint reaction
forces give the multipliers: the weld's is F_f, the pin's λ_g.

``reroot`` builds the chain from the full model's own ``MultibodyPlant`` (so a
perturbed model stays perturbed): every body keeps its frame, mass and
inertia; a joint crossed against its original parent → child direction gets
its frames swapped and its axis negated, so its angle keeps its sign. The map
between the chain and the full model's coordinates is linear except for the
base translation (the hip, a point of the chain):

    q_p = P q + p₀,   q̇_p = P q̇,
    q̈ = S q̈_p + (rows base_x, base_z) a_hip − 2α e_v − α² e_p,

with e_p, e_v the base's position and velocity off the chart (zero on the
constraint manifold; α the plant's Baumgarte rate pulls them back, as the
reference path's Baumgarte terms pull h and J_h q̇ back).
"""

from __future__ import annotations

import collections
import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JacobianWrtVariable,
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    WeldJoint,
)

from drake_prosthesis.common.linalg import solve
from drake_prosthesis.models.names import BASE_JOINTS, INTERFACE_JOINTS, SOCKET_FRAME, XZ
from drake_prosthesis.plant.planar_model import PlanarModel

PIN = "stance_pin"
#: A frame's origin (a constant offset for Drake's point queries).
_ORIGIN = np.zeros(3)
#: The force-reading sliders under the pin (``reroot(..., sliders=True)``).
SLIDERS = ("ground_x", "ground_z")
#: The body whose origin is the floating base's (x, z): the hip.
TORSO = "torso"


def _joints_from(src: MultibodyPlant, root_body: str) -> list[tuple]:
    """The joints of ``src`` but its floating base, breadth first from ``root_body``:
    (joint, True when it is traversed parent → child)."""
    edges = collections.defaultdict(list)
    joints = [src.get_joint(i) for i in src.GetJointIndices()]
    for j in (j for j in joints if j.name() not in BASE_JOINTS):
        edges[j.parent_body().name()].append(j)
        edges[j.child_body().name()].append(j)
    order, seen, queue = [], {root_body}, collections.deque([root_body])
    while queue:
        name = queue.popleft()
        for j in edges[name]:
            other = j.child_body().name() if j.parent_body().name() == name else \
                j.parent_body().name()
            if other not in seen:
                seen.add(other)
                order.append((j, name == j.parent_body().name()))
                queue.append(other)
    return order


def _add_joint(dst: MultibodyPlant, j, forward: bool, bodies: dict, weld: tuple[str, ...]):
    """``j`` of the source between its bodies' copies, possibly reversed or welded."""
    X_PF = j.frame_on_parent().GetFixedPoseInBodyFrame()
    X_CM = j.frame_on_child().GetFixedPoseInBodyFrame()
    P, C = bodies[j.parent_body().name()], bodies[j.child_body().name()]
    if forward:
        a, X_a, b, X_b, sign = P, X_PF, C, X_CM, 1.0
    else:
        a, X_a, b, X_b, sign = C, X_CM, P, X_PF, -1.0
    F = dst.AddFrame(FixedOffsetFrame(f"{j.name()}_inboard", a.body_frame(), X_a))
    M = dst.AddFrame(FixedOffsetFrame(f"{j.name()}_outboard", b.body_frame(), X_b))
    if j.name() in weld:          # held at its zero: F and M coincide
        dst.AddJoint(WeldJoint(j.name(), F, M, RigidTransform()))
    elif j.type_name() == "revolute":
        dst.AddJoint(RevoluteJoint(j.name(), F, M, sign * np.asarray(j.revolute_axis())))
    elif j.type_name() == "weld":
        X_FM = j.X_FM() if forward else j.X_FM().inverse()
        dst.AddJoint(WeldJoint(j.name(), F, M, X_FM))
    else:
        raise ValueError(f"cannot re-root joint {j.name()} of type {j.type_name()}")


def reroot(src: MultibodyPlant, root_body: str, sliders: bool = False,
           weld: tuple[str, ...] = (), pin_actuator: str | None = None) -> MultibodyPlant:
    """The tree of ``src`` without its floating base, hung from the world at ``root_body``.

    Joints named in ``weld`` become welds at their zero (the interface q_f = 0).
    With ``sliders`` the pin sits on two prismatic joints (world x, z): held at
    rest, their generalized forces are the ground's force on the foot. With
    ``pin_actuator`` the pin gets an actuator of that name after ``src``'s (the
    ground's moment on a flat foot, ``gait_design.ankle_gait``).
    """
    order = _joints_from(src, root_body)
    dst = MultibodyPlant(0.0)
    bodies = {}
    for name in [root_body] + [
            (j.child_body() if fwd else j.parent_body()).name() for j, fwd in order]:
        body = src.GetBodyByName(name)
        bodies[name] = dst.AddRigidBody(name, body.default_spatial_inertia())
    pin_parent = dst.world_frame()
    if sliders:
        sx = dst.AddRigidBody(f"{SLIDERS[0]}_link", SpatialInertia.Zero())
        sz = dst.AddRigidBody(f"{SLIDERS[1]}_link", SpatialInertia.Zero())
        dst.AddJoint(PrismaticJoint(SLIDERS[0], dst.world_frame(), sx.body_frame(),
                                    [1.0, 0.0, 0.0]))
        dst.AddJoint(PrismaticJoint(SLIDERS[1], sx.body_frame(), sz.body_frame(),
                                    [0.0, 0.0, 1.0]))
        pin_parent = sz.body_frame()
    pin = dst.AddJoint(RevoluteJoint(PIN, pin_parent, bodies[root_body].body_frame(),
                                     [0.0, 1.0, 0.0]))
    for j, forward in order:
        _add_joint(dst, j, forward, bodies, weld)
    for i in src.GetJointActuatorIndices():
        act = src.get_joint_actuator(i)
        dst.AddJointActuator(act.name(), dst.GetJointByName(act.joint().name()),
                             act.effort_limit())
    if pin_actuator is not None:
        dst.AddJointActuator(pin_actuator, pin)
    dst.Finalize()
    return dst


@dc.dataclass(frozen=True)
class PinnedSolution:
    """q̈ of the full model (eq. 1-3) from the chain, and the chain's state it came from."""

    vdot: np.ndarray
    q_p: np.ndarray
    v_p: np.ndarray
    u: np.ndarray
    external: np.ndarray | None


class StancePinnedDynamics:
    """Eq. 1-3 of one domain by Drake: the full model's chain pinned at ``stance_sole``.

    ``solve`` is the fast path of ``HumanProsthesisPlant`` (its derivatives);
    ``multipliers`` gives F_f and λ_g from Drake's joint reaction forces.
    """

    def __init__(self, model: PlanarModel, stance_sole: str):
        self.model = model
        self.plant = reroot(model.plant, stance_sole, weld=INTERFACE_JOINTS)
        self.context = self.plant.CreateDefaultContext()
        self._torso = self.plant.GetBodyByName(TORSO)
        self._sole = self.plant.GetBodyByName(stance_sole)
        self._pin = self.plant.GetJointByName(PIN)
        self._weld, self._weld_sign = self._socket_weld()
        self._map(model, stance_sole)
        self._base = [model.v_index(n) for n in BASE_JOINTS]
        self._base_xz = np.array(self._base[:2])
        names = model.joint_names()
        self._interface = np.array([model.v_index(n) for n in INTERFACE_JOINTS
                                    if n in names])
        self._u = self.plant.get_actuation_input_port().FixValue(
            self.context, np.zeros(self.plant.num_actuators()))
        self._tau = self.plant.get_applied_generalized_force_input_port().FixValue(
            self.context, np.zeros(self.plant.num_velocities()))
        self._push = self.plant.get_applied_spatial_force_input_port().FixValue(
            self.context, AbstractValue.Make([self._base_force(np.zeros(model.nv))]))
        self._pushed = False   # an external force is set in the context
        self._vdot_port = self.plant.get_generalized_acceleration_output_port()
        self._B = self.plant.MakeActuationMatrix()
        self._affine_context = self.plant.CreateDefaultContext()

    def _map(self, model: PlanarModel, stance_sole: str) -> None:
        """P, p₀ (q_p = P q + p₀) and S (q̈ = S q̈_p + base rows), constant matrices."""
        n_p, nv = self.plant.num_velocities(), model.nv
        self.P = np.zeros((n_p, nv))
        self.S = np.zeros((nv, n_p))
        q0 = np.zeros(model.nq)
        for i in range(n_p):
            joint = self._joint_at(i)
            if joint == PIN:   # the stance sole's pitch: a fixed sum of the angles
                self.P[i] = model.frame_twist_jacobian(q0, stance_sole)[2]
            else:
                self.P[i, model.v_index(joint)] = 1.0
                self.S[model.v_index(joint), i] = 1.0
        self.p0 = np.zeros(n_p)
        self.p0[list(map(self._joint_at, range(n_p))).index(PIN)] = model.frame_pitch(
            q0, stance_sole)
        ctx = self.plant.CreateDefaultContext()
        W = self.plant.world_frame()
        J = self.plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, self._torso.body_frame(), np.zeros(3), W, W)
        self._joints = self.S.copy()    # the joint rows alone (their torques copy)
        self.S[model.v_index(BASE_JOINTS[2])] = J[1]     # the torso's pitch, linear in q_p

    def _joint_at(self, index: int) -> str:
        for i in self.plant.GetJointIndices():
            j = self.plant.get_joint(i)
            if j.num_velocities() == 1 and j.velocity_start() == index:
                return j.name()
        raise KeyError(index)

    def _socket_weld(self):
        """The interface weld on the socket's side, and +1 when its child is the socket
        (the reaction is then the wrench on the prosthesis), −1 when reversed."""
        for name in INTERFACE_JOINTS:
            if not self.plant.HasJointNamed(name):
                continue
            j = self.plant.GetJointByName(name)
            if SOCKET_FRAME in (j.child_body().name(), j.parent_body().name()):
                return j, (1.0 if j.child_body().name() == SOCKET_FRAME else -1.0)
        raise ValueError("the model has no interface joint at the socket")

    def _set(self, q_p: np.ndarray, v_p: np.ndarray, u: np.ndarray,
             external: np.ndarray | None) -> None:
        self.plant.SetPositions(self.context, q_p)
        self.plant.SetVelocities(self.context, v_p)
        self._u.GetMutableData().get_mutable_value().SetFromVector(u)
        if external is None and not self._pushed:
            return
        self._pushed = external is not None
        ext = np.zeros(self.model.nv) if external is None else external
        self._tau.GetMutableData().get_mutable_value().SetFromVector(self._joints.T @ ext)
        self._push.GetMutableData().set_value([self._base_force(ext)])

    def _base_force(self, external: np.ndarray) -> ExternallyAppliedSpatialForce:
        """The full model's generalized force on its floating base as what it is: a force
        (base_x, base_z) at the torso origin and a moment (base_pitch) on the torso."""
        f = ExternallyAppliedSpatialForce()
        f.body_index = self._torso.index()
        f.p_BoBq_B = np.zeros(3)
        bx, bz, bp = self._base
        f.F_Bq_W = SpatialForce([0.0, external[bp], 0.0], [external[bx], 0.0, external[bz]])
        return f

    def solve(self, q: np.ndarray, v: np.ndarray, u: np.ndarray, anchor: np.ndarray,
              baumgarte_rate: float = 0.0, external: np.ndarray | None = None
              ) -> PinnedSolution:
        """The full model's q̈ of eq. 1-3 (with the base pulled back onto the chart)."""
        q_p, v_p = self.P @ q + self.p0, self.P @ v
        self._set(q_p, v_p, u, external)
        vdot = self.S @ self._vdot_port.Eval(self.context)
        a_base = self.plant.EvalBodySpatialAccelerationInWorld(
            self.context, self._torso).translational()[::2]
        if baumgarte_rate > 0.0:
            p = self.plant.EvalBodyPoseInWorld(self.context, self._torso).translation()
            w = self.plant.EvalBodySpatialVelocityInWorld(self.context, self._torso)
            e_p = q[self._base_xz] - p[::2] - anchor
            e_v = v[self._base_xz] - w.translational()[::2]
            a_base = a_base - 2.0 * baumgarte_rate * e_v - baumgarte_rate ** 2 * e_p
        vdot[self._base_xz] = a_base
        return PinnedSolution(vdot, q_p, v_p, u, external)

    def affine_response(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A, a) with the full model's q̈ = A u + a under the domain's constraints (eq. 1-2,
        no Baumgarte terms, no external force): what ``dynamics.affine_in_torque`` gives
        from the KKT system, here from the chain's own C++ terms,

            M_p q̈_p + C_p = B_p u,   q̈ = S q̈_p + (rows base_x, base_z) (J_hip q̈_p + J̇_hip q̇_p),

        one n_p × n_p solve for every column of u and the drift at once (no F_f, λ_g).
        The chain's actuators are the full model's, in its order (``reroot``).
        """
        ctx, W = self._affine_context, self.plant.world_frame()
        self.plant.SetPositions(ctx, self.P @ q + self.p0)
        self.plant.SetVelocities(ctx, self.P @ v)
        M = self.plant.CalcMassMatrix(ctx)
        C = self.plant.CalcBiasTerm(ctx) - self.plant.CalcGravityGeneralizedForces(ctx)
        frame = self._torso.body_frame()
        J_hip = self.plant.CalcJacobianTranslationalVelocity(
            ctx, JacobianWrtVariable.kV, frame, _ORIGIN, W, W)[::2]
        Jdot_v_hip = self.plant.CalcBiasTranslationalAcceleration(
            ctx, JacobianWrtVariable.kV, frame, _ORIGIN, W, W)[::2, 0]
        rhs = np.empty((M.shape[0], self._B.shape[1] + 1))
        rhs[:, :-1], rhs[:, -1] = self._B, -C
        vdot_p = solve(M, rhs)
        out = self.S @ vdot_p
        out[self._base_xz] = J_hip @ vdot_p
        out[self._base_xz, -1] += Jdot_v_hip
        return out[:, :-1], out[:, -1]

    def multipliers(self, sol: PinnedSolution) -> tuple[np.ndarray, np.ndarray]:
        """(F_f, λ_g) of eq. 3 at ``sol``'s state: the socket weld's reaction (the wrench
        on the prosthesis at the socket, socket frame) and the pin's (world x, z)."""
        self._set(sol.q_p, sol.v_p, sol.u, sol.external)
        reactions = self.plant.get_reaction_forces_output_port().Eval(self.context)
        F = reactions[int(self._weld.index())]
        F_f = self._weld_sign * np.array([F.translational()[0], F.translational()[2],
                                          F.rotational()[1]])
        if sol.external is not None and len(self._interface):
            F_f = F_f - sol.external[self._interface]   # a generalized force on q_f
        G = reactions[int(self._pin.index())]
        R = self.plant.EvalBodyPoseInWorld(self.context, self._sole).rotation()
        lam_g = (R.matrix() @ G.translational())[XZ]
        return F_f, lam_g
