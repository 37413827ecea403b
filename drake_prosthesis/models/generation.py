"""Generates the paper's models as URDF files that Drake's ``Parser`` loads.

Two models (paper §II, §IV "Amputee-Prosthesis Model"), each in two
configurations:

* the **full-order model**: a planar 8-link human-prosthesis biped, η = 12:
  floating base (torso x, z, pitch), human left hip / knee / ankle and right
  hip, the interface q_f (x, z, pitch of the prosthesis partial thigh
  relative to the human right thigh: a 3-DOF joint that a holonomic
  constraint holds rigid, so that its constraint wrench *is* the interaction
  force F_f of eq. 3), and prosthesis knee θ_pk and ankle θ_pa;
* the **prosthesis subsystem model** (eq. 4-5): floating base q̄_B at the
  socket, then knee and ankle, η̄ = 5.

Configuration ``full`` has actuated ankles and feet with heel and toe points;
``sim`` is the paper's simulation configuration: ankles locked (fixed joints)
and point feet (a sole point under each ankle), so η = 10 and η̄ = 4.

Sign conventions (the biomechanical ones of ``data/README.md``): hip flexion,
knee flexion and ankle dorsiflexion are positive. Base and interface pitch
are rotations about the world/thigh +y axis (x forward, z up).
"""

from __future__ import annotations

import dataclasses as dc
import hashlib
import math
from pathlib import Path
from xml.sax.saxutils import quoteattr

from drake_prosthesis.common.config_io import dump_typed
from drake_prosthesis.common.files import write_text
from drake_prosthesis.models.anthropometrics import human_segments, segment_lengths
from drake_prosthesis.models.names import BASE_JOINTS, INTERFACE_JOINTS, SOCKET_FRAME
from drake_prosthesis.models.params import ModelParams

CONFIGS = ("full", "sim")
MODELS = ("human_prosthesis", "prosthesis")
REPO_MODELS_DIR = Path(__file__).resolve().parents[2] / "models"

HUMAN_RGBA = (0.86, 0.66, 0.52, 1.0)
PROSTHESIS_RGBA = (0.22, 0.27, 0.36, 1.0)
MOTOR_RGBA = (0.95, 0.55, 0.1, 1.0)

#: Foot geometry as fractions of the foot length (ESTIMATES: Winter gives the
#: length, 0.152 H, not the heel/toe split): heel 0.25 behind the ankle, toe
#: 0.75 ahead, both on the floor; the LMAL-MT2 segment ends 0.55 ahead.
HEEL_FRACTION, TOE_FRACTION, MT2_FRACTION = 0.25, 0.75, 0.55

# Joint axes giving positive flexion / dorsiflexion (see module docstring).
FLEXION_AXIS = (0, -1, 0)      # hip flexion, ankle dorsiflexion: distal end forward/up
KNEE_FLEXION_AXIS = (0, 1, 0)  # knee flexion: shank swings back
PITCH_AXIS = (0, 1, 0)


@dc.dataclass
class Link:
    name: str
    mass: float = 0.0
    com: tuple[float, float] = (0.0, 0.0)       # (x, z) in the link frame
    inertia: float = 0.0                         # about the CoM, planar (y) axis
    visuals: list[str] = dc.field(default_factory=list)


@dc.dataclass
class Joint:
    name: str
    kind: str  # prismatic, continuous, fixed
    parent: str
    child: str
    origin: tuple[float, float] = (0.0, 0.0)
    axis: tuple[float, float, float] = PITCH_AXIS
    effort: float | None = None  # actuated when set


def _f(x: float) -> str:
    return f"{x:.9g}"


def _capsule(length: float, radius: float, material: str, z0: float = 0.0) -> str:
    """A cylinder from z0 down to z0 - length along the link's -z axis."""
    return (f'<visual><origin xyz="0 0 {_f(z0 - length / 2)}"/><geometry>'
            f'<cylinder radius="{_f(radius)}" length="{_f(length)}"/></geometry>'
            f'<material name="{material}"/></visual>')


def _sphere(x: float, z: float, radius: float, material: str) -> str:
    return (f'<visual><origin xyz="{_f(x)} 0 {_f(z)}"/><geometry><sphere radius="{_f(radius)}"/>'
            f'</geometry><material name="{material}"/></visual>')


