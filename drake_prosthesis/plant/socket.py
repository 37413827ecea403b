"""The socket between the residual limb and the prosthesis: rigid or compliant (issue 18).

The full-order model has the interface q_f = (socket_x, socket_z, socket_pitch): two
prismatic joints along the residual limb's (right thigh's) x and z axes and a pitch
joint, the prosthesis's partial thigh (the socket frame) their child. The paper holds
q_f = 0 (a 3-row holonomic constraint whose multiplier is F_f, eq. 1-3). A
``compliant`` socket drops those rows from the plant's KKT system and puts a
spring-damper generalized force on the same coordinates instead,

    F_f = −K q_f − C q̇_f − K_stop (|q_f| − travel)₊ sign(q_f),

which is the same (F_x, F_z, M_y) on the prosthesis at the socket in the socket's
parent (thigh) frame as the rigid multiplier (J_h of the interface rows is the
selector of q_f, so J_hᵀ λ is λ on q_f: the spring's generalized force takes its place
with its sign). The end stops are stiff linear springs beyond the travel limits
(``stop_stiffness_ratio`` × K), conservative, so that with C = 0 and no actuation the
energy ½ q̇ᵀ D q̇ + V_g + ½ Σ K q_f² + ½ Σ K_stop (|q_f| − travel)₊² is conserved.

Default values: MuJoCo's MyoLeg-OSL model (the issue's literature values) has a
socket *piston* joint along the limb, 2e4 N/m, 1e4 N s/m, ±35 mm, and rotational
joints of 350 N m/rad, 175 N m s/rad, ±7°. In this planar model:

* z (``socket_z``, along the thigh) is the piston: 2e4 N/m, 1e4 N s/m, ±35 mm.
* pitch (``socket_pitch``, flexion/extension in the sagittal plane) is MyoLeg-OSL's
  sagittal rotation: 350 N m/rad, 175 N m s/rad, ±7°.
* x (``socket_x``, antero-posterior shear) has no joint in MyoLeg-OSL (it models
  shear as rigid). We take the piston's values for it: the same soft tissue and liner
  are loaded in shear as in compression, and the measured antero-posterior motion of
  residua in sockets (about 18 mm range, against about 30 mm vertical) is of the same
  order; a stiffer x would be the less conservative choice. ``stiffness[0]`` etc.
  override it (a rigid x is e.g. 1e7 N/m).

Damping 1e4 N s/m against 2e4 N/m is heavily overdamped (ζ ≈ 4 under 75 kg); the
static deflection of the piston under the body weight above the socket (736 N / 2e4 N/m
= 37 mm) is past its travel, but in walking (paper-sim, PD) the piston reaches 17 mm: the
stance is shorter than the damper's time constant C/K = 0.5 s (docs/compliant_socket.md).
"""


import dataclasses as dc
import math

import numpy as np

from drake_prosthesis.common.errors import UserError

#: ``PlantConfig.socket.kind``.
SOCKET_KINDS = ("rigid", "compliant")
#: The rows of stiffness, damping and travel: the interface coordinates q_f.
SOCKET_AXES = ("x", "z", "pitch")


@dc.dataclass
class SocketConfig:
    """The socket of the true plant: ``rigid`` (the paper's q_f = 0) or ``compliant``.

    Rows (x, z, pitch) = (socket_x m, socket_z m, socket_pitch rad) of q_f; defaults
    from MyoLeg-OSL (the module docstring says which value is whose and why).
    """

    #: "rigid" (the interface is a holonomic constraint) or "compliant" (a spring-damper).
    kind: str = "rigid"
    #: K (N/m, N/m, N m/rad).
    stiffness: list[float] = dc.field(default_factory=lambda: [2.0e4, 2.0e4, 350.0])
    #: C (N s/m, N s/m, N m s/rad).
    damping: list[float] = dc.field(default_factory=lambda: [1.0e4, 1.0e4, 175.0])
    #: Travel limits ±(m, m, rad), beyond which the end stops act.
    travel: list[float] = dc.field(
        default_factory=lambda: [0.035, 0.035, math.radians(7.0)])
    #: End-stop stiffness as a multiple of K (a stiff linear spring beyond the travel).
    stop_stiffness_ratio: float = 100.0

    def validate(self, path: str) -> None:
        if self.kind not in SOCKET_KINDS:
            raise UserError(f"{path}kind must be one of {', '.join(SOCKET_KINDS)}, "
                            f"not '{self.kind}'")
        for name in ("stiffness", "damping", "travel"):
            values = getattr(self, name)
            if len(values) != len(SOCKET_AXES):
                raise UserError(f"{path}{name} must have {len(SOCKET_AXES)} values "
                                f"({', '.join(SOCKET_AXES)}), got {len(values)}")
            if not all(math.isfinite(x) and x >= 0 for x in values):
                raise UserError(f"{path}{name} must be finite and >= 0, got {values}")
        if not all(k > 0 for k in self.stiffness) or not all(t > 0 for t in self.travel):
            raise UserError(f"{path}stiffness and travel must be > 0 (a rigid socket is "
                            "kind: rigid)")
        if not (self.stop_stiffness_ratio >= 0 and math.isfinite(self.stop_stiffness_ratio)):
            raise UserError(f"{path}stop_stiffness_ratio must be finite and >= 0")

    @property
    def compliant(self) -> bool:
        return self.kind == "compliant"

    def describe(self) -> str:
        if not self.compliant:
            return "rigid"
        k, c, t = self.stiffness, self.damping, self.travel
        return (f"compliant K = ({k[0]:g}, {k[1]:g} N/m, {k[2]:g} N m/rad), "
                f"C = ({c[0]:g}, {c[1]:g} N s/m, {c[2]:g} N m s/rad), "
                f"travel ±({t[0] * 1e3:g}, {t[1] * 1e3:g} mm, {math.degrees(t[2]):g} deg)")


class SocketSpring:
    """The compliant socket's generalized force on q_f and its potential energy."""

    def __init__(self, config: SocketConfig):
        self.K = np.array(config.stiffness, float)
        self.C = np.array(config.damping, float)
        self.travel = np.array(config.travel, float)
        self.K_stop = config.stop_stiffness_ratio * self.K

    def _beyond(self, q_f: np.ndarray) -> np.ndarray:
        """(|q_f| − travel)₊ sign(q_f): how far past the end stop, with its sign."""
        return np.sign(q_f) * np.maximum(np.abs(q_f) - self.travel, 0.0)

    def force(self, q_f: np.ndarray, v_f: np.ndarray) -> np.ndarray:
        """F_f = −K q_f − C q̇_f − K_stop (beyond the stops): the generalized force on q_f,
        the wrench on the prosthesis at the socket (the rigid multiplier's sign/frame)."""
        return -self.K * q_f - self.C * v_f - self.K_stop * self._beyond(q_f)

    def potential(self, q_f: np.ndarray) -> float:
        """½ Σ K q_f² + ½ Σ K_stop (beyond)²."""
        return float(0.5 * self.K @ q_f ** 2 + 0.5 * self.K_stop @ self._beyond(q_f) ** 2)

