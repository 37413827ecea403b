"""Issue 15's ceiling: the real-time factor this architecture can reach at all.

Three measured costs bound the real-time factor of a paper-sim run from above, whatever
the Python inside the systems does:

1. **The structure**: the same Python LeafSystems and events paper-sim has — a plant with
   a continuous state whose derivative reads its torque inputs, a continuous human whose
   feedthrough ``u_r`` reads x and u_s, a discrete prosthesis at the control rate — with
   *empty physics*, under the project's RK3 settings. Its CPU per simulated second is
   what Drake's Simulator and the Python callbacks cost before any model is evaluated.
2. **The Drake calls one derivative evaluation cannot do without**: on the planar model,
   D(q), the bias C q̇ and g, and the stance sole's and the socket's Jacobians and J̇ q̇
   (eq. 1-3's terms), one pydrake call each.
3. **The derivative evaluations per simulated ms** of a real paper-sim walk (the
   integrator's own count, ``summary["diagnostics"]["derivative_evaluations"]``).

Bound: CPU per simulated ms ≥ structure + evaluations × (per-evaluation cost) + one
control tick. Two per-evaluation costs are printed: the most generous (the human's law
sharing every Drake call with the plant and every KKT solve and output term free) and the
architecture as it is (the human is its own system with its own model, the one the
model-error experiments perturb, so it makes the Drake calls and solves eq. 1-2's KKT
again; output terms still free).
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

#: The project's integrator (sim/scenarios.py IntegratorConfig defaults).
SCHEME, MAX_STEP_S, ACCURACY = "runge_kutta3", 2e-3, 1e-5


class _EmptyPlant(LeafSystem):
    """A continuous state of the planar model's size; ẋ = [v, 0] plus a trace of u."""

    def __init__(self, nq: int, nv: int):
        super().__init__()
        self.nq = nq
        self.DeclareContinuousState(nq, nv, 0)
        self.u_r = self.DeclareVectorInputPort("u_r", 3)
        self.u_s = self.DeclareVectorInputPort("u_s", 1)
        self.DeclareVectorOutputPort(
            "x", nq + nv, lambda c, o: o.SetFromVector(
                c.get_continuous_state_vector().CopyToVector()), {self.xc_ticket()})

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        u = np.concatenate([self.u_r.Eval(context), self.u_s.Eval(context)])
        xdot = np.zeros_like(x)
        xdot[:self.nq] = x[self.nq:]
        xdot[self.nq:self.nq + 4] = 1e-12 * u
        derivatives.get_mutable_vector().SetFromVector(xdot)


class _EmptyHuman(LeafSystem):
    """A continuous law with feedthrough: u_r from x and u_s (zero)."""

    def __init__(self, n_x: int):
        super().__init__()
        self.x = self.DeclareVectorInputPort("x", n_x)
        self.u_s = self.DeclareVectorInputPort("u_s", 1)
        self.DeclareVectorOutputPort("u_r", 3, lambda c, o: o.SetFromVector(
            0.0 * self.x.Eval(c)[:3] + 0.0 * self.u_s.Eval(c)[0]))


class _EmptyProsthesis(LeafSystem):
    """A periodic discrete tick at ``rate_hz`` reading x."""

    def __init__(self, n_x: int, rate_hz: float):
        super().__init__()
        self.x = self.DeclareVectorInputPort("x", n_x)
        state = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate_hz, 0.0, self._tick)
        self.DeclareStateOutputPort("u_s", state)

    def _tick(self, context, xd):
        xd.get_mutable_vector().SetFromVector([0.0 * self.x.Eval(context)[0]])


