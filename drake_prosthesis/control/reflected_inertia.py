"""The human's inertia reflected at the socket: the subsystem model of ``id-clf-qp-fest-ri``.

Beyond the paper. Eq. 9 holds 𝓕 fixed over a tick, so the QP's torque
authority ∂q̈̄/∂u_s is that of the light prosthesis alone, pinned at the
foot: 89-111 (knee output, 1/(kg m²)) against 0.2-0.3 in the coupled
closed loop, where the human, rigidly joined at the socket, moves with it
(``experiments.rate_analysis``). This model adds the human's bodies to
eq. 4, from the subject's own parameters (height and weight, the same
anthropometric model the prosthesis is given in the paper):

    q = φ(q̄):  socket pose = q̄_B, human joints q_h = y_d^h(τ(q̄)), interface 0,
    q̇ = Φ q̄̇,   q̈ = Φ q̈̄ + c,
    D̄_aug = D̄ + s (Φᵀ D Φ − D̄),   H̄_aug = H̄ + s (Φᵀ (D c + H) − H̄),

with D, H the full-order model's (eq. 1) and y_d^h the human outputs of the
gait. Φᵀ projects the interface wrench out (the socket is internal to the
augmented body) and keeps Φᵀ B_s = B̄ and J_c Φ = J̄_h. The residual of eq.
11 on this model is then Φᵀ B_r u_r plus what the model misses: the human's
own torques, not the inertial reaction of the human to the prosthesis.

Forms (``ReflectedInertiaConfig.form``):

* ``lumped``: the human bodies as one rigid body welded to the socket in the
  gait's posture at phase ``lumped_phase`` (mid-stance): fixed shape;
* ``rigid``: the same rigid body in the gait's posture at the current phase;
* ``slaved``: the human's joints follow the gait, q_h = y_d^h(τ(q̄)), so that
  q̈_h = y_d^h'(τ) τ̈ + y_d^h''(τ) τ̇²: τ is the prosthesis's own phase, so a
  knee torque that moves τ moves the human's joints too. This is the
  acceleration map of a human whose outputs are feedback-linearized
  (ÿ_h = ν independent of u_s), the paper's human model, but its inertia
  only: Φᵀ keeps the work of the human's torques along the slaved motion,
  Φᵀ B_r u_r, in the residual, and those torques react to u_s;
* ``tracking``: the slaved map, and the equations of motion projected so that
  the human's torques drop out with the interface wrench: with Ψ = [B_r
  J_intᵀ], S = [B_s  J_cᵀ] and Q = (I − S S⁺) Ψ,
      Pᵀ = Φᵀ − Φᵀ Ψ (Qᵀ Ψ)⁻¹ Qᵀ + z̄ wᵀ / (wᵀ Φ z̄),
  so Pᵀ Ψ = 0 and Pᵀ S = Φᵀ S = [B̄  J̄_hᵀ]; the first two terms keep the
  three equations along S (they also map w to Φᵀ w), z̄ ⟂ B̄, J̄_hᵀ and
  w ⟂ Ψ, S (unit) add the fourth equation, scaled so that z̄ᵀ Pᵀ Φ z̄ gains 1
  whatever the singular vectors' signs:
  D̄_aug = Pᵀ D Φ, H̄_aug = Pᵀ (D c + H), with eq. 4's own torque and contact
  columns. This is the coupled closed loop of a human enforcing the gait's
  virtual constraints, its reaction to u_s included (D̄_aug is not symmetric).

``scale`` s multiplies the human's part (1 = the subject's own inertia).
"""


import dataclasses as dc
import math

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.gait.bezier import desired_outputs
from drake_prosthesis.gait.gait_file import DomainGait
from drake_prosthesis.gait.phase_variable import phase
from drake_prosthesis.models.names import (
    BASE_JOINTS,
    INTERFACE_JOINTS,
    PROSTHESIS_JOINTS,
    SOCKET_FRAME,
)
from drake_prosthesis.plant.planar_model import PlanarModel

