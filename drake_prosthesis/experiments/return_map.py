"""The stride-to-stride (Poincaré) return map of a closed-loop gait (beyond the paper).

The section Σ is the start of a prosthesis stance: the state just after the
prosthesis foot strikes (the impact map applied, the domain ps). The gait is
asymmetric (a prosthesis and a human leg), so the map P: Σ → Σ is a stride,
two steps: the ps stance, the strike of the human foot, the pns stance, the
strike of the prosthesis foot.

Coordinates on Σ (``SectionCoordinates``), ξ ∈ R^9 (+ the stance prior):

* positions: base_pitch, left_knee, right_hip, prosthesis_knee. The rest of q
  is fixed by the constraints: the rigid socket (socket_x, socket_z,
  socket_pitch = 0), the stance (prosthesis) sole at the origin (base_x,
  base_z) and the impact surface, the human sole at the height of the
  prosthesis sole (left_hip, solved by Newton): at Σ the foot that just
  struck and the one that leaves are both on the ground;
* velocities: the rates of base_pitch, left_hip, left_knee, right_hip and
  prosthesis_knee; the socket rates are zero and the base's x, z rates follow
  from the stance sole at rest (J_sole q̇ = 0). Every such q̇ is a post-impact
  velocity (the impact map projects the pns-consistent velocities onto the
  ps-consistent ones, both 5-dimensional, one-to-one);
* the controller's stance prior, for a controller that carries one across
  impacts (``ReflectedInertiaConfig.prior: last-stance``: the last stance's
  first residual, nv of the prosthesis subsystem, in N and N m), with
  ``prior="state"``; with ``prior="held"`` it is not a coordinate but held at
  the converged run's value at the start of every stride (on paper-hardware
  the first residual of a stance is a difference of quantized 200 Hz
  velocities: stride to stride it varies by 10³ N, noise rather than state).

The controllers' other discrete state is restarted at Σ, the way a fresh run
starts (``simulation.simulate`` from ``gait_initial_state``): the prosthesis's
tick clock, the human's 1 kHz clock, the encoders' and the drive's memory, the
estimator's history, the held torque. An impact resets each of them anyway
(the estimator's history is cleared, the controller's first tick of a domain
falls back or uses the prior, the encoder difference is re-taken), except the
phase of the ticks against the impact, which on a sampled controller makes
the true map only piecewise smooth: restarting the clock at Σ fixes that
phase at zero (the first tick at the strike). ``validate`` in ``stability``
measures the real closed loop (clocks running on) against the prediction.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import EventStatus

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.models.names import INTERFACE_JOINTS, PS
from drake_prosthesis.plant.hybrid_plant import HumanProsthesisPlant
from drake_prosthesis.sim.diagram import BuiltDiagram, build_diagram
from drake_prosthesis.sim.scenarios import ScenarioConfig

#: The section's free positions and velocities (the joints they are of).
SECTION_POSITIONS = ("base_pitch", "left_knee", "right_hip", "prosthesis_knee")
SECTION_RATES = ("base_pitch", "left_hip", "left_knee", "right_hip", "prosthesis_knee")
#: The joint solved so that the human sole is at the prosthesis sole's height.
IMPACT_JOINT = "left_hip"
HUMAN_SOLE = "left_sole"
#: The stance prior of a controller that carries one: a coordinate of Σ
#: ("state"), or held at the converged run's value for every stride ("held").
PRIOR_MODES = ("state", "held")


class WalkerFell(RuntimeError):
    """A stride of the return map did not reach the section (a fall or the time limit)."""


@dc.dataclass
class Crossing:
    """One arrival on Σ: the section state and the plant's full state there."""

    xi: np.ndarray
    q: np.ndarray
    v: np.ndarray
    t: float
    steps: int
    #: The time of the stride's middle impact (the human foot's strike).
    t_mid: float = float("nan")
    #: The controller's held stance prior there (None: none carried).
    prior: np.ndarray | None = None


