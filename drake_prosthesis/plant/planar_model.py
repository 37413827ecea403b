"""A planar (x-z, pitch about y) model loaded into a continuous MultibodyPlant.

The plant is the model the dynamics are read from; it is never stepped.
``PlanarModel`` looks coordinates, actuators and points up by name and
answers every state-dependent query at the state it is given: ``mass_matrix(q)``,
``bias(q, v)``, ``point_kinematics(q, v, frame)``, ... No query depends on an
earlier call, so a system evaluates its own model from its own inputs.

Each quantity is computed by Drake at most once per state: the model keeps
one plant context and two small memos, one for what depends on q alone (D, a
point's position and Jacobian, a frame's pitch) and one for what also depends
on q̇ (H, J̇ q̇); a query at a new q clears both, at the same q and a new q̇
only the second. So the phase variable, the stance-foot constraint and the
QP that ask for the same sole Jacobian at the same state share one Drake
call. Memoized arrays are returned read-only.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from drake_prosthesis.models.names import PITCH, XZ, is_prosthesis

#: A frame's origin (a constant offset for Drake's point queries).
_ORIGIN = np.zeros(3)
_ORIGIN.flags.writeable = False


#: A memo miss (``None`` may be a memoized value).
_MISSING = object()


def _read_only(value):
    """``value`` (an array, or a tuple of them) with its arrays made read-only."""
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    elif isinstance(value, tuple):
        for item in value:
            if isinstance(item, np.ndarray):
                item.flags.writeable = False
    return value


def _cached(memo: dict, key: Hashable, compute: Callable[[], Any]) -> Any:
    """``memo[key]``, computed (and made read-only) if missing."""
    value = memo.get(key, _MISSING)
    if value is _MISSING:
        value = memo[key] = _read_only(compute())
    return value


def _need_v(v: np.ndarray | None, what: str) -> np.ndarray:
    """``v``, refused when None: a q̇-dependent query without q̇ would read whatever
    velocities the model's context last had (and memoize them per q)."""
    if v is None:
        raise ValueError(f"PlanarModel.{what} depends on the velocities: pass v")
    return v


def _xz_rows(axes: str) -> list[int]:
    """Rows of an (x, z) vector for world ``axes`` ("xz" → [0, 1], "z" → [1])."""
    return ["xz".index(a) for a in axes]


