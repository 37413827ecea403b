"""What the replay shows beyond the bodies: the stance foot's contact and F_f.

``ReplayOverlay`` is a LeafSystem beside the MeshcatVisualizer. Its inputs are
the plant's ``x`` (q, q̇), ``domain`` (0 = ps, 1 = pns) and ``F_f`` (the
interaction wrench F_x, F_z, M_y on the prosthesis at the socket, in the
socket frame = the ``prosthesis_thigh`` body frame, paper eq. 3). At the
visualizer's rate it draws, in Meshcat:

* ``/overlay/contact`` — a marker at the stance foot (the foot of
  ``feet[domain]``, pinned to its ground anchor while the domain lasts); it
  jumps to the other foot when a strike switches the domain;
* ``/overlay/F_f`` — an arrow of the force (F_x, F_z) from the socket,
  ``force_scale_m_per_N`` metres per newton (default 1 m per 1000 N), drawn
  in front of the legs (toward the default camera). M_y is not drawn.

The view follows the walker: a walk of 20 steps covers about 13 m, far out
of a fixed camera's view, and a Meshcat recording cannot animate the camera
(its orbit controls re-aim it at a fixed target every frame). So the camera
stays put and the scene moves instead: each publish translates the roots of
the drawing (``/drake``, the visualizer's, and the overlay's prefix) by
−x_hip, the hip's (the socket's) world x. Positions inside the scene stay
world positions; only the root nodes carry the shift.

Every SetTransform / SetProperty call passes ``time_in_recording`` = the
context time, so while Meshcat records (``MeshcatVisualizer.StartRecording``
starts the Meshcat's own recording) the overlay lands in the same animation
as the bodies and plays in ``Meshcat.StaticHtml()``. Geometry is set once, in
an initialization event (Meshcat animations cannot record SetObject), so the
arrow's length is animated as a ``scale`` property, never as new geometry.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, MeshcatCone, Rgba, Sphere
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import LeafSystem

from drake_prosthesis.models.names import SOCKET_FRAME
from drake_prosthesis.plant.planar_model import PlanarModel

CONTACT_RGBA = Rgba(0.1, 0.75, 0.25, 1.0)
FORCE_RGBA = Rgba(0.85, 0.1, 0.75, 1.0)
#: Arrows are drawn this far toward the camera (−y) so the legs do not hide them.
ARROW_Y_OFFSET_M = -0.07
#: Below this drawn length (m) the arrow is hidden.
MIN_ARROW_LENGTH_M = 1e-3
#: The initial camera: from −y (the walker's left side, x to the right, z up),
#: a little ahead and above, framing a standing walker at the origin.
CAMERA_FROM_M = (0.35, -2.0, 0.95)
CAMERA_TARGET_M = (0.0, 0.0, 0.6)
#: Scene roots translated by −x_hip so the fixed camera follows the walker (with the prefix).
FOLLOW_PATHS = ("/drake",)


@dc.dataclass(frozen=True)
class ArrowStyle:
    shaft_radius_m: float = 0.009
    head_radius_m: float = 0.03
    head_length_m: float = 0.08


@dc.dataclass(frozen=True)
class OverlayPose:
    """What one publish draws, in world coordinates (x, y, z in metres)."""

    contact: np.ndarray
    force_origin: np.ndarray
    force_world: np.ndarray
    arrow_length_m: float
    #: The hip's (socket's) world x: the scene is drawn shifted by minus this.
    hip_x: float = 0.0


class ReplayOverlay(LeafSystem):
    """Meshcat markers for the stance contact and the interaction force F_f.

    Inputs: ``x`` (q, q̇ of ``model``), ``domain`` (0 = ps, 1 = pns),
    ``F_f`` (F_x, F_z, M_y on the prosthesis at the socket, socket frame).
    No outputs; a periodic publish at ``publish_period`` s (use the
    visualizer's) draws and records the overlay under ``prefix``; the
    initialization and forced publishes also (re)create its geometry. With
    ``set_view`` it also sets the initial camera (a side view) and hides
    Meshcat's grid and axes. With ``follow`` (default: ``set_view``) the
    scene roots ``follow_paths`` and ``prefix`` are translated by −x_hip at
    each publish, so the walker stays in the middle of the fixed view.
    """

    def __init__(self, meshcat: Meshcat, model: PlanarModel, feet: dict[int, str],
                 publish_period: float, *, force_scale_m_per_N: float = 1e-3,
                 prefix: str = "/overlay", style: ArrowStyle = ArrowStyle(),
                 set_view: bool = True, follow: bool | None = None,
                 follow_paths: tuple[str, ...] = FOLLOW_PATHS):
        super().__init__()
        self._meshcat = meshcat
        # A model of our own: its context is ours to set, the plant's stays the plant's.
        self._model = PlanarModel(model.urdf)
        self._feet = dict(feet)
        self.force_scale_m_per_N = float(force_scale_m_per_N)
        self._prefix = prefix.rstrip("/")
        self._style = style
        self._set_view = set_view
        self.follow = set_view if follow is None else bool(follow)
        self._follow_paths = (*follow_paths, self._prefix)
        self.DeclareVectorInputPort("x", model.nq + model.nv)
        self.DeclareVectorInputPort("domain", 1)
        self.DeclareVectorInputPort("F_f", 3)
        self.DeclareInitializationPublishEvent(self._setup)
        self.DeclareForcedPublishEvent(self._setup)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)

    @property
    def contact_path(self) -> str:
        return f"{self._prefix}/contact"

    @property
    def force_path(self) -> str:
        return f"{self._prefix}/F_f"

    # --- what to draw ------------------------------------------------------
    def pose(self, context) -> OverlayPose:
        """The contact point and the F_f arrow for the inputs in ``context``."""
        x = self.get_input_port(0).Eval(context)
        domain = int(round(self.get_input_port(1).Eval(context)[0]))
        F_x, F_z, _ = self.get_input_port(2).Eval(context)
        model = self._model
        q = x[: model.nq]
        foot_x, foot_z = model.point_position(q, self._feet[domain])
        X_WS = model.plant.CalcRelativeTransform(model.context_at(q), model.world,
                                                 model.frame(SOCKET_FRAME))
        force_world = X_WS.rotation() @ np.array([F_x, 0.0, F_z])
        origin = X_WS.translation() + [0.0, ARROW_Y_OFFSET_M, 0.0]
        return OverlayPose(contact=np.array([foot_x, 0.0, foot_z]), force_origin=origin,
                           force_world=force_world,
                           arrow_length_m=float(np.linalg.norm(force_world))
                           * self.force_scale_m_per_N,
                           hip_x=float(X_WS.translation()[0]))

    # --- Meshcat -----------------------------------------------------------
    def _setup(self, context) -> None:
        """Geometry, once: a sphere for the contact, a unit shaft and a head for F_f."""
        m, s, f = self._meshcat, self._style, self.force_path
        m.SetObject(f"{self.contact_path}/marker", Sphere(0.04), CONTACT_RGBA)
        # f: origin and direction (+z along F); f/shaft: scaled (1, 1, length);
        # f/shaft/cylinder: a cylinder of length 1 from z = 0 to z = 1.
        m.SetObject(f"{f}/shaft/cylinder", Cylinder(s.shaft_radius_m, 1.0), FORCE_RGBA)
        m.SetTransform(f"{f}/shaft/cylinder", RigidTransform([0.0, 0.0, 0.5]))
        # f/tip: at the arrow's end; f/tip/head: scaled for short arrows;
        # f/tip/head/cone: apex at the origin, pointing +z.
        m.SetObject(f"{f}/tip/head/cone",
                    MeshcatCone(s.head_length_m, s.head_radius_m, s.head_radius_m), FORCE_RGBA)
        m.SetTransform(f"{f}/tip/head/cone", RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0),
                                                             np.zeros(3)))
        if self._set_view:
            m.SetCameraPose(np.array(CAMERA_FROM_M), np.array(CAMERA_TARGET_M))
            # The ground box is the ground: Meshcat's grid at z = 0 would z-fight
            # with it, and its world axes would sit on the contact marker.
            m.SetProperty("/Grid", "visible", False)
            m.SetProperty("/Axes", "visible", False)
        self._publish(context)

    def _publish(self, context) -> None:
        pose = self.pose(context)
        t = context.get_time()
        m, f = self._meshcat, self.force_path
        if self.follow:
            shift = RigidTransform([-pose.hip_x, 0.0, 0.0])
            for path in self._follow_paths:
                m.SetTransform(path, shift, t)
        m.SetTransform(self.contact_path, RigidTransform(pose.contact), t)
        length = pose.arrow_length_m
        visible = length >= MIN_ARROW_LENGTH_M
        m.SetProperty(f, "visible", bool(visible), t)
        if not visible:
            return
        fx, _, fz = pose.force_world
        # Rotate +z onto the force, which lies in the x-z plane: a pitch about y.
        R = RotationMatrix.MakeYRotation(float(np.arctan2(fx, fz)))
        m.SetTransform(f, RigidTransform(R, pose.force_origin), t)
        head = self._style.head_length_m
        head_scale = min(1.0, length / (2.0 * head))  # short arrows: half shaft, half head
        m.SetProperty(f"{f}/shaft", "scale", [1.0, 1.0, length - head * head_scale], t)
        m.SetTransform(f"{f}/tip", RigidTransform([0.0, 0.0, length]), t)
        m.SetProperty(f"{f}/tip/head", "scale", [head_scale] * 3, t)
