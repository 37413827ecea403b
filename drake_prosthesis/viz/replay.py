"""A run's Meshcat replay, made from its logs after the run.

A ``MeshcatVisualizer`` inside the simulated diagram publishes at 60 Hz, and the
Simulator ends an integrator step at every publish time: the run with a replay is not
the run without it. Measured at 0c0ad9c: paper-hardware id-clf-qp-fest-ri, 0.6 s, the
logged state differs by 8e-6 (975 against 968 integrator steps); paper-sim, 0.3 s, by
4e-8. Over 20 steps the hardware loop amplifies that into another walk (rms 0.769° against
0.753°; the N = 1 run falls at step 7 against step 4), so ``compare`` (no replays) and
``reproduce`` (replays) printed different tables for the same configs.

So ``simulate(html=True)`` records nothing while it runs. ``replay_html`` plays the
logged ``x``, ``domain`` and ``F_f`` back through the same geometry and overlay in a
diagram of its own: Drake's ``TrajectorySource`` (first-order hold of the logged q and F_f,
zero-order hold of the domain) → ``MultibodyPositionToGeometryPose`` → ``SceneGraph`` →
``MeshcatVisualizer``, beside ``ReplayOverlay``; a ``Simulator`` advances it over the
run's time while Meshcat records, and ``Meshcat.StaticHtml()`` is the replay. The
scene's paths are those of a live visualizer (``/drake/visualizer/<model>/<body>``,
``/overlay/...``). A frame is drawn every whole number of log periods nearest 1/60 s
(``ScenarioConfig.log_period_s`` = 2 ms: every 8th sample, 62.5 frames per second), so
each frame shows a logged state, not one interpolated between two (the stance foot, pinned
on the ground in the run, would move by the interpolation's error).
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.sim.replay_overlay import ReplayOverlay

#: The replay's frame period (s) a live visualizer published at; the replay's is the
#: nearest whole number of log periods.
FRAME_PERIOD_S = 1 / 60


def frame_period(t: np.ndarray) -> float:
    """The whole number of the log's sample periods nearest ``FRAME_PERIOD_S``."""
    if len(t) < 2:
        return FRAME_PERIOD_S
    period = float(np.median(np.diff(t)))
    return period * max(1, round(FRAME_PERIOD_S / period))


def _times_and(samples: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strictly increasing sample times (a hold needs two): a one-sample log is held."""
    t, first = np.unique(np.asarray(t, dtype=float), return_index=True)
    samples = np.asarray(samples, dtype=float).reshape(len(samples), -1)[first]
    if len(t) == 1:
        t, samples = np.array([t[0], t[0] + FRAME_PERIOD_S]), np.repeat(samples, 2, axis=0)
    return t, samples


def _source(builder: DiagramBuilder, name: str, t: np.ndarray, samples: np.ndarray,
            hold: str) -> TrajectorySource:
    t, samples = _times_and(samples, t)
    make = (PiecewisePolynomial.FirstOrderHold if hold == "first"
            else PiecewisePolynomial.ZeroOrderHold)
    return builder.AddNamedSystem(name, TrajectorySource(make(t, samples.T)))


def replay_html(urdf: str, feet, logs: dict[str, np.ndarray]) -> str:
    """The standalone Meshcat HTML of the logged run ``logs`` (``t``, ``x``, ``domain``,
    ``F_f``) of the model ``urdf`` with stance feet ``feet`` (the plant's)."""
    from drake_prosthesis.sim.diagram import add_plant_geometry

    model = PlanarModel(urdf)
    nq = model.plant.num_positions()
    meshcat = Meshcat()
    builder = DiagramBuilder()
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    t = logs["t"]
    frame_period_s = frame_period(t)
    x = _source(builder, "logged_x", t, logs["x"], "first")
    geometry = add_plant_geometry(builder, scene_graph, urdf)
    q = builder.AddNamedSystem("q_of_x", Demultiplexer([nq, logs["x"].shape[1] - nq]))
    builder.Connect(x.get_output_port(), q.get_input_port())
    builder.Connect(q.get_output_port(0), geometry.get_input_port())
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder, scene_graph, meshcat, MeshcatVisualizerParams(publish_period=frame_period_s))
    overlay = builder.AddNamedSystem("replay_overlay", ReplayOverlay(
        meshcat, model, feet, publish_period=frame_period_s))
    builder.Connect(x.get_output_port(), overlay.GetInputPort("x"))
    for name, hold in (("domain", "zero"), ("F_f", "first")):
        source = _source(builder, f"logged_{name}", t, logs[name], hold)
        builder.Connect(source.get_output_port(), overlay.GetInputPort(name))
    simulator = Simulator(builder.Build())
    visualizer.StartRecording()
    simulator.Initialize()
    simulator.AdvanceTo(float(np.max(t)) if len(t) else 0.0)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    return meshcat.StaticHtml()