FORMS = ("lumped", "rigid", "slaved", "tracking")
#: What the -fest-ri stance law does on the ticks after an impact, before the
#: estimator holds a residual of the new stance (``ReflectedInertiaConfig.prior``).
PRIORS = ("pd", "zero", "last-stance")


@dc.dataclass
class ReflectedInertiaConfig:
    """The human's inertia at the socket (``id-clf-qp-fest-ri``): form and scale s."""

    form: str = "tracking"
    scale: float = 1.0
    #: Phase of the fixed posture of the ``lumped`` form.
    lumped_phase: float = 0.5
    #: With no residual yet (the ticks after an impact): "pd", fall back to the
    #: PD law; "zero", solve the QP with 𝓕 = 0 (the augmented model already
    #: carries the human, so its residual is only what the model misses);
    #: "last-stance", solve it with the first residual of the last stance
    #: (the same phase one stride earlier; PD on the first stance of a run).
    prior: str = "pd"

    def validate(self, path: str) -> None:
        if self.form not in FORMS:
            raise UserError(f"unknown {path}form '{self.form}' (valid: {', '.join(FORMS)})")
        if not (self.scale >= 0 and math.isfinite(self.scale)):
            raise UserError(f"{path}scale must be a finite number >= 0, got {self.scale}")
        if self.prior not in PRIORS:
            raise UserError(f"unknown {path}prior '{self.prior}' (valid: {', '.join(PRIORS)})")
        if not 0.0 <= self.lumped_phase <= 1.0:
            raise UserError(f"{path}lumped_phase must lie in [0, 1], got {self.lumped_phase}")


