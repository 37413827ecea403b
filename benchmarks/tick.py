"""The control-tick benchmark: one tick of id-clf-qp-fest on logged stance states.

A tick is what the estimator and the controller compute at 1 kHz in prosthesis
stance: the estimator's residual 𝓕_{k−1} (``residual_dynamics``: D̄, H̄ at the last
sample) and the ID-CLF-QP (outputs, D̄, H̄, J̄_h, J̄̇_h q̄̇, the CLF terms, the
coefficient update and the OSQP solve). The states are the subsystem states x̄ of a
short id-clf-qp-ff walk (which walks), mapped from the logged full state x by
``subsystem_state_from_full``; the interaction term is the logged ``F_used``.

The QP is the controller's (its default ``qp_backend``: the persistent OSQP
workspace); ``drake_qp`` is the same program solved by Drake's ``OsqpSolver``
(``drake-osqp``: coefficients updated in place, a new OSQP setup every call), and
``RebuiltIDCLFQP`` the older comparison: the same matrices, but a new
``MathematicalProgram`` built with the matrix API every tick.
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from pydrake.solvers import MathematicalProgram

from drake_prosthesis.control.id_clf_qp import IDCLFQP, QPResult
from drake_prosthesis.control.prosthesis_controller import Diagnostics, ProsthesisController
from drake_prosthesis.estimation.force_estimator import residual_dynamics
from drake_prosthesis.gait.gait_file import DEFAULT_GAIT_FILE, DomainGait, load_gait
from drake_prosthesis.hardware.motor import torque_limits
from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.names import PS
from drake_prosthesis.models.params import load_model_params
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem, subsystem_state_from_full
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import simulate


class RebuiltIDCLFQP(IDCLFQP):
    """IDCLFQP's matrices, but a new MathematicalProgram from scratch every tick.

    The matrices come from ``IDCLFQP.assemble``; only the program differs: new
    variables, AddQuadraticCost, AddLinearEqualityConstraint, AddLinearConstraint and
    two AddBoundingBoxConstraint, then the same OsqpSolver and options.
    """

    def solve(self, q: np.ndarray, v: np.ndarray, gait: DomainGait, force: np.ndarray
              ) -> QPResult:
        nv, nu, nh = self.sizes
        mats = self.assemble(q, v, gait, force)
        prog = MathematicalProgram()
        qdd = prog.NewContinuousVariables(nv, "qdd")
        u_var = prog.NewContinuousVariables(nu, "u_s")
        lam_var = prog.NewContinuousVariables(nh, "lambda_h")
        delta_var = prog.NewContinuousVariables(1, "delta")
        variables = np.concatenate([qdd, u_var, lam_var, delta_var])
        prog.AddQuadraticCost(mats.Q, mats.b, variables, is_convex=True)
        prog.AddLinearEqualityConstraint(mats.Aeq, mats.beq, variables)
        prog.AddLinearConstraint(mats.Aclf, np.array([-np.inf]), np.array([mats.clf_ub]),
                                 variables)
        prog.AddBoundingBoxConstraint(-self.u_max, self.u_max, u_var)
        prog.AddBoundingBoxConstraint(0.0, np.inf, delta_var)
        return self.run_solver(prog, variables, mats)


@dc.dataclass
class TickInput:
    """One stance tick: x̄_{k−1}, x̄_k, last tick's u_s and J̄_hᵀλ̄_h, and F."""

    q_prev: np.ndarray
    v_prev: np.ndarray
    q: np.ndarray
    v: np.ndarray
    dt: float
    u_prev: np.ndarray
    JtL_prev: np.ndarray
    force: np.ndarray


@dc.dataclass
class TickSetup:
    inputs: list[TickInput]
    #: One estimator model (own context) per variant and one for the residual alone.
    estimator_models: dict[str, PlanarModel]
    update_qp: IDCLFQP
    rebuilt_qp: RebuiltIDCLFQP
    drake_qp: IDCLFQP
    gait: DomainGait
    #: The controller's QP again (same weights, its own workspace and model), whose model
    #: the estimator shares as in the loop (``Prosthesis._stance_model``).
    shared_qp: IDCLFQP | None = None