def structure_floor(rate_hz: float, sim_s: float, nq: int = 10, nv: int = 10
                    ) -> dict[str, float]:
    """CPU s per simulated s of the empty-physics diagram, and its evaluations per ms."""
    b = DiagramBuilder()
    plant = b.AddSystem(_EmptyPlant(nq, nv))
    human = b.AddSystem(_EmptyHuman(nq + nv))
    prosthesis = b.AddSystem(_EmptyProsthesis(nq + nv, rate_hz))
    for sink in (human, prosthesis):
        b.Connect(plant.GetOutputPort("x"), sink.GetInputPort("x"))
    for sink in (human, plant):
        b.Connect(prosthesis.GetOutputPort("u_s"), sink.GetInputPort("u_s"))
    b.Connect(human.GetOutputPort("u_r"), plant.GetInputPort("u_r"))
    simulator = Simulator(b.Build())
    ResetIntegratorFromFlags(simulator, SCHEME, MAX_STEP_S)
    simulator.get_mutable_integrator().set_target_accuracy(ACCURACY)
    simulator.Initialize()
    c0 = time.process_time()
    simulator.AdvanceTo(sim_s)
    cpu = time.process_time() - c0
    evals = simulator.get_integrator().get_num_derivative_evaluations()
    return {"cpu_per_sim_s": cpu / sim_s, "evals_per_ms": evals / sim_s / 1e3}


def drake_call_times(urdf: str, n: int) -> list[float]:
    """Thread CPU µs of the pydrake calls one derivative evaluation needs (module doc, 2),
    on random states of the planar model."""
    from drake_prosthesis.models.names import PROSTHESIS_SOLE, SOCKET_FRAME
    from drake_prosthesis.plant.planar_model import PlanarModel

    model = PlanarModel(urdf)
    plant = model.plant
    ctx = plant.CreateDefaultContext()
    world = plant.world_frame()
    sole, socket = (model.frame(name) for name in (PROSTHESIS_SOLE, SOCKET_FRAME))
    origin = np.zeros(3)
    rng = np.random.default_rng(0)
    kv = JacobianWrtVariable.kV
    times = []
    for _ in range(n):
        q = 0.1 * rng.normal(size=plant.num_positions())
        v = rng.normal(size=plant.num_velocities())
        t0 = time.thread_time_ns()
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        plant.CalcMassMatrix(ctx)
        plant.CalcBiasTerm(ctx)
        plant.CalcGravityGeneralizedForces(ctx)
        plant.CalcJacobianTranslationalVelocity(ctx, kv, sole, origin, world, world)
        plant.CalcJacobianSpatialVelocity(ctx, kv, socket, origin, world, world)
        plant.CalcBiasTranslationalAcceleration(ctx, kv, sole, origin, world, world)
        plant.CalcBiasSpatialAcceleration(ctx, kv, socket, origin, world, world)
        times.append((time.thread_time_ns() - t0) / 1e3)
    return times


def kkt_solve_times(n: int, nv: int = 10, rows: int = 5) -> list[float]:
    """Thread CPU µs of eq. 3's KKT solve ([D −Jᵀ; J 0] of a walk's size): assembled
    in numpy, solved by ``common.linalg.solve`` (LAPACK's dgesv, as the in-loop solves)."""
    from drake_prosthesis.common.linalg import solve

    rng = np.random.default_rng(1)
    times = []
    for _ in range(n):
        a = rng.normal(size=(nv, nv))
        d, j = a @ a.T + nv * np.eye(nv), rng.normal(size=(rows, nv))
        rhs = rng.normal(size=nv + rows)
        t0 = time.thread_time_ns()
        solve(np.block([[d, -j.T], [j, np.zeros((rows, rows))]]), rhs)
        times.append((time.thread_time_ns() - t0) / 1e3)
    return times


def real_walk_evaluations(sim_s: float) -> dict[str, float]:
    """Derivative evaluations per simulated ms and CPU per simulated s of a paper-sim
    id-clf-qp-ff walk (the summary's integrator count; the whole ``simulate`` call)."""
    from benchmarks.sim import walk

    s = walk(sim_s)
    return {"evals_per_ms": s["diagnostics"]["derivative_evaluations"] / s["sim_time_s"] / 1e3,
            "cpu_per_sim_s": s["total_cpu_s"] / s["sim_time_s"],
            "sim_s_per_step": s["sim_time_s"] / max(1, s["steps_completed"])}


def rtf_bound(structure_cpu_per_sim_s: float, evals_per_ms: float, drake_us: float,
              tick_us: float, ticks_per_ms: float = 1.0) -> float:
    """The largest real-time factor (by CPU) the three measured costs allow (module doc)."""
    us_per_ms = 1e3 * structure_cpu_per_sim_s + evals_per_ms * drake_us + ticks_per_ms * tick_us
    return 1e3 / us_per_ms