class SectionCoordinates:
    """ξ ↔ (q, q̇) on Σ, for the plant's model (the module docstring)."""

    def __init__(self, plant: HumanProsthesisPlant, n_prior: int = 0):
        self.plant, self.model = plant, plant.model
        m = self.model
        self._qi = [m.q_index(j) for j in SECTION_POSITIONS]
        self._vi = [m.v_index(j) for j in SECTION_RATES]
        self._socket_q = [m.q_index(j) for j in INTERFACE_JOINTS]
        self._socket_v = [m.v_index(j) for j in INTERFACE_JOINTS]
        self._impact_q = m.q_index(IMPACT_JOINT)
        self._base_q = [m.q_index("base_x"), m.q_index("base_z")]
        self._base_v = [m.v_index("base_x"), m.v_index("base_z")]
        self.stance_sole = plant.feet[PS]
        self.n_prior = n_prior

    @property
    def size(self) -> int:
        return len(self._qi) + len(self._vi) + self.n_prior

    def labels(self) -> list[str]:
        prior = [f"prior[{i}]" for i in range(self.n_prior)]
        return ([f"q.{j}" for j in SECTION_POSITIONS] + [f"v.{j}" for j in SECTION_RATES]
                + prior)

    def scales(self) -> np.ndarray:
        """Per-coordinate units of a finite-difference step: rad, rad/s (×10), N (×1e3)."""
        return np.concatenate([np.ones(len(self._qi)), np.full(len(self._vi), 10.0),
                               np.full(self.n_prior, 1e3)])

    def split(self, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(the plant part, the prior or None)."""
        n = len(self._qi) + len(self._vi)
        return xi[:n], (xi[n:] if self.n_prior else None)

    def _place_stance_sole(self, q: np.ndarray) -> None:
        foot = self.model.point_position(q, self.stance_sole)
        q[self._base_q] -= foot

    def lift(self, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) on Σ: the constraints solved for the coordinates ξ does not hold."""
        m = self.model
        plant_part, _ = self.split(np.asarray(xi, dtype=float))
        q = np.zeros(m.nq)
        q[self._qi] = plant_part[:len(self._qi)]
        for _ in range(50):  # Newton on the human sole's height (the impact surface)
            self._place_stance_sole(q)
            z = m.point_position(q, HUMAN_SOLE)[1]
            if abs(z) < 1e-12:
                break
            dz = 1e-7
            qp = q.copy()
            qp[self._impact_q] += dz
            self._place_stance_sole(qp)
            q[self._impact_q] -= z * dz / (m.point_position(qp, HUMAN_SOLE)[1] - z)
        else:
            raise WalkerFell("the section's impact surface has no solution near this state")
        v = np.zeros(m.nv)
        v[self._vi] = plant_part[len(self._qi):]
        _, J, _ = m.point_kinematics(q, v, self.stance_sole)
        # J_sole q̇ = 0 for the base's x, z rates, the other rates given.
        rest = J @ v
        v[self._base_v] = np.linalg.solve(J[:, self._base_v], -rest)
        return q, v

    def project(self, q: np.ndarray, v: np.ndarray, prior: np.ndarray | None) -> np.ndarray:
        """ξ of a plant state on Σ (and the controller's prior)."""
        parts = [q[self._qi], v[self._vi]]
        if self.n_prior:
            parts.append(prior if prior is not None else np.zeros(self.n_prior))
        return np.concatenate(parts)

    def constraint_residual(self, q: np.ndarray, v: np.ndarray) -> float:
        """How far a plant state is off Σ: socket q, q̇; human sole height over the
        stance sole's; stance sole velocity (max abs)."""
        m = self.model
        rel = m.point_position(q, HUMAN_SOLE)[1] - m.point_position(q, self.stance_sole)[1]
        _, J, _ = m.point_kinematics(q, v, self.stance_sole)
        return float(max(np.abs(q[self._socket_q]).max(), np.abs(v[self._socket_v]).max(),
                         abs(rel), np.abs(J @ v).max()))


class ReturnMap:
    """P(ξ): a stride of the scenario's closed loop from ξ on Σ, restarted there.

    One diagram (the loop, no loggers) and one Simulator, reused: each
    evaluation starts from a fresh default context, the plant lifted from ξ,
    the prior set in the controller if it carries one.
    """

    def __init__(self, config: ScenarioConfig, prior: str = "state"):
        if prior not in PRIOR_MODES:
            raise UserError(f"--prior must be one of {', '.join(PRIOR_MODES)}, not '{prior}'")
        self.config = config
        self.prior_mode = prior
        #: With ``prior="held"``: the prior every stride starts with (set by the caller).
        self.held_prior: np.ndarray | None = None
        self.built: BuiltDiagram = build_diagram(config, detail="loop")
        self.plant = self.built.plant
        controller = self.built.controller
        self.controller = (controller if controller is not None
                           and getattr(controller, "carries_stance_prior", False) else None)
        n_prior = (self.controller.nv if self.controller is not None and prior == "state"
                   else 0)
        self.coords = SectionCoordinates(self.plant, n_prior)
        self.simulator = Simulator(self.built.diagram)
        self._target = {"steps": 2}
        self.simulator.set_monitor(self._monitor)
        self.evaluations = 0
        self.last_crossing: Crossing | None = None
        self._memo: dict[bytes, Crossing] = {}

    def _monitor(self, context):
        h = self.plant.hybrid(self.plant.GetMyContextFromRoot(context))
        if h.fell:
            return EventStatus.ReachedTermination(self.plant, "fell")
        if h.steps >= self._target["steps"]:
            return EventStatus.ReachedTermination(self.plant, "section reached")
        return EventStatus.Succeeded()

    def start(self, xi: np.ndarray) -> None:
        """A fresh context with the plant at ξ on Σ (and the prior of ξ held), t = 0."""
        q, v = self.coords.lift(xi)
        _, prior = self.coords.split(np.asarray(xi, dtype=float))
        self.start_state(q, v, prior if self.coords.n_prior else self.held_prior)

    def start_state(self, q: np.ndarray, v: np.ndarray, prior: np.ndarray | None) -> None:
        """A fresh context with the plant at (q, q̇) in ps, t = 0; ``prior``: the
        controller's held stance prior (None: none held, as a run starts)."""
        context = self.built.diagram.CreateDefaultContext()
        self.simulator.reset_context(context)
        root = self.simulator.get_mutable_context()
        self.plant.set_initial_state(self.plant.GetMyMutableContextFromRoot(root), q, v, PS)
        if self.controller is not None and prior is not None:
            self.controller.set_stance_prior(
                self.controller.GetMyMutableContextFromRoot(root), prior)
        cfg = self.config.integrator
        ResetIntegratorFromFlags(self.simulator, "runge_kutta3", cfg.max_step_s)
        self.simulator.get_mutable_integrator().set_target_accuracy(cfg.accuracy)
        root.SetAccuracy(cfg.accuracy)
        self.simulator.Initialize()

    def advance_strides(self, strides: int) -> list[Crossing]:
        """Runs on from the current context, the clocks running: the crossing of Σ
        after each of ``strides`` strides (two steps each)."""
        root = self.simulator.get_mutable_context()
        plant_context = self.plant.GetMyContextFromRoot(root)
        crossings = []
        for _ in range(strides):
            steps0 = int(self.plant.hybrid(plant_context).steps)
            mid = self._advance_to(steps0 + 1, root, plant_context)
            self._advance_to(steps0 + 2, root, plant_context)
            if int(self.plant.hybrid(plant_context).domain) != PS:
                raise WalkerFell(f"the stride ended outside ps (t = {root.get_time():.3f} s)")
            crossings.append(self.crossing(root, mid))
        self.evaluations += strides
        return crossings

    def _advance_to(self, steps: int, root, plant_context) -> float:
        """Runs until the plant has walked ``steps`` steps; the time of that impact."""
        self._target["steps"] = steps
        self.simulator.AdvanceTo(root.get_time() + 2 * self.config.max_sim_time_s)
        h = self.plant.hybrid(plant_context)
        if h.fell or h.steps < steps:
            raise WalkerFell(self.plant.fall_message(plant_context)
                             or f"the stride did not reach the section (t = "
                                f"{root.get_time():.3f} s)")
        return root.get_time()

    def crossing(self, root, t_mid: float = math.nan) -> Crossing:
        plant_context = self.plant.GetMyContextFromRoot(root)
        q, v = self.plant.qv(plant_context)
        prior = None
        if self.controller is not None:
            prior = self.controller.stance_prior(self.controller.GetMyContextFromRoot(root))
        return Crossing(self.coords.project(q, v, prior), q, v, root.get_time(),
                        int(self.plant.hybrid(plant_context).steps), t_mid, prior)

    def __call__(self, xi: np.ndarray) -> np.ndarray:
        """P(ξ): one stride from ξ, restarted on Σ (deterministic: a ξ already
        evaluated returns its stride again without simulating it)."""
        key = np.asarray(xi, dtype=float).tobytes() + (
            b"" if self.held_prior is None else np.asarray(self.held_prior, float).tobytes())
        if key in self._memo:
            self.last_crossing = self._memo[key]
            return self.last_crossing.xi.copy()
        self.start(xi)
        self.last_crossing = self.advance_strides(1)[0]
        self._memo[key] = self.last_crossing
        return self.last_crossing.xi.copy()