class PlanarModel:
    """A MultibodyPlant of one of the generated URDFs, with name lookups."""

    def __init__(self, urdf: Path | str):
        self.urdf = Path(urdf)
        self.plant = MultibodyPlant(0.0)
        Parser(self.plant).AddModels(str(self.urdf))
        self.plant.Finalize()
        self.context = self.plant.CreateDefaultContext()
        self.nq = self.plant.num_positions()
        self.nv = self.plant.num_velocities()
        self.B = self.plant.MakeActuationMatrix()
        self.world = self.plant.world_frame()
        self._frames: dict = {}
        # The context's state (as bytes) and the memos of what depends on q, on (q, v).
        self._q_key: bytes | None = None
        self._v_key: bytes | None = None
        self._memo_q: dict[Hashable, Any] = {}
        self._memo_v: dict[Hashable, Any] = {}
        self._q_index: dict[str, int] = {}
        self._v_index: dict[str, int] = {}
        self._indices: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = {}

    # --- names -------------------------------------------------------------
    def has_joint(self, name: str) -> bool:
        """True when ``name`` is a joint with a coordinate (not a fixed joint)."""
        return (self.plant.HasJointNamed(name)
                and self.plant.GetJointByName(name).num_positions() == 1)

    def q_index(self, joint: str) -> int:
        if joint not in self._q_index:
            self._q_index[joint] = self.plant.GetJointByName(joint).position_start()
        return self._q_index[joint]

    def v_index(self, joint: str) -> int:
        if joint not in self._v_index:
            self._v_index[joint] = self.plant.GetJointByName(joint).velocity_start()
        return self._v_index[joint]

    def coordinate_indices(self, joints: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """The position and velocity indices of ``joints`` (looked up once)."""
        if joints not in self._indices:
            self._indices[joints] = (np.array([self.q_index(j) for j in joints], dtype=int),
                                     np.array([self.v_index(j) for j in joints], dtype=int))
        return self._indices[joints]

    def joint_names(self) -> list[str]:
        """Names of the joints with a coordinate, in coordinate order."""
        joints = [self.plant.get_joint(j) for j in self.plant.GetJointIndices()]
        joints = [j for j in joints if j.num_positions() == 1]
        return [j.name() for j in sorted(joints, key=lambda j: j.position_start())]

    def actuator_names(self) -> list[str]:
        """Actuator names in the order of the columns of B."""
        acts = [self.plant.get_joint_actuator(a) for a in self.plant.GetJointActuatorIndices()]
        return [a.name() for a in sorted(acts, key=lambda a: a.input_start())]

    def actuator_split(self) -> tuple[list[int], list[int]]:
        """The columns of B of the human's actuators (u_r) and of the prosthesis's (u_s)."""
        names = self.actuator_names()
        return ([i for i, n in enumerate(names) if not is_prosthesis(n)],
                [i for i, n in enumerate(names) if is_prosthesis(n)])

    def frame(self, name: str):
        if name not in self._frames:
            self._frames[name] = self.plant.GetFrameByName(name)
        return self._frames[name]

    # --- state -------------------------------------------------------------
    def _at(self, q: np.ndarray, v: np.ndarray | None = None) -> dict[Hashable, Any]:
        """The context set to q (and v), and the memo of what depends on that much.

        Exact comparison of the bytes (cheaper than ``array_equal``): a query at
        the same q and v as the last reuses everything computed there.
        """
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key != self._q_key:
            if not np.all(np.isfinite(q)):   # Drake would abort the process (DRAKE_DEMAND)
                raise ValueError(f"PlanarModel: a non-finite state q = {q}")
            self.plant.SetPositions(self.context, q)
            self._q_key = key
            self._memo_q.clear()
            self._memo_v.clear()
        if v is None:
            return self._memo_q
        v = np.asarray(v, dtype=float)
        key = v.tobytes()
        if key != self._v_key:
            if not np.all(np.isfinite(v)):
                raise ValueError(f"PlanarModel: a non-finite velocity v = {v}")
            self.plant.SetVelocities(self.context, v)
            self._v_key = key
            self._memo_v.clear()
        return self._memo_v

    def context_at(self, q: np.ndarray, v: np.ndarray | None = None):
        """The plant context at q (and v), for a Drake query this class does not wrap.

        Only read it, and only until the next query at another state: it is the
        model's one context. Without ``v`` its velocities are unspecified.
        """
        self._at(q, v)
        return self.context

    def memoized(self, key: Hashable, compute: Callable[[], Any], q: np.ndarray,
                 v: np.ndarray | None = None) -> Any:
        """``compute()`` at q (or at (q, v) when it depends on q̇ too), computed once
        per state.

        Arrays (also inside a tuple) are made read-only, so that a caller cannot
        alter what the next caller at the same state receives.
        """
        return _cached(self._at(q, v), key, compute)   # a miss is common: a new state each
                                                       # integrator stage

    # --- dynamics terms (paper eq. 1) ----------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """D(q) (read-only)."""
        return self.memoized("D", lambda: self.plant.CalcMassMatrix(self.context), q)

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """H(q, q̇): Coriolis, centrifugal and gravity terms, D q̈ + H = B u + ...
        (read-only)."""
        return self.memoized("H", lambda: self.plant.CalcBiasTerm(self.context)
                             - self.plant.CalcGravityGeneralizedForces(self.context), q,
                             _need_v(v, "bias"))

    def energy(self, q: np.ndarray, v: np.ndarray) -> float:
        c = self.context_at(q, _need_v(v, "energy"))
        return self.plant.CalcKineticEnergy(c) + self.plant.CalcPotentialEnergy(c)

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        return self.plant.CalcKineticEnergy(self.context_at(q, _need_v(v, "kinetic_energy")))

    # --- points ------------------------------------------------------------
    def point_position(self, q: np.ndarray, frame: str, offset=None) -> np.ndarray:
        """(x, z) of a point fixed in ``frame`` (its origin, or ``offset`` in it), in
        the world."""
        if offset is not None:
            return self.plant.CalcPointsPositions(self.context_at(q), self.frame(frame),
                                                  np.asarray(offset, float), self.world)[XZ, 0]
        return self._origin(q, frame).copy()

    def _origin(self, q: np.ndarray, frame: str) -> np.ndarray:
        """(x, z) of the frame origin (read-only, once per q)."""
        return self.memoized(("p", frame), lambda: self._calc_origin(frame), q)

    def _origin_jacobian(self, q: np.ndarray, frame: str) -> np.ndarray:
        """Rows x, z of ∂p/∂q̇ of the frame origin (read-only, once per q)."""
        return self.memoized(("J", frame), lambda: self._calc_origin_jacobian(frame), q)

    def _origin_bias(self, q: np.ndarray, v: np.ndarray, frame: str) -> np.ndarray:
        """Rows x, z of J̇ q̇ of the frame origin (read-only, once per (q, v))."""
        return self.memoized(("Jdot_v", frame), lambda: self._calc_origin_bias(frame), q,
                             _need_v(v, "point_bias_acceleration"))

    # The three at the context's state, as Drake computes them.
    def _calc_origin(self, frame: str) -> np.ndarray:
        return self.plant.CalcPointsPositions(self.context, self.frame(frame), _ORIGIN,
                                              self.world)[::2, 0]

    def _calc_origin_jacobian(self, frame: str) -> np.ndarray:
        return self.plant.CalcJacobianTranslationalVelocity(
            self.context, JacobianWrtVariable.kV, self.frame(frame), _ORIGIN, self.world,
            self.world)[::2]

    def _calc_origin_bias(self, frame: str) -> np.ndarray:
        return self.plant.CalcBiasTranslationalAcceleration(
            self.context, JacobianWrtVariable.kV, self.frame(frame), _ORIGIN, self.world,
            self.world)[::2, 0]

    def point_kinematics(self, q: np.ndarray, v: np.ndarray, frame: str
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, z), the rows x, z of ∂p/∂q̇ and J̇ q̇ of the frame origin, in the world.

        Read-only, each computed once per state: the phase variable, the
        stance-foot constraint and J̄_h all need them.
        """
        memo, key = self._at(q, _need_v(v, "point_kinematics")), ("kinematics", frame)
        value = memo.get(key, _MISSING)
        if value is _MISSING:   # the context is at (q, v) now: the parts' memos directly
            value = memo[key] = (
                _cached(self._memo_q, ("p", frame), lambda: self._calc_origin(frame)),
                _cached(self._memo_q, ("J", frame), lambda: self._calc_origin_jacobian(frame)),
                _cached(memo, ("Jdot_v", frame), lambda: self._calc_origin_bias(frame)))
        return value

    def point_jacobian(self, q: np.ndarray, frame: str, axes: str = "xz") -> np.ndarray:
        """Rows of ∂p/∂q̇ for the frame origin along world ``axes``."""
        return self._origin_jacobian(q, frame)[_xz_rows(axes)]

    def point_bias_acceleration(self, q: np.ndarray, v: np.ndarray, frame: str,
                                axes: str = "xz") -> np.ndarray:
        """J̇ q̇ for the frame origin along world ``axes``."""
        return self._origin_bias(q, v, frame)[_xz_rows(axes)]

    def point_velocity(self, q: np.ndarray, v: np.ndarray, frame: str, axes: str = "xz"
                       ) -> np.ndarray:
        return self.point_jacobian(q, frame, axes) @ np.asarray(v, dtype=float)

    def frame_pitch(self, q: np.ndarray, frame: str) -> float:
        """Pitch of ``frame`` about world +y (the base-pitch convention)."""
        R = self.plant.CalcRelativeRotationMatrix(self.context_at(q), self.world,
                                                  self.frame(frame))
        m = R.matrix()
        return float(np.arctan2(m[0, 2], m[0, 0]))

    def frame_twist_jacobian(self, q: np.ndarray, frame: str, expressed_in: str | None = None
                             ) -> np.ndarray:
        """Rows (v_x, v_z, ω_y) of the frame's spatial velocity Jacobian.

        Expressed in the world, or in ``expressed_in`` (for wrenches given in
        a body frame, such as F_f in the socket frame).
        """
        E = self.world if expressed_in is None else self.frame(expressed_in)
        J = self.memoized(("twist", frame, expressed_in),
                          lambda: self.plant.CalcJacobianSpatialVelocity(
                              self.context, JacobianWrtVariable.kV, self.frame(frame),
                              _ORIGIN, self.world, E), q)
        return J[[3, 5, PITCH]]

    def frame_bias_acceleration(self, q: np.ndarray, v: np.ndarray, frame: str) -> np.ndarray:
        """(a_x, a_z, α_y) of the frame origin at zero v̇, in the world."""
        A = self.plant.CalcBiasSpatialAcceleration(
            self.context_at(q, _need_v(v, "frame_bias_acceleration")), JacobianWrtVariable.kV,
            self.frame(frame), _ORIGIN,
            self.world, self.world)
        return np.array([A.translational()[0], A.translational()[2], A.rotational()[PITCH]])

    def spatial_momentum_about(self, q: np.ndarray, v: np.ndarray, point_xz: np.ndarray
                               ) -> np.ndarray:
        """(L_y, p_x, p_z): angular momentum about a world point and linear momentum."""
        p = np.array([point_xz[0], 0.0, point_xz[1]])
        h = self.plant.CalcSpatialMomentumInWorldAboutPoint(
            self.context_at(q, _need_v(v, "spatial_momentum_about")), p)
        return np.array([h.rotational()[PITCH], h.translational()[0], h.translational()[2]])