def stance_ticks(steps: float = 1.0, max_states: int = 200) -> list[TickInput]:
    """Pairs of consecutive stance ticks of an id-clf-qp-ff walk, evenly thinned."""
    config = load_scenario("paper-sim", controller="id-clf-qp-ff", steps=max(1, round(steps)))
    config.max_sim_time_s = 10.0
    logs = simulate(config).logs
    params = load_model_params(config.params_file or None)
    full = PlanarModel(model_path(params, "human_prosthesis", config.model_config))
    sub = PlanarModel(model_path(params, "prosthesis", config.model_config))
    t, x = logs["t"], logs["x"]
    t_ticks = logs["t_ticks"]
    if len(t) != len(t_ticks) or not np.allclose(t, t_ticks):
        raise RuntimeError("the plant log and the tick log are not on the same samples")
    domain = np.round(logs["domain"][:, 0]).astype(int)
    solved = logs["diagnostics"][:, Diagnostics._fields.index("qp_solved")]
    nq = full.nq
    states = [subsystem_state_from_full(full, sub, xi[:nq], xi[nq:]) for xi in x]
    inputs = []
    for k in range(1, len(t)):
        if domain[k] != PS or domain[k - 1] != PS or solved[k] != 1.0:
            continue
        inputs.append(TickInput(states[k - 1].q, states[k - 1].v, states[k].q, states[k].v,
                                float(t[k] - t[k - 1]), logs["u_s"][k], logs["Jh_T_lambda"][k],
                                logs["F_used"][k]))
    if not inputs:
        raise RuntimeError("no stance ticks in the log")
    keep = np.unique(np.linspace(0, len(inputs) - 1, min(max_states, len(inputs))).astype(int))
    return [inputs[i] for i in keep]


def setup(steps: float = 1.0, max_states: int = 200) -> TickSetup:
    """The logged ticks and the estimator/controller objects of id-clf-qp-fest."""
    inputs = stance_ticks(steps, max_states)
    config = load_scenario("paper-sim", controller="id-clf-qp-fest")
    params = load_model_params(config.params_file or None)
    urdf = model_path(params, "prosthesis", config.model_config)
    # The estimator's own contexts, as in the diagram (one per variant timed).
    estimators = {k: PlanarModel(urdf) for k in ("update", "rebuild", "drake", "residual")}
    sub = PlanarModel(urdf)
    gait = load_gait(config.gait_file or DEFAULT_GAIT_FILE)
    u_max = torque_limits(params.prosthesis, sub.actuator_names())
    controller = ProsthesisController(ProsthesisSubsystem(sub), gait, u_max, config.prosthesis)
    qp = controller.qp
    drake_weights = dc.replace(qp.weights, backend="drake-osqp")
    rebuilt = RebuiltIDCLFQP(ProsthesisSubsystem(PlanarModel(urdf)), controller.clf, u_max,
                             drake_weights)
    drake = IDCLFQP(ProsthesisSubsystem(PlanarModel(urdf)), controller.clf, u_max, drake_weights)
    shared = IDCLFQP(ProsthesisSubsystem(PlanarModel(urdf)), controller.clf, u_max, qp.weights)
    return TickSetup(inputs, estimators, qp, rebuilt, drake, controller.gait_ps, shared)


def prime_shared(s: TickSetup, i: TickInput) -> None:
    """The shared model as the loop leaves it before tick k: the QP of tick k−1 computed
    D̄ and H̄ at x̄_{k−1} (the logged ticks are thinned, so that tick is not the previous
    input)."""
    m = s.shared_qp.model
    m.mass_matrix(i.q_prev)
    m.bias(i.q_prev, i.v_prev)


def shared_tick(s: TickSetup, i: TickInput) -> tuple[np.ndarray, QPResult]:
    """The -fest tick as the loop runs it since the estimator shares the QP's model: the
    residual reads the D̄, H̄ held from the last tick (``prime_shared`` first)."""
    residual = residual_dynamics(s.shared_qp.model, i.q_prev, i.v_prev, i.v, i.dt, i.u_prev,
                                 i.JtL_prev)
    return residual, s.shared_qp.solve(i.q, i.v, s.gait, i.force)