def _box_between(a: tuple[float, float], b: tuple[float, float], thickness: float,
                 material: str) -> str:
    dx, dz = b[0] - a[0], b[1] - a[1]
    length = math.hypot(dx, dz)
    pitch = math.atan2(-dz, dx)  # rotation about +y taking +x onto (dx, dz)
    return (f'<visual><origin xyz="{_f((a[0] + b[0]) / 2)} 0 {_f((a[1] + b[1]) / 2)}" '
            f'rpy="0 {_f(pitch)} 0"/><geometry><box size="{_f(length)} {_f(thickness)} '
            f'{_f(thickness)}"/></geometry><material name="{material}"/></visual>')


def _combine(masses: list[tuple[float, tuple[float, float], float]]) -> tuple[float, tuple, float]:
    """Mass, CoM and planar inertia about the CoM of rigidly joined parts."""
    m = sum(p[0] for p in masses)
    cx = sum(p[0] * p[1][0] for p in masses) / m
    cz = sum(p[0] * p[1][1] for p in masses) / m
    inertia = sum(p[2] + p[0] * ((p[1][0] - cx) ** 2 + (p[1][1] - cz) ** 2) for p in masses)
    return m, (cx, cz), inertia


class _Builder:
    """Collects links and joints for one model from the parameters."""

    def __init__(self, params: ModelParams, config: str):
        self.p = params
        self.config = config
        h = params.subject.height_m
        self.seg = human_segments(h, params.subject.mass_kg)
        self.len = segment_lengths(h)
        self.links: list[Link] = []
        self.joints: list[Joint] = []
        self.radius = 0.02 * h / 1.75
        self.head_radius = 0.1 * h / 1.75

    def link(self, *args, **kwargs) -> Link:
        link = Link(*args, **kwargs)
        self.links.append(link)
        return link

    def joint(self, *args, **kwargs) -> None:
        self.joints.append(Joint(*args, **kwargs))

    def planar_base(self, body: str) -> None:
        """x, z, pitch of ``body`` in the world: two massless slider links."""
        x, z, pitch = BASE_JOINTS
        self.link(f"{x}_link")
        self.link(f"{z}_link")
        self.joint(x, "prismatic", "world", f"{x}_link", axis=(1, 0, 0))
        self.joint(z, "prismatic", f"{x}_link", f"{z}_link", axis=(0, 0, 1))
        self.joint(pitch, "continuous", f"{z}_link", body)

    def torso(self) -> None:
        s = self.seg["hat"]
        self.link("torso", s.mass, (0.0, s.com_from_proximal), s.inertia_com, [
            _capsule(s.length, 1.6 * self.radius, "human", z0=s.length),
            _sphere(0.0, s.length + self.head_radius, self.head_radius, "human"),
        ])
        self.link("shoulder")
        self.joint("shoulder_point", "fixed", "torso", "shoulder", (0.0, s.length))

    def thigh(self, name: str, parent: str, folded: bool) -> None:
        s = self.seg["thigh"]
        parts = [(s.mass, (0.0, -s.com_from_proximal), s.inertia_com)]
        visuals = [_capsule(s.length, self.radius * 1.2, "human")]
        if folded:
            # Bent-knee adapter: shank and foot fold back along the thigh; their
            # CoM sits Winter's foot-leg CoM (0.606 of shank length) back up from the knee.
            sh, ft = self.seg["shank"], self.seg["foot"]
            m = sh.mass + ft.mass
            back = -0.08 * self.p.subject.height_m / 1.75
            z = -(s.length - 0.606 * sh.length)
            parts.append((m, (back, z), m * (0.416 * sh.length) ** 2))
            visuals.append(_box_between((back, -s.length), (back, -s.length + sh.length),
                                        1.5 * self.radius, "human"))
        m, com, inertia = _combine(parts)
        self.link(name, m, com, inertia, visuals)
        self.joint(name.replace("thigh", "hip"), "continuous", parent, name, axis=FLEXION_AXIS,
                   effort=self.p.human_torque_limit_nm)

    def shank_and_foot(self, side: str, parent: str, knee_origin: float, shank_mass: float,
                       shank_com: float, shank_inertia: float, foot_mass: float,
                       material: str, knee_effort: float, ankle_effort: float) -> None:
        length = self.len["shank"]
        visuals = [_capsule(length, self.radius, material)]
        if material == "prosthesis":
            visuals.append(_sphere(0, 0, 1.5 * self.radius, "motor"))
        self.link(f"{side}_shank", shank_mass, (0.0, -shank_com), shank_inertia, visuals)
        self.joint(f"{side}_knee", "continuous", parent, f"{side}_shank", (0.0, knee_origin),
                   axis=KNEE_FLEXION_AXIS, effort=knee_effort)
        lf, ha = self.len["foot"], self.len["ankle_height"]
        mt2 = (MT2_FRACTION * lf, -ha)
        seg_len = (mt2[0] ** 2 + mt2[1] ** 2) ** 0.5
        rg = self.seg["foot"].inertia_com / self.seg["foot"].mass / self.seg["foot"].length ** 2
        foot_inertia = foot_mass * rg * seg_len ** 2
        if self.config == "sim":
            visuals = [_box_between((0, 0), (0, -ha), self.radius, material),
                       _sphere(0, -ha, 1.2 * self.radius, material)]
        else:
            visuals = [_box_between((-HEEL_FRACTION * lf, -ha), (TOE_FRACTION * lf, -ha),
                                    self.radius, material),
                       _box_between((0, 0), (-HEEL_FRACTION * lf, -ha), self.radius, material),
                       _box_between((0, 0), (TOE_FRACTION * lf, -ha), self.radius, material)]
        self.link(f"{side}_foot", foot_mass, (mt2[0] / 2, mt2[1] / 2), foot_inertia, visuals)
        if self.config == "sim":
            self.joint(f"{side}_ankle", "fixed", f"{side}_shank", f"{side}_foot", (0.0, -length))
        else:
            self.joint(f"{side}_ankle", "continuous", f"{side}_shank", f"{side}_foot",
                       (0.0, -length), axis=FLEXION_AXIS, effort=ankle_effort)
        points = {"sole": (0.0, -ha), "heel": (-HEEL_FRACTION * lf, -ha),
                  "toe": (TOE_FRACTION * lf, -ha)}
        for point, xz in points.items():
            self.link(f"{side}_{point}")
            self.joint(f"{side}_{point}_point", "fixed", f"{side}_foot", f"{side}_{point}", xz)

    def human_left_leg(self) -> None:
        self.thigh("left_thigh", "torso", folded=False)
        sh, ft = self.seg["shank"], self.seg["foot"]
        self.shank_and_foot("left", "left_thigh", -self.seg["thigh"].length, sh.mass,
                            sh.com_from_proximal, sh.inertia_com, ft.mass, "human",
                            self.p.human_torque_limit_nm, self.p.human_torque_limit_nm)

    def prosthesis(self, parent: str | None, weld: bool = False) -> None:
        """Partial thigh from the socket to the knee, shank and foot (AMPRO3 estimates)."""
        pr = self.p.prosthesis
        thigh_len = self.seg["thigh"].length
        partial = (1.0 - pr.socket_fraction_of_thigh) * thigh_len
        rg = pr.radius_of_gyration_fraction
        self.link(SOCKET_FRAME, pr.thigh_mass_kg, (0.0, -partial / 2),
                  pr.thigh_mass_kg * (rg * partial) ** 2,
                  [_capsule(partial, 1.4 * self.radius, "prosthesis"),
                   _sphere(0, 0, 2.0 * self.radius, "motor")])
        socket = -pr.socket_fraction_of_thigh * thigh_len
        if parent is not None and weld:
            self.joint("socket_weld", "fixed", parent, SOCKET_FRAME, (0.0, socket))
        elif parent is not None:
            x, z, pitch = INTERFACE_JOINTS
            self.link(f"{x}_link")
            self.link(f"{z}_link")
            self.joint(x, "prismatic", parent, f"{x}_link", (0.0, socket), (1, 0, 0))
            self.joint(z, "prismatic", f"{x}_link", f"{z}_link", axis=(0, 0, 1))
            self.joint(pitch, "continuous", f"{z}_link", SOCKET_FRAME)
        shank_len = self.len["shank"]
        self.shank_and_foot("prosthesis", SOCKET_FRAME, -partial, pr.shank_mass_kg,
                            pr.shank_com_fraction * shank_len,
                            pr.shank_mass_kg * (rg * shank_len) ** 2, pr.foot_mass_kg,
                            "prosthesis", pr.knee_torque_limit, pr.ankle_torque_limit)


