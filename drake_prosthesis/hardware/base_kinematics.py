"""The base state q̄_B, q̄̇_B from the prosthesis's own sensors (paper §IV, §V).

The paper (§IV, "Simulation Results"): "In practice we calculate the base
coordinates q̄_B, base velocities q̄̇_B, and phase variable τ(x_s) with
inverse kinematics using the knee and ankle data and assuming the foot is
flat on the ground. The swing domain requires an IMU ... This remains for
future work."

**Stance (ps).** The prosthesis sole is fixed on the ground; the estimate
puts it at the world origin. Given the joint angles and rates (encoders)
and the socket's pitch and pitch rate (an IMU on the socket/thigh; or, with
a flat foot, ``flat_foot_pitch`` from the encoders alone):

    q̄_B,xz = −p_sole(q̄_B,pitch, q_s)  with the base at the origin   (forward kinematics)
    J_sole(q̄) q̄̇ = 0  ⇒  q̄̇_B,xz = −J_sole,xz⁻¹ (J_sole,pitch q̄̇_B,pitch + J_sole,s q̇_s)

With a point foot (the paper's simulation: knee only, ankle locked) the
joint encoders do not fix the base pitch, hence the IMU. The estimate equals
the true subsystem state T(x) up to the translation by the true sole
position: the subsystem's dynamics (D̄, H̄, J̄) do not depend on that
translation, nor does the phase variable (a difference of two points).

**Swing (pns).** The socket's position is not observable from the
prosthesis (its reference, the human's stance foot, is not measured): the
base x, z are held at the last stance estimate and their rates are set to
zero; the pitch and its rate are the IMU's. The subsystem's H̄ does not
depend on the base's translational velocity (Galilean invariance), so a
swing law on the knee (PD, or feedback linearization through D̄, H̄) is
unaffected; a velocity difference across this zero is not an acceleration
(the force estimator in pns sees none of the base's translation).
"""

from __future__ import annotations

import numpy as np

from drake_prosthesis.models.names import PROSTHESIS_FOOT, PROSTHESIS_SOLE
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import SubsystemState


def _state(sub: PlanarModel, joints: list[str], joint_q, joint_v, pitch: float,
           pitch_rate: float, base_xz=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    q, v = np.zeros(sub.nq), np.zeros(sub.nv)
    q[sub.q_index("base_x")], q[sub.q_index("base_z")] = base_xz
    q[sub.q_index("base_pitch")] = pitch
    v[sub.v_index("base_pitch")] = pitch_rate
    for joint, qj, vj in zip(joints, np.atleast_1d(joint_q), np.atleast_1d(joint_v),
                             strict=True):
        q[sub.q_index(joint)] = qj
        v[sub.v_index(joint)] = vj
    return q, v


def stance_base_state(sub: PlanarModel, joints: list[str], joint_q, joint_v, pitch: float,
                      pitch_rate: float, sole: str = PROSTHESIS_SOLE) -> SubsystemState:
    """q̄, q̄̇ in prosthesis stance, the sole at the origin (its velocity zero).

    ``joints`` name the encoder joints of ``sub`` (e.g. ["prosthesis_knee"]),
    ``joint_q``/``joint_v`` their angles and rates; ``pitch``/``pitch_rate``
    the socket's pitch about world +y and its rate.
    """
    q, v = _state(sub, joints, joint_q, joint_v, pitch, pitch_rate)
    p_sole = sub.point_position(q, sole)
    q[sub.q_index("base_x")], q[sub.q_index("base_z")] = -p_sole
    J = sub.point_jacobian(q, sole)
    xz = [sub.v_index("base_x"), sub.v_index("base_z")]
    v[xz] = -np.linalg.solve(J[:, xz], J @ v)  # v[xz] is still zero here
    return SubsystemState(q, v)


def swing_base_state(sub: PlanarModel, joints: list[str], joint_q, joint_v, pitch: float,
                     pitch_rate: float, held_base_xz) -> SubsystemState:
    """q̄, q̄̇ in prosthesis swing: base x, z held, their rates zero (not observed)."""
    return SubsystemState(*_state(sub, joints, joint_q, joint_v, pitch, pitch_rate,
                                  tuple(held_base_xz)))


def base_xz(sub: PlanarModel, state: SubsystemState) -> np.ndarray:
    """The base (socket) x, z of a subsystem state."""
    return state.q[[sub.q_index("base_x"), sub.q_index("base_z")]].copy()


def flat_foot_pitch(sub: PlanarModel, joints: list[str], joint_q, joint_v,
                    foot: str = PROSTHESIS_FOOT) -> tuple[float, float]:
    """The base pitch and rate that make ``foot`` level and still in rotation.

    The paper's hardware assumption (§IV): the foot flat on the ground, so
    the socket pitch follows from the knee and ankle encoders alone. In a
    planar chain the foot's pitch is the base pitch plus the joints' signed
    angles (knee about +y, ankle about −y in the generated models: θ_pk − θ_pa),
    so pitch = −(foot pitch at zero base pitch), rate = −(foot rate at zero
    base rate), both read off the model rather than assumed.
    """
    if not sub.has_joint("prosthesis_ankle"):
        raise ValueError("a flat-foot base pitch needs the ankle joint (model without one)")
    q, v = _state(sub, joints, joint_q, joint_v, 0.0, 0.0)
    omega = sub.frame_twist_jacobian(q, foot)[2] @ v
    return -sub.frame_pitch(q, foot), -float(omega)