def planar_rotation(angle: float) -> np.ndarray:
    """(x, z) rotation of a pitch ``angle`` about world +y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, s], [-s, c]])


@dc.dataclass
class HumanMap:
    """q = φ(q̄), q̇ = Φ q̄̇ and q̈ = Φ q̈̄ + c at one subsystem state."""

    q: np.ndarray
    v: np.ndarray
    Phi: np.ndarray
    c: np.ndarray


class ReflectedHumanModel(PlanarModel):
    """The prosthesis subsystem model (the same URDF and kinematics) whose D̄ and H̄
    include the human's reflected inertia (module docstring). Stance (ps) only."""

    def __init__(self, sub_urdf, full: PlanarModel, gait_ps: DomainGait,
                 config: ReflectedInertiaConfig):
        super().__init__(sub_urdf)
        self.full, self.config = full, config
        self.gait_ps = gait_ps
        self.human = gait_ps.human_part()
        self._hq, self._hv = full.coordinate_indices(tuple(self.human.outputs))
        joints = [j for j in PROSTHESIS_JOINTS if self.has_joint(j)]
        self._sub_q = [self.q_index(j) for j in (*BASE_JOINTS, *joints)]
        self._sub_v = [self.v_index(j) for j in (*BASE_JOINTS, *joints)]
        self._full_joint_q = [full.q_index(j) for j in joints]
        self._full_joint_v = [full.v_index(j) for j in joints]
        self._full_base_q = [full.q_index(j) for j in BASE_JOINTS]
        self._full_base_v = [full.v_index(j) for j in BASE_JOINTS]

    def human_map(self, q: np.ndarray, v: np.ndarray) -> HumanMap:
        """φ, Φ and c at the subsystem state (q̄, q̄̇) (module docstring)."""
        g = self.human
        ph = phase(self, q, v, g.stance_foot, g.theta_plus, g.theta_minus)
        slaved = self.config.form in ("slaved", "tracking")
        tau = self.config.lumped_phase if self.config.form == "lumped" else ph.tau
        yd, dyd, _ = desired_outputs(g.curves, tau)
        # y_d'' at the nearer end outside [0, 1]: a model continuous in τ, so that
        # a tick straddling τ = 0 or 1 does not put the jump into 𝓕.
        ddyd = g.curves.evaluate(min(max(tau, 0.0), 1.0))[2]
        full, nf = self.full, self.full.nv
        qf = np.zeros(full.nq)
        qf[self._hq] = yd
        qf[self._full_joint_q] = q[self._sub_q[3:]]
        p0, th0 = full.point_position(qf, SOCKET_FRAME), full.frame_pitch(qf, SOCKET_FRAME)
        pitch = q[self._sub_q[2]] - th0
        qf[self._full_base_q[:2]] = q[self._sub_q[:2]] - planar_rotation(pitch) @ p0
        qf[self._full_base_q[2]] = pitch
        J_S = full.frame_twist_jacobian(qf, SOCKET_FRAME)
        base_inv = np.linalg.inv(J_S[:, self._full_base_v])
        A_h = np.outer(dyd, ph.J) if slaved else np.zeros((len(yd), self.nv))
        b_h = ddyd * ph.tau_dot**2 + dyd * ph.Jdot_v if slaved else np.zeros(len(yd))
        Phi = np.zeros((nf, self.nv))
        Phi[self._hv] = A_h
        Phi[self._full_joint_v] = np.eye(self.nv)[self._sub_v[3:]]
        Phi[self._full_base_v] = base_inv @ (np.eye(self.nv)[self._sub_v[:3]]
                                             - J_S[:, self._hv] @ A_h)
        vf = Phi @ v
        c = np.zeros(nf)
        c[self._hv] = b_h
        c[self._full_base_v] = base_inv @ (-J_S[:, self._hv] @ b_h
                                           - full.frame_bias_acceleration(qf, vf, SOCKET_FRAME))
        return HumanMap(qf, vf, Phi, c)

    def _rows(self, m: HumanMap) -> np.ndarray:
        """Φᵀ, or Pᵀ for ``tracking`` (module docstring)."""
        return m.Phi.T if self.config.form != "tracking" else self._tracking_rows(m)

    def _tracking_rows(self, m: HumanMap) -> np.ndarray:
        """Pᵀ (module docstring) at φ(q̄)."""
        full, Phi = self.full, m.Phi
        human, prosthesis = full.actuator_split()
        B_r, B_s = full.B[:, human], full.B[:, prosthesis]
        interface = np.eye(full.nv)[:, [full.v_index(j) for j in INTERFACE_JOINTS]]
        Psi = np.hstack([B_r, interface])
        S = np.hstack([B_s, full.point_jacobian(m.q, self.human.stance_foot).T])
        Q = Psi - S @ np.linalg.lstsq(S, Psi, rcond=None)[0]     # (I − S S⁺) Ψ
        Pt = Phi.T - Phi.T @ Psi @ np.linalg.solve(Q.T @ Psi, Q.T)
        S_bar = Phi.T @ S                                          # [B̄  J̄_hᵀ]
        z_bar = np.linalg.svd(S_bar)[0][:, -1]                     # ⟂ B̄, J̄_hᵀ
        w = np.linalg.svd(np.hstack([Psi, S]))[0][:, -1]           # ⟂ Ψ, S
        return Pt + np.outer(z_bar, w) / (w @ Phi @ z_bar)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """D̄_aug(q̄) = D̄ + s (rows D Φ − D̄) (read-only). Φ and the rows depend on q̄
        only (the map's velocity part is linear in q̄̇)."""
        def compute():
            m = self.human_map(q, np.zeros(self.nv))
            D_red = self._rows(m) @ self.full.mass_matrix(m.q) @ m.Phi
            D_sub = self.subsystem_mass_matrix(q)
            return D_sub + self.config.scale * (D_red - D_sub)
        return self.memoized("reflected D", compute, q)

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """H̄_aug(q̄, q̄̇) = H̄ + s (rows (D c + H) − H̄) (read-only)."""
        def compute():
            m = self.human_map(q, v)
            full = self.full
            H_red = self._rows(m) @ (full.mass_matrix(m.q) @ m.c + full.bias(m.q, m.v))
            H_sub = self.subsystem_bias(q, v)
            return H_sub + self.config.scale * (H_red - H_sub)
        return self.memoized("reflected H", compute, q, v)

    def subsystem_mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """D̄ of the prosthesis alone (eq. 4)."""
        return super().mass_matrix(q)

    def subsystem_bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """H̄ of the prosthesis alone (eq. 4)."""
        return super().bias(q, v)