def _urdf(name: str, b: _Builder, header: str) -> str:
    lines = ['<?xml version="1.0"?>', f"<!-- {header} -->", f'<robot name="{name}">']
    for mat, rgba in (("human", HUMAN_RGBA), ("prosthesis", PROSTHESIS_RGBA),
                      ("motor", MOTOR_RGBA)):
        lines.append(f'  <material name="{mat}"><color rgba="{" ".join(_f(c) for c in rgba)}"/>'
                     "</material>")
    for link in b.links:
        lines.append(f'  <link name="{link.name}">')
        if link.mass > 0:
            i = _f(link.inertia)
            lines.append(f'    <inertial><origin xyz="{_f(link.com[0])} 0 {_f(link.com[1])}"/>'
                         f'<mass value="{_f(link.mass)}"/><inertia ixx="{i}" ixy="0" ixz="0" '
                         f'iyy="{i}" iyz="0" izz="{i}"/></inertial>')
        lines.extend(f"    {v}" for v in link.visuals)
        lines.append("  </link>")
    for j in b.joints:
        lines.append(f'  <joint name="{j.name}" type="{j.kind}">')
        lines.append(f'    <parent link="{j.parent}"/><child link="{j.child}"/>'
                     f'<origin xyz="{_f(j.origin[0])} 0 {_f(j.origin[1])}"/>')
        if j.kind != "fixed":
            lines.append(f'    <axis xyz="{" ".join(str(a) for a in j.axis)}"/>')
        if j.effort is not None:
            lines.append(f'    <limit effort="{_f(j.effort)}" velocity="100"/>')
        lines.append("  </joint>")
    for j in b.joints:
        if j.effort is not None and j.kind != "fixed":
            lines.append(f'  <transmission name="{j.name}_transmission" type="SimpleTransmission">'
                         f'<actuator name="{j.name}"/><joint name="{j.name}"/>'
                         "<mechanicalReduction>1</mechanicalReduction></transmission>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def generate_urdf(params: ModelParams, model: str, config: str, weld_interface: bool = False
                  ) -> str:
    """The URDF text of ``model`` ("human_prosthesis" or "prosthesis") in ``config``.

    ``weld_interface`` replaces the 3-DOF interface by a fixed joint: a copy
    for checking F_f against Drake's own joint reaction forces.
    """
    if model not in MODELS or config not in CONFIGS:
        raise ValueError(f"unknown model/config {model}/{config}")
    b = _Builder(params, config)
    if model == "human_prosthesis":
        b.torso()
        b.planar_base("torso")
        b.human_left_leg()
        b.thigh("right_thigh", "torso",
                folded=params.subject.right_shank_foot_folded_into_thigh)
        b.prosthesis("right_thigh", weld=weld_interface)
    else:
        b.prosthesis(None)
        b.planar_base(SOCKET_FRAME)
    header = (f"Generated by `drake-prosthesis models` ({model}, config '{config}'); do not edit. "
              f"Subject {params.subject.height_m} m, {params.subject.mass_kg} kg. "
              "Prosthesis link masses/inertias are ESTIMATES of AMPRO3.")
    return _urdf(model, b, quoteattr(header)[1:-1].replace("--", "- -"))


def model_filename(model: str, config: str) -> str:
    return f"{model}.urdf" if config == "full" else f"{model}_{config}.urdf"


def write_models(params: ModelParams, out_dir: Path) -> list[Path]:
    """Writes all four URDFs into ``out_dir``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for model in MODELS:
        for config in CONFIGS:
            path = out_dir / model_filename(model, config)
            text = generate_urdf(params, model, config)
            if not path.exists() or path.read_text() != text:
                write_text(path, text)
            paths.append(path)
    return paths


def model_path(params: ModelParams, model: str, config: str) -> Path:
    """The URDF for ``params``: the committed one in ``models/`` for the default
    parameters, otherwise one generated into a cache folder keyed by the parameters."""
    if params == ModelParams() and (REPO_MODELS_DIR / model_filename(model, config)).exists():
        return REPO_MODELS_DIR / model_filename(model, config)
    key = hashlib.sha1(dump_typed(params).encode()).hexdigest()[:12]
    cache = Path.home() / ".cache" / "drake_prosthesis" / "models" / key
    path = cache / model_filename(model, config)
    if not path.exists():
        write_models(params, cache)
    return path
