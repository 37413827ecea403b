"""The ID-CLF-QP of paper eq. 8 (+F_f) and eq. 9 (+𝓕^est), after Reher & Ames.

Decision variables Υ = (q̈̄, u_s, λ̄_h, δ). Per tick

    min  ‖J̇_c q̄̇ + J_c q̈̄ − μ_pd‖² + σ W(Υ) + ρ δ
    s.t. D̄ q̈̄ + H̄ = B̄ u_s + J̄_hᵀ λ̄_h + F                              (eq. 4)
         L_F V + L_G V (J̇_y q̄̇ + J_y q̈̄) ≤ −(γ/ε) V + δ,   δ ≥ 0
         −u_max ≤ u_s ≤ u_max

with J_c = (J_y; J̄_h), μ_pd = (ν_pd; 0): the outputs track ν_pd and the
stance-foot constraint is soft, as in the paper. F is the interaction term:
J̄_fᵀ F_f (ID-CLF-QP+F_f), the residual-dynamics estimate 𝓕^avg (+F_est), or
zero (the force-blind ID-CLF-QP). It may depend on the torque, F = F⁰ + F_u u_s
(beyond the paper, +F_f consistent with the QP's own torque: J̄_fᵀ(F⁰ + G u_s)):
F_u moves to the decision variables' side of eq. 4, and the program is still a
QP. No inertia matrix is inverted.

The program is built once with zero matrices; each tick only the
coefficients change and OSQP solves. Two backends (``QPWeights.backend``):
``osqp-workspace`` hands the coefficients to one persistent OSQP workspace laid
out from the program's bindings (``control.osqp_workspace``: numeric update,
warm start from the last tick's primal and dual solution, no new setup);
``drake-osqp``, the reference, writes them into the program
(``UpdateCoefficients``) and calls Drake's ``OsqpSolver``, which sets OSQP up
again every call (optionally warm-started from the last solved tick's Υ:
``QPWeights.warm_start``, off by default). A tick OSQP does not solve can be
solved again by Clarabel (``QPWeights.fallback_solver``) before it counts as a
failure.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time
from typing import NamedTuple

import numpy as np
from pydrake.solvers import (
    ClarabelSolver,
    LinearConstraint,
    LinearEqualityConstraint,
    MathematicalProgram,
    OsqpSolver,
    QuadraticCost,
    SolverOptions,
)

from drake_prosthesis.control.osqp_workspace import OsqpWorkspace
from drake_prosthesis.control.res_clf import RESCLF
from drake_prosthesis.gait.gait_file import DomainGait
from drake_prosthesis.gait.outputs import OutputTerms, output_terms
from drake_prosthesis.plant.constraints import stack
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem

OSQP_SOLVED = 1  # OSQP's status_val for "solved" ("solved inaccurate" also reports success)
#: Status of a tick whose coefficients are not finite (a NaN force or state):
#: not handed to OSQP (Drake refuses non-finite coefficients), not solved.
NOT_FINITE = -100
#: Status of a tick OSQP did not solve and the interior-point fallback did
#: (``QPWeights.fallback_solver``): solved.
FALLBACK_SOLVED = 101
#: How the in-loop QP is solved (``QPWeights.backend``).
QP_BACKENDS = ("osqp-workspace", "drake-osqp")


@dc.dataclass
class QPWeights:
    """σ (regularization W(Υ) = ‖Υ‖²) and ρ (relaxation) of eq. 8-9."""

    sigma: float = 1e-7
    rho: float = 1e4
    max_iter: int = 20000
    #: Start OSQP from the last tick's solution (otherwise from its default).
    warm_start: bool = False
    #: Divide each row of the dynamics equality by its largest coefficient before
    #: OSQP sees it (the same constraint). OSQP's stopping tolerances are relative
    #: to the constraint scale: with a subsystem model carrying the human (D̄ ~100×
    #: the prosthesis's) the unscaled rows stop it ~3 % short in u_s.
    scale_dynamics: bool = False
    #: OSQP's adaptive_rho_interval (0: its default, which picks the interval from
    #: the setup time, not deterministic) and its initial ADMM step ρ_ADMM (0: its
    #: default, 0.1). With the human in the model, near an active CLF constraint,
    #: the defaults hit max_iter on about 1 tick in 1000; 50 and 1e-3 solved all
    #: 14 such ticks of two 20-step runs, in at most 6 ms.
    adaptive_rho_interval: int = 0
    admm_rho: float = 0.0
    #: When OSQP does not solve a tick, solve the same program with Clarabel (an
    #: interior-point method: slower to set up, not troubled by the conditioning
    #: that stalls ADMM); such a tick reports ``FALLBACK_SOLVED``.
    fallback_solver: bool = False
    #: ``QP_BACKENDS``: one persistent OSQP workspace (warm-started every tick) or
    #: Drake's ``OsqpSolver`` on the program (a new OSQP setup every tick).
    backend: str = "drake-osqp"


def osqp_options(max_iter: int, adaptive_rho_interval: int = 0, admm_rho: float = 0.0
                 ) -> SolverOptions:
    """Drake's ``OsqpSolver`` options of the in-loop QPs: tolerances 1e-7, polishing, and
    the ADMM settings of ``QPWeights`` where set (0: OSQP's own)."""
    options = SolverOptions()
    for key, value in (("eps_abs", 1e-7), ("eps_rel", 1e-7), ("max_iter", max_iter),
                       ("polishing", 1), ("verbose", 0)):
        options.SetOption(OsqpSolver.id(), key, value)
    if adaptive_rho_interval:
        options.SetOption(OsqpSolver.id(), "adaptive_rho_interval", adaptive_rho_interval)
    if admm_rho:
        options.SetOption(OsqpSolver.id(), "rho", admm_rho)
    return options


def solve_program(solver: OsqpSolver, fallback: ClarabelSolver | None,
                  prog: MathematicalProgram, guess: np.ndarray | None,
                  options: SolverOptions) -> tuple[np.ndarray, int]:
    """(x, status): OSQP on ``prog``, then the fallback for a tick OSQP does not solve
    (``FALLBACK_SOLVED`` when it does). x is the program's whole decision vector."""
    result = solver.Solve(prog, guess, options)
    status = int(result.get_solver_details().status_val)
    if status != OSQP_SOLVED and fallback is not None:
        second = fallback.Solve(prog, None, None)
        if second.is_success():
            result, status = second, FALLBACK_SOLVED
    return result.get_x_val(), status


class QPSizes(NamedTuple):
    """Block sizes of Υ = (q̈̄, u_s, λ̄_h, δ): η̄, the prosthesis torques, the contact rows."""

    nv: int
    nu: int
    nh: int


@dc.dataclass(frozen=True)
class QPEvaluators:
    """The parts of the program whose coefficients change every tick."""

    #: ‖J̇_c q̄̇ + J_c q̈̄ − μ_pd‖² + σ W(Υ) + ρ δ, as ½ΥᵀQΥ + bᵀΥ.
    cost: QuadraticCost
    #: D̄ q̈̄ − (B̄ + F_u) u_s − J̄_hᵀ λ̄_h = F − H̄ (eq. 4).
    dynamics: LinearEqualityConstraint
    #: L_G V J_y q̈̄ − δ ≤ −(γ/ε) V − L_F V − L_G V J̇_y q̄̇.
    clf: LinearConstraint


@dc.dataclass
class QPResult:
    u: np.ndarray
    lam: np.ndarray
    qdd: np.ndarray
    delta: float
    V: float
    Vdot: float
    bound: float
    status: int
    solve_time_s: float
    outputs: OutputTerms
    J_h: np.ndarray

    @property
    def success(self) -> bool:
        return (self.status in (OSQP_SOLVED, FALLBACK_SOLVED)
                and bool(np.all(np.isfinite(self.u))))


@dc.dataclass
class QPMatrices:
    """One tick's cost (½ΥᵀQΥ + bᵀΥ), dynamics equality, CLF row and the terms
    they came from."""

    Q: np.ndarray
    b: np.ndarray
    Aeq: np.ndarray
    beq: np.ndarray
    Aclf: np.ndarray
    clf_ub: float
    outputs: OutputTerms
    J_h: np.ndarray
    V: float
    LfV: float
    LgV: np.ndarray
    bound: float

    @property
    def finite(self) -> bool:
        """No NaN or infinity in any coefficient (one sum: a NaN or inf propagates)."""
        return math.isfinite(self.Q.sum() + self.b.sum() + self.Aeq.sum() + self.beq.sum()
                             + self.Aclf.sum() + self.clf_ub)


class IDCLFQP:
    """The stance-phase ID-CLF-QP on the prosthesis subsystem model (ps domain)."""

    def __init__(self, subsystem: ProsthesisSubsystem, clf: RESCLF, u_max: np.ndarray,
                 weights: QPWeights | None = None):
        self.sub = subsystem
        self.model = subsystem.model
        self.clf = clf
        self.weights = weights or QPWeights()
        self.u_max = np.asarray(u_max, float)
        nv, nu = self.model.nv, self.model.B.shape[1]
        self.contacts = subsystem.stance_constraints()
        nh = sum(c.size for c in self.contacts)
        self.sizes = QPSizes(nv, nu, nh)
        prog = MathematicalProgram()
        self.qdd = prog.NewContinuousVariables(nv, "qdd")
        self.u = prog.NewContinuousVariables(nu, "u_s")
        self.lam = prog.NewContinuousVariables(nh, "lambda_h")
        self.delta = prog.NewContinuousVariables(1, "delta")
        self.vars = np.concatenate([self.qdd, self.u, self.lam, self.delta])
        assert list(prog.FindDecisionVariableIndices(self.vars)) == list(range(len(self.vars)))
        n = len(self.vars)
        cost = prog.AddQuadraticCost(np.eye(n), np.zeros(n), self.vars, is_convex=True)
        dynamics = prog.AddLinearEqualityConstraint(np.zeros((nv, n)), np.zeros(nv), self.vars)
        clf_row = prog.AddLinearConstraint(np.zeros((1, n)), np.array([-np.inf]), np.zeros(1),
                                           self.vars)
        self.torque_box = prog.AddBoundingBoxConstraint(-self.u_max, self.u_max, self.u)
        prog.AddBoundingBoxConstraint(0.0, np.inf, self.delta)
        self.prog = prog
        self.evaluators = QPEvaluators(cost.evaluator(), dynamics.evaluator(),
                                       clf_row.evaluator())
        self.solver = OsqpSolver()
        self.fallback = ClarabelSolver() if self.weights.fallback_solver else None
        self.options = osqp_options(self.weights.max_iter, self.weights.adaptive_rho_interval,
                                    self.weights.admm_rho)
        self._last_x: np.ndarray | None = None
        if self.weights.backend not in QP_BACKENDS:
            raise ValueError(f"unknown QP backend {self.weights.backend!r} "
                             f"(valid: {', '.join(QP_BACKENDS)})")
        self.workspace = (OsqpWorkspace(prog, self._workspace_settings())
                          if self.weights.backend == "osqp-workspace" else None)
        # Constant blocks of the matrices, filled in place each tick.
        self._Q = np.zeros((n, n))
        self._Q_regularization = 2.0 * self.weights.sigma * np.eye(n)
        self._b = np.zeros(n)
        self._b[-1] = self.weights.rho   # ρ δ; the other entries are set each tick
        ny = len(self.clf.Kp)
        self._J_c = np.zeros((ny + nh, nv))
        self._r_c = np.zeros(ny + nh)
        self._no_lower_bound = np.array([-np.inf])
        self._Aeq = np.zeros((nv, n))
        self._Aclf = np.zeros((1, n))
        self._Aclf[0, -1] = -1.0

    def _workspace_settings(self) -> dict:
        """The OSQP settings of ``options`` under the osqp package's names."""
        w = self.weights
        # adaptive_rho_interval always: 0 is OSQP's "4 × check_termination", as Drake's
        # vendored OSQP has it by default (the osqp package's default is 50).
        settings = {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": w.max_iter, "polishing": True,
                    "verbose": False, "adaptive_rho_interval": w.adaptive_rho_interval}
        if w.admm_rho:
            settings["rho"] = w.admm_rho
        return settings

    def assemble(self, q: np.ndarray, v: np.ndarray, gait: DomainGait, force: np.ndarray,
                 force_per_u: np.ndarray | None = None) -> QPMatrices:
        """The tick's matrices of eq. 8-9 at (q̄, q̄̇), written into the held buffers;
        the interaction term is ``force`` + ``force_per_u`` u_s (η̄ and η̄ × n_u)."""
        nv, nu, nh = self.sizes
        out = output_terms(self.model, q, v, gait)
        m = self.model
        D, H = m.mass_matrix(q), m.bias(q, v)
        contacts = stack(m, self.contacts, q, v)
        J_h = contacts.J
        xi = np.concatenate([out.y, out.y_dot])
        V, LfV, LgV = self.clf.terms(xi)
        nu_pd = self.clf.nu_pd(out.y, out.y_dot)

        ny = len(out.y)
        J_c, r_c = self._J_c, self._r_c        # J_c = (J_y; J̄_h), J̇_c q̄̇ − μ_pd
        J_c[:ny], J_c[ny:] = out.J, J_h
        r_c[:ny], r_c[ny:] = out.Jdot_v - nu_pd, contacts.Jdot_v
        Q, b = self._Q, self._b
        np.copyto(Q, self._Q_regularization)
        Q[:nv, :nv] += 2.0 * J_c.T @ J_c
        b[:nv] = 2.0 * r_c @ J_c
        self._Aeq[:, :nv] = D
        if force_per_u is None:
            np.negative(m.B, out=self._Aeq[:, nv:nv + nu])
        else:
            np.negative(m.B + force_per_u, out=self._Aeq[:, nv:nv + nu])
        self._Aeq[:, nv + nu:nv + nu + nh] = -J_h.T
        bound = -self.clf.rate * V
        self._Aclf[0, :nv] = LgV @ out.J
        clf_ub = bound - LfV - LgV @ out.Jdot_v
        return QPMatrices(Q, b, self._Aeq, force - H, self._Aclf, float(clf_ub), out, J_h,
                          V, LfV, LgV, bound)

    def cold_start(self) -> None:
        """The next solve starts as the first of a run does (no warm start from a solve
        of an earlier run): the warm start is solver memory outside the Drake context."""
        self._last_x = None
        if self.workspace is not None:
            self.workspace.restart()

    def solver_memory(self) -> tuple:
        """The solver memory outside the Drake context (the last solution the next
        solve is warm-started from), for ``set_solver_memory``: a restart that
        reproduces a run from the middle (``experiments.real_loop``)."""
        ws = None if self.workspace is None else self.workspace.memory()
        return (None if self._last_x is None else self._last_x.copy(), ws)

    def set_solver_memory(self, memory: tuple) -> None:
        last_x, ws = memory
        self._last_x = None if last_x is None else last_x.copy()
        if ws is not None and self.workspace is not None:
            self.workspace.set_memory(ws)

    def solve(self, q: np.ndarray, v: np.ndarray, gait: DomainGait, force: np.ndarray,
              force_per_u: np.ndarray | None = None) -> QPResult:
        """One tick: update the QP's coefficients in place with the interaction term
        ``force`` (+ ``force_per_u`` u_s) and solve."""
        mats = self.assemble(q, v, gait, force, force_per_u)
        if not mats.finite:
            if self.workspace is not None:
                self.workspace.reset()
            return self.not_solved(mats)
        if self.workspace is not None:
            return self.run_workspace(mats)
        self.write_program(mats)
        return self.run_solver(self.prog, self.vars, mats)

    def _dynamics_rows(self, mats: QPMatrices) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 4 as the program holds it: each row divided by its largest coefficient
        if ``scale_dynamics``."""
        if self.weights.scale_dynamics:
            row = 1.0 / np.abs(mats.Aeq).max(axis=1)
            return mats.Aeq * row[:, None], mats.beq * row
        return mats.Aeq, mats.beq

    def write_program(self, mats: QPMatrices) -> None:
        """The tick's coefficients into the program's bindings (``UpdateCoefficients``)."""
        e = self.evaluators
        e.cost.UpdateCoefficients(mats.Q, mats.b, is_convex=True)
        e.dynamics.UpdateCoefficients(*self._dynamics_rows(mats))
        e.clf.UpdateCoefficients(mats.Aclf, self._no_lower_bound, np.array([mats.clf_ub]))

    def run_workspace(self, mats: QPMatrices) -> QPResult:
        """The tick's coefficients into the persistent OSQP workspace, one warm-started
        solve; a tick it does not solve goes to the fallback on the program."""
        ws, e = self.workspace, self.evaluators
        ws.set_quadratic_cost(e.cost, mats.Q, mats.b)
        Aeq, beq = self._dynamics_rows(mats)
        ws.set_linear_constraint(e.dynamics, Aeq, beq, beq)
        ws.set_linear_constraint(e.clf, mats.Aclf, self._no_lower_bound, np.array([mats.clf_ub]))
        t0 = time.perf_counter()
        solution = ws.solve()
        status, x = solution.status, solution.x
        if status != OSQP_SOLVED and self.fallback is not None:
            self.write_program(mats)
            second = self.fallback.Solve(self.prog, None, None)
            if second.is_success():
                x, status = second.get_x_val(), FALLBACK_SOLVED
        return self._result(x, status, time.perf_counter() - t0, mats)

    def not_solved(self, mats: QPMatrices) -> QPResult:
        """The result of a tick that could not be posed: NaN torque, ``NOT_FINITE``."""
        nv, nu, nh = self.sizes
        nan = np.full(nu, np.nan)
        return QPResult(nan, np.full(nh, np.nan), np.full(nv, np.nan), np.nan, mats.V, np.nan,
                        mats.bound, NOT_FINITE, 0.0, mats.outputs, mats.J_h)

    def run_solver(self, prog: MathematicalProgram, variables: np.ndarray,
                   mats: QPMatrices) -> QPResult:
        """OSQP on ``prog``, and the result with V̇. ``variables`` is Υ, which must be
        ``prog``'s whole decision vector in creation order (read with ``get_x_val``)."""
        t0 = time.perf_counter()
        guess = self._last_x if self.weights.warm_start else None
        x, status = solve_program(self.solver, self.fallback, prog, guess, self.options)
        solve_time = time.perf_counter() - t0
        if self.weights.warm_start:
            solved = status in (OSQP_SOLVED, FALLBACK_SOLVED) and np.all(np.isfinite(x))
            self._last_x = x.copy() if solved else None
        return self._result(x, status, solve_time, mats)

    def _result(self, x: np.ndarray, status: int, solve_time: float,
                mats: QPMatrices) -> QPResult:
        """Υ = x split into its blocks, with V̇ along q̈̄."""
        nv, nu, nh = self.sizes
        qdd, u = x[:nv], x[nv:nv + nu]
        lam, delta = x[nv + nu:nv + nu + nh], float(x[-1])
        out = mats.outputs
        Vdot = mats.LfV + float(mats.LgV @ (out.Jdot_v + out.J @ qdd))
        return QPResult(u, lam, qdd, delta, mats.V, Vdot, mats.bound, status, solve_time, out,
                        mats.J_h)
