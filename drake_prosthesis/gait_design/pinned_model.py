"""A domain's model with its stance foot pinned to the ground (paper §IV, for the gait).

In a domain the stance foot's sole does not move, so the full-order model
(floating base, interface and stance-foot constraints, η = 10) reduces to a
plain open chain rooted at the sole: world → pin (revolute about y at the
sole) → stance foot → stance shank → ... → swing foot, with the interface
welded. That is a MultibodyPlant without constraints — what Drake's
``DirectCollocation`` transcribes (5 DOF, 4 actuators in the paper's
simulation configuration).

The chain is re-rooted from the same generated model
(``generate_urdf(..., weld_interface=True)``) by ``plant.stance_pinned.reroot``, the
same construction the hybrid plant's fast dynamics use: every body keeps its own
frame, mass and inertia, so named frames (``prosthesis_thigh`` = the socket,
``left_sole``, ``torso`` = the hip) mean the same points as in the full model.
A joint crossed against its original parent → child direction gets its frames
swapped and its axis negated, so its angle keeps its sign (hip and knee
flexion positive). The pin's angle is the stance foot's pitch about +y.

The coordinate map to the full model is explicit (:meth:`PinnedModel.to_full`):
joint angles copy by name; the interface q_f is 0; the base pitch (torso
pitch) is a fixed sum of the pinned angles; the base x, z is the torso frame
origin (the hip) in the world, with the sole at ``anchor``.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, InitializeAutoDiff
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from drake_prosthesis.models.generation import generate_urdf
from drake_prosthesis.models.names import INTERFACE_JOINTS, XZ
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.stance_pinned import PIN, SLIDERS, TORSO, reroot


def _welded_source(params: ModelParams, config: str = "sim") -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(
        generate_urdf(params, "human_prosthesis", config, weld_interface=True), "urdf")
    plant.Finalize()
    return plant


def _angle_rows(plant: MultibodyPlant, frames: list[str]) -> dict[str, np.ndarray]:
    """Pitch of each frame as a fixed linear function c·q (rotations about y add)."""
    ctx = plant.CreateDefaultContext()
    rows = {}
    for f in frames:
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV,
                                              plant.GetFrameByName(f), np.zeros(3),
                                              plant.world_frame(), plant.world_frame())
        rows[f] = J[1].copy()
    return rows


@dc.dataclass
class KnotTerms:
    """Values and ∂/∂x of M, g − C, the CoM Jacobian J_c and bias J̇_c q̇ (x, z rows),
    and per frame (x, z, ẋ, ż) of its origin."""

    M: np.ndarray
    dM: np.ndarray
    rhs: np.ndarray
    drhs: np.ndarray
    Jc: np.ndarray
    dJc: np.ndarray
    bc: np.ndarray
    dbc: np.ndarray
    points: dict[str, tuple[np.ndarray, np.ndarray]]


class PinnedModel:
    """The open chain of one domain, pinned at the stance sole ``stance_sole``.

    ``plant`` is the float MultibodyPlant (for DirectCollocation), ``plant_ad``
    its AutoDiffXd copy; position and velocity indices are looked up by joint
    name. All kinematic methods take float or AutoDiffXd arrays.
    """

    def __init__(self, params: ModelParams, stance_sole: str, swing_sole: str,
                 config: str = "sim", pin_actuator: str | None = None):
        """``config`` "full" with ``pin_actuator``: the knee-ankle model whose pin carries
        the ground's moment on the flat stance foot (``ankle_gait``)."""
        self.stance_sole, self.swing_sole = stance_sole, swing_sole
        src = _welded_source(params, config)
        self.plant = reroot(src, stance_sole, pin_actuator=pin_actuator)
        self.context = self.plant.CreateDefaultContext()
        self.plant_ad = self.plant.ToAutoDiffXd()
        self.context_ad = self.plant_ad.CreateDefaultContext()
        sliders = reroot(src, stance_sole, sliders=True)
        self._sliders_ad = sliders.ToAutoDiffXd()
        self._sliders_context = self._sliders_ad.CreateDefaultContext()
        self.nq = self.plant.num_positions()
        self.nv = self.plant.num_velocities()
        self.joint_names = [self._joint_at(i) for i in range(self.nq)]
        self.actuated = [self.plant.get_joint_actuator(i).joint().name()
                         for i in self.plant.GetJointActuatorIndices()]
        self.effort_limits = np.array([self.plant.get_joint_actuator(i).effort_limit()
                                       for i in self.plant.GetJointActuatorIndices()])
        self.B = self.plant.MakeActuationMatrix()
        self.mass = self.plant.CalcTotalMass(self.context)
        rows = _angle_rows(self.plant, [TORSO, swing_sole])
        self.torso_pitch_row = rows[TORSO]
        self.swing_pitch_row = rows[swing_sole]
        self._joints_in_sliders = [sliders.GetJointByName(n).velocity_start()
                                   for n in self.joint_names]
        self._slider_rows = [sliders.GetJointByName(n).velocity_start() for n in SLIDERS]

    def _joint_at(self, index: int) -> str:
        for i in self.plant.GetJointIndices():
            j = self.plant.get_joint(i)
            if j.num_positions() == 1 and j.position_start() == index:
                return j.name()
        raise KeyError(index)

    def q_index(self, joint: str) -> int:
        return self.plant.GetJointByName(joint).position_start()

    # --- contexts for either scalar -----------------------------------------
    def _set(self, q, v=None):
        ad = np.asarray(q).dtype == object
        plant, ctx = (self.plant_ad, self.context_ad) if ad else (self.plant, self.context)
        plant.SetPositions(ctx, np.asarray(q))
        if v is not None:
            v = np.asarray(v)
            if ad and v.dtype != object:
                v = v.astype(AutoDiffXd)
            plant.SetVelocities(ctx, v)
        return plant, ctx

    def point(self, q, frame: str):
        """World (x, z) of a frame origin."""
        plant, ctx = self._set(q)
        p = plant.CalcPointsPositions(ctx, plant.GetFrameByName(frame), np.zeros(3),
                                      plant.world_frame())
        return p[XZ, 0]

    def point_jacobian(self, q, frame: str):
        plant, ctx = self._set(q)
        J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV,
                                                    plant.GetFrameByName(frame), np.zeros(3),
                                                    plant.world_frame(), plant.world_frame())
        return J[XZ]

    def point_state(self, q, v, frame: str):
        """(x, z) and (ẋ, ż) of a frame origin."""
        return self.point(q, frame), self.point_jacobian(q, frame) @ np.asarray(v)

    # --- dynamics -------------------------------------------------------------
    def ground_force(self, q, v, u):
        """Force of the ground on the stance foot (world x, z), by Newton-Euler:
        F = m (a_com − g), a_com = J_com v̇ + J̇_com v, v̇ the forward dynamics."""
        plant, ctx = self._set(q, v)
        M = plant.CalcMassMatrix(ctx)
        rhs = (self.B @ np.asarray(u) + plant.CalcGravityGeneralizedForces(ctx)
               - plant.CalcBiasTerm(ctx))
        vdot = solve(M, rhs)
        W = plant.world_frame()
        Jc = plant.CalcJacobianCenterOfMassTranslationalVelocity(ctx, JacobianWrtVariable.kV,
                                                                 W, W)
        bc = plant.CalcBiasCenterOfMassTranslationalAcceleration(ctx, JacobianWrtVariable.kV,
                                                                 W, W)
        a = Jc @ vdot + bc
        g = plant.gravity_field().gravity_vector()
        return self.mass * (a - g)[XZ]

    def knot_terms(self, x: np.ndarray, frames: tuple[str, ...]) -> KnotTerms:
        """Dynamics and point kinematics at x = (q, q̇), each with its Jacobian
        with respect to x, from one AutoDiffXd pass seeded on x.

        The pass runs on the chain with force-reading sliders under the pin
        (held at rest): its mass matrix and bias hold the pinned M and C in the
        joint block, and m J_c and m J̇_c q̇ in the slider rows; gravity follows
        as m J_cᵀ g. So F_ground = m J_c v̇ + m J̇_c q̇ − m g.
        """
        nq = self.nq
        plant, ctx = self._sliders_ad, self._sliders_context
        idx = self._joints_in_sliders
        z = InitializeAutoDiff(np.asarray(x, float)).ravel()
        zero = AutoDiffXd(0.0)
        q7 = np.array([zero] * plant.num_positions(), dtype=object)
        v7 = np.array([zero] * plant.num_velocities(), dtype=object)
        q7[idx] = z[:nq]
        v7[idx] = z[nq:]
        plant.SetPositions(ctx, q7)
        plant.SetVelocities(ctx, v7)
        W = plant.world_frame()
        M7 = plant.CalcMassMatrix(ctx)
        C7 = plant.CalcBiasTerm(ctx)
        s = self._slider_rows
        points = []
        for f in frames:
            frame = plant.GetFrameByName(f)
            p = plant.CalcPointsPositions(ctx, frame, np.zeros(3), W)[XZ, 0]
            J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV, frame,
                                                        np.zeros(3), W, W)[XZ][:, idx]
            points.append(np.concatenate([p, J @ z[nq:]]))
        n = len(x)

        def split(a):
            a = np.asarray(a)
            flat = a.reshape(-1, 1)
            grad = ExtractGradient(flat)
            if grad.shape[1] != n:
                grad = np.zeros((flat.shape[0], n))
            return (np.array([e.value() for e in flat.ravel()]).reshape(a.shape),
                    grad.reshape(*a.shape, n))

        M, dM = split(M7[np.ix_(idx, idx)])
        C, dC = split(C7[idx])
        mJc, dmJc = split(M7[np.ix_(s, idx)])
        mbc, dmbc = split(C7[s])
        g = np.array([0.0, -9.81])
        rhs, drhs = mJc.T @ g - C, np.einsum("jik,j->ik", dmJc, g) - dC
        m = self.mass
        return KnotTerms(M, dM, rhs, drhs, mJc / m, dmJc / m, mbc / m, dmbc / m,
                         {f: split(pt) for f, pt in zip(frames, points, strict=True)})

    # --- the map to the full-order model -----------------------------------
    def to_full(self, full_names: list[str], q, v=None, anchor=(0.0, 0.0)):
        """Full-model (q, q̇) in ``full_names`` order (PlanarModel.joint_names())."""
        q = np.asarray(q)
        hip = self.point(q, TORSO) + np.asarray(anchor)
        pitch = self.torso_pitch_row @ q
        values = {"base_x": hip[0], "base_z": hip[1], "base_pitch": pitch}
        values.update({n: q[i] for i, n in enumerate(self.joint_names) if n != PIN})
        dtype = object if q.dtype == object else float
        qf = np.array([values.get(n, 0.0) for n in full_names], dtype=dtype)
        if v is None:
            return qf
        return qf, self.full_velocity_map(full_names, q) @ np.asarray(v)

    def full_velocity_map(self, full_names: list[str], q) -> np.ndarray:
        """T(q) = ∂q_full/∂q (so q̇_full = T q̇), rows in ``full_names`` order."""
        q = np.asarray(q)
        J = self.point_jacobian(q, TORSO)
        dtype = object if q.dtype == object else float
        T = np.zeros((len(full_names), self.nv), dtype=dtype)
        for r, name in enumerate(full_names):
            if name == "base_x":
                T[r] = J[0]
            elif name == "base_z":
                T[r] = J[1]
            elif name == "base_pitch":
                T[r] = self.torso_pitch_row
            elif name in INTERFACE_JOINTS:
                T[r] = 0.0
            else:
                T[r] = 0.0
                T[r, self.plant.GetJointByName(name).velocity_start()] = 1.0
        return T

    def from_full(self, full, q: np.ndarray, v: np.ndarray | None = None):
        """(q, q̇) of this chain from a full-model state (a ``PlanarModel``) whose
        stance sole is at rest (the pin angle is the sole's pitch, in (−π, π])."""
        out_q = np.zeros(self.nq)
        out_v = np.zeros(self.nv)
        for i, n in enumerate(self.joint_names):
            if n == PIN:
                out_q[i] = full.frame_pitch(q, self.stance_sole)
                if v is not None:
                    out_v[i] = full.frame_twist_jacobian(q, self.stance_sole)[2] @ v
            else:
                out_q[i] = q[full.q_index(n)]
                if v is not None:
                    out_v[i] = v[full.v_index(n)]
        return (out_q, out_v) if v is not None else out_q


def solve(M, b):
    """M⁻¹ b for float or AutoDiffXd arrays (the derivative by d(M⁻¹b) = M⁻¹(db − dM x))."""
    M, b = np.asarray(M), np.asarray(b)
    if M.dtype != object and b.dtype != object:
        return np.linalg.solve(M, b)
    n = len(b)
    Mv = np.array([[_value(m) for m in row] for row in M])
    bv = np.array([_value(x) for x in b])
    x = np.linalg.solve(Mv, bv)
    ad = [e for e in list(M.ravel()) + list(b) if isinstance(e, AutoDiffXd)]
    nd = max(e.derivatives().size for e in ad)
    dM = np.zeros((n, n, nd))
    db = np.zeros((n, nd))
    if M.dtype == object:
        dM = ExtractGradient(M.reshape(-1, 1)).reshape(n, n, -1) if nd else dM
    if b.dtype == object:
        db = ExtractGradient(b.reshape(-1, 1)) if nd else db
    rhs = db - np.einsum("ijk,j->ik", dM, x)
    dx = np.linalg.solve(Mv, rhs)
    return InitializeAutoDiff(x, dx).ravel()


def _value(x) -> float:
    return x.value() if isinstance(x, AutoDiffXd) else float(x)
