"""A planar (x-z, pitch about y) model loaded into a continuous MultibodyPlant.

The plant is the model the dynamics are read from; it is never stepped.
``PlanarModel`` keeps one plant context, created once and set to each
query's state, and looks coordinates, actuators and points up by name.

Every state-dependent quantity (D, H, a point's position, Jacobian and bias)
is computed by Drake at most once per state: ``set_state`` to a new state
clears a small memo, so the phase variable, the stance-foot constraint, the
human controller and the oracle that ask for the same sole Jacobian at the
same state share one Drake call. Memoized arrays are returned read-only.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

#: Rows of a 3-D translational vector kept in the sagittal plane.
XZ = [0, 2]
#: Row of a 3-D angular vector for pitch.
PITCH = 1


#: A frame's origin (a constant offset for Drake's point queries).
_ORIGIN = np.zeros(3)
_ORIGIN.flags.writeable = False


def _read_only(value):
    """``value`` (an array, or a tuple of them) with its arrays made read-only."""
    for item in value if isinstance(value, tuple) else (value,):
        if isinstance(item, np.ndarray):
            item.flags.writeable = False
    return value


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
        self._q = np.full(self.nq, np.nan)
        self._v = np.full(self.nv, np.nan)
        self._frames: dict = {}
        self._memo: dict[Hashable, Any] = {}
        self._state_key: tuple[bytes, bytes] | None = None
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

    def frame(self, name: str):
        if name not in self._frames:
            self._frames[name] = self.plant.GetFrameByName(name)
        return self._frames[name]

    # --- state -------------------------------------------------------------
    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        """Sets the shared plant context; a no-op when the state is unchanged."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        key = (q.tobytes(), v.tobytes())  # exact comparison, cheaper than array_equal
        if key != self._state_key:
            self._state_key = key
            self._q, self._v = q.copy(), v.copy()
            self.plant.SetPositions(self.context, self._q)
            self.plant.SetVelocities(self.context, self._v)
            self._memo.clear()

    def invalidate(self) -> None:
        """Forgets the state; call after writing ``self.context`` directly."""
        self._state_key = None
        self._memo.clear()

    def memoized(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        """``compute()`` at the current state, computed once until the state changes.

        Arrays (also inside a tuple) are made read-only, so that a caller cannot
        alter what the next caller at the same state receives.
        """
        try:
            return self._memo[key]
        except KeyError:
            value = self._memo[key] = _read_only(compute())
            return value

    # --- dynamics terms (paper eq. 1) ----------------------------------------
    def mass_matrix(self) -> np.ndarray:
        """D(q) (read-only)."""
        return self.memoized("D", lambda: self.plant.CalcMassMatrix(self.context))

    def bias(self) -> np.ndarray:
        """H(q, q̇): Coriolis, centrifugal and gravity terms, D q̈ + H = B u + ...
        (read-only)."""
        return self.memoized("H", lambda: self.plant.CalcBiasTerm(self.context)
                             - self.plant.CalcGravityGeneralizedForces(self.context))

    def energy(self) -> float:
        return (self.plant.CalcKineticEnergy(self.context)
                + self.plant.CalcPotentialEnergy(self.context))

    def kinetic_energy(self) -> float:
        return self.plant.CalcKineticEnergy(self.context)

    # --- points ------------------------------------------------------------
    def point_position(self, frame: str, offset=None) -> np.ndarray:
        """(x, z) of a point fixed in ``frame`` (its origin, or ``offset`` in it), in
        the world."""
        if offset is not None:
            return self.plant.CalcPointsPositions(self.context, self.frame(frame),
                                                  np.asarray(offset, float), self.world)[XZ, 0]
        kinematics = self._memo.get(("kinematics", frame))
        if kinematics is not None:
            return kinematics[0].copy()
        return self.memoized(("p", frame), lambda: self.plant.CalcPointsPositions(
            self.context, self.frame(frame), _ORIGIN, self.world)[::2, 0]).copy()

    def point_kinematics(self, frame: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, z), the rows x, z of ∂p/∂q̇ and J̇ q̇ of the frame origin, in the world.

        One memo entry for the three (read-only; computed once per state): the
        phase variable, the stance-foot constraint and J̄_h all need them.
        """
        key = ("kinematics", frame)
        if key not in self._memo:
            F, c, W = self.frame(frame), self.context, self.world
            p = self.plant.CalcPointsPositions(c, F, _ORIGIN, W)
            J = self.plant.CalcJacobianTranslationalVelocity(c, JacobianWrtVariable.kV, F,
                                                             _ORIGIN, W, W)
            a = self.plant.CalcBiasTranslationalAcceleration(c, JacobianWrtVariable.kV, F,
                                                             _ORIGIN, W, W)
            self._memo[key] = _read_only((p[::2, 0], J[::2], a[::2, 0]))  # rows x, z
        return self._memo[key]

    def point_jacobian(self, frame: str, axes: str = "xz") -> np.ndarray:
        """Rows of ∂p/∂q̇ for the frame origin along world ``axes``."""
        return self.point_kinematics(frame)[1][_xz_rows(axes)]

    def point_bias_acceleration(self, frame: str, axes: str = "xz") -> np.ndarray:
        """J̇ q̇ for the frame origin along world ``axes``."""
        return self.point_kinematics(frame)[2][_xz_rows(axes)]

    def point_velocity(self, frame: str, axes: str = "xz") -> np.ndarray:
        return self.point_jacobian(frame, axes) @ self._v

    def frame_pitch(self, frame: str) -> float:
        """Pitch of ``frame`` about world +y (the base-pitch convention)."""
        R = self.plant.CalcRelativeRotationMatrix(self.context, self.world, self.frame(frame))
        m = R.matrix()
        return float(np.arctan2(m[0, 2], m[0, 0]))

    def frame_twist_jacobian(self, frame: str, expressed_in: str | None = None) -> np.ndarray:
        """Rows (v_x, v_z, ω_y) of the frame's spatial velocity Jacobian.

        Expressed in the world, or in ``expressed_in`` (for wrenches given in
        a body frame, such as F_f in the socket frame).
        """
        E = self.world if expressed_in is None else self.frame(expressed_in)
        J = self.memoized(("twist", frame, expressed_in),
                          lambda: self.plant.CalcJacobianSpatialVelocity(
                              self.context, JacobianWrtVariable.kV, self.frame(frame),
                              _ORIGIN, self.world, E))
        return J[[3, 5, PITCH]]

    def frame_bias_acceleration(self, frame: str) -> np.ndarray:
        """(a_x, a_z, α_y) of the frame origin at zero v̇, in the world."""
        A = self.plant.CalcBiasSpatialAcceleration(
            self.context, JacobianWrtVariable.kV, self.frame(frame), np.zeros(3), self.world,
            self.world)
        return np.array([A.translational()[0], A.translational()[2], A.rotational()[PITCH]])

    def spatial_momentum_about(self, point_xz: np.ndarray) -> np.ndarray:
        """(L_y, p_x, p_z): angular momentum about a world point and linear momentum."""
        p = np.array([point_xz[0], 0.0, point_xz[1]])
        h = self.plant.CalcSpatialMomentumInWorldAboutPoint(self.context, p)
        return np.array([h.rotational()[PITCH], h.translational()[0], h.translational()[2]])