def tick(s: TickSetup, variant: str, i: TickInput) -> tuple[np.ndarray, QPResult]:
    """One id-clf-qp-fest tick (``variant`` update, drake or rebuild): the residual, then
    the QP."""
    qp = {"update": s.update_qp, "drake": s.drake_qp, "rebuild": s.rebuilt_qp}[variant]
    residual = residual_dynamics(s.estimator_models[variant], i.q_prev, i.v_prev, i.v, i.dt,
                                 i.u_prev, i.JtL_prev)
    return residual, qp.solve(i.q, i.v, s.gait, i.force)


def run_ticks(s: TickSetup, repeats: int) -> dict[str, list[float]]:
    """Per-tick times (µs) of both variants, interleaved on the same state.

    Keys: ``update``, ``rebuild`` (whole tick), ``update_cpu`` (the update tick's thread
    CPU time: less sensitive to other processes on a shared machine), ``ratio``
    (rebuild/update of the same state in the same pass), ``residual``
    (residual_dynamics alone), ``osqp`` (the OsqpSolver.Solve call inside the update
    tick); ``drake``, ``drake_cpu``, ``osqp_drake``: the same for the program updated in
    place and solved by Drake's ``OsqpSolver``; ``max_du`` (|u_drake − u_rebuild|: the
    program updated in place against the program rebuilt, the same solver) and
    ``max_du_drake`` (|u_update − u_drake|: the workspace against Drake's solver).
    """
    out: dict[str, list[float]] = {k: [] for k in ("update", "update_cpu", "rebuild", "ratio",
                                                   "residual", "osqp", "osqp_rebuild",
                                                   "max_du", "drake", "drake_cpu",
                                                   "osqp_drake", "max_du_drake",
                                                   "shared_cpu", "ratio_shared", "max_du_shared")}
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    for i in s.inputs:  # warm-up: one pass of each
        tick(s, "update", i)
        tick(s, "rebuild", i)
        tick(s, "drake", i)
        prime_shared(s, i)
        shared_tick(s, i)
    for _ in range(repeats):
        for i in s.inputs:
            c0, t0 = cpu(), clock()
            _, r_up = tick(s, "update", i)
            t1, c1 = clock(), cpu()
            _, r_re = tick(s, "rebuild", i)
            t2 = clock()
            residual_dynamics(s.estimator_models["residual"], i.q_prev, i.v_prev, i.v, i.dt,
                              i.u_prev, i.JtL_prev)
            t3 = clock()
            c4, t4 = cpu(), clock()
            _, r_dr = tick(s, "drake", i)
            t5, c5 = clock(), cpu()
            out["drake"].append((t5 - t4) / 1e3)
            out["drake_cpu"].append((c5 - c4) / 1e3)
            out["osqp_drake"].append(r_dr.solve_time_s * 1e6)
            out["max_du_drake"].append(float(np.max(np.abs(r_up.u - r_dr.u))))
            up, re = (t1 - t0) / 1e3, (t2 - t1) / 1e3
            out["update"].append(up)
            out["update_cpu"].append((c1 - c0) / 1e3)
            out["rebuild"].append(re)
            out["ratio"].append(re / up)
            out["residual"].append((t3 - t2) / 1e3)
            out["osqp"].append(r_up.solve_time_s * 1e6)
            out["osqp_rebuild"].append(r_re.solve_time_s * 1e6)
            out["max_du"].append(float(np.max(np.abs(r_dr.u - r_re.u))))
            prime_shared(s, i)
            c6 = cpu()
            _, r_sh = shared_tick(s, i)
            c7 = cpu()
            out["shared_cpu"].append((c7 - c6) / 1e3)
            out["ratio_shared"].append((c1 - c0) / max(c7 - c6, 1))
            out["max_du_shared"].append(float(np.max(np.abs(r_up.u - r_sh.u))))
    return out


def torque_difference(s: TickSetup) -> float:
    """max over the states of |u_drake − u_rebuild| (both from a fresh solve)."""
    return max(float(np.max(np.abs(s.drake_qp.solve(i.q, i.v, s.gait, i.force).u
                                   - s.rebuilt_qp.solve(i.q, i.v, s.gait, i.force).u)))
               for i in s.inputs)
