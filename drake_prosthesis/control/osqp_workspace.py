"""A persistent OSQP workspace laid out from a ``MathematicalProgram``'s bindings.

Drake's ``OsqpSolver.Solve`` converts the program and sets OSQP up again on
every call. For a QP whose structure is fixed and whose coefficients change
every tick (the ID-CLF-QP of eq. 8-9), this module reads the program once —
the same stacking as ``OsqpSolver``: ½xᵀPx + qᵀx with P the upper triangle of
the quadratic costs' Q, then the rows of the linear constraints, the linear
equality constraints and the bounding boxes, in that order — and sets OSQP up
once (``osqp`` package, the same OSQP 1.x that Drake vendors) with a **fixed
sparsity pattern**: every entry of every binding's coefficient block, zero or
not. Each tick only the values change (``update``: Px, q, Ax, l, u; a numeric
refactorization, no new setup), and OSQP starts from the last tick's primal and
dual solution (``warm``).

The program stays the one formulation: the layout comes from its bindings, and
``set_*`` take each binding's coefficients exactly as its ``UpdateCoefficients``
would (``load_program`` reads them from the bindings themselves).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np
import osqp
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram

#: OSQP's infinity: larger bounds are "none" (``osqp.constant("OSQP_INFTY")``).
OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))
SOLVED = int(osqp.constant("OSQP_SOLVED"))
#: OSQP's "interrupted" status: its solve catches SIGINT (Ctrl-C) itself, returns with
#: this status and Python never sees the signal.
INTERRUPTED = int(osqp.constant("OSQP_SIGINT"))


class Solution(NamedTuple):
    """One solve: OSQP's status_val, x, its run_time (s) and the wall time of the call."""

    status: int
    x: np.ndarray
    run_time_s: float
    wall_time_s: float


class OsqpWorkspace:
    """``prog``'s QP in one OSQP workspace, set up once; ``settings`` are OSQP's (1.x
    names: eps_abs, eps_rel, max_iter, polishing, rho, adaptive_rho_interval, …).

    Supports one quadratic cost, linear costs, linear (equality) constraints and
    bounding boxes; anything else is refused at construction.
    The coefficients are held as dense P and A; the CSC values are read from them at
    the fixed pattern (every entry of every binding's block; P's upper triangle).
    Bounding boxes are read from the program at construction (``load_program`` reads
    every binding again); the costs and linear constraints change with ``set_*``.
    """

    def __init__(self, prog: MathematicalProgram, settings: dict):
        others = sum(len(bindings) for bindings in (
            prog.generic_costs(), prog.generic_constraints(), prog.lorentz_cone_constraints(),
            prog.linear_complementarity_constraints(), prog.positive_semidefinite_constraints()))
        if others or len(prog.quadratic_costs()) > 1:
            raise ValueError("OsqpWorkspace takes one quadratic cost, linear costs, linear "
                             "(equality) constraints and bounding boxes")
        self.prog = prog
        n = self.n = prog.num_vars()

        def columns(binding) -> slice | np.ndarray:
            idx = np.asarray(prog.FindDecisionVariableIndices(binding.variables()))
            contiguous = len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx)))
            return slice(int(idx[0]), int(idx[0]) + len(idx)) if contiguous else idx

        # Rows of A: linear constraints, linear equalities, bounding boxes (OsqpSolver's order).
        self._constraints = ([("linear", b) for b in prog.linear_constraints()]
                             + [("equality", b) for b in prog.linear_equality_constraints()]
                             + [("box", b) for b in prog.bounding_box_constraints()])
        self._rows, self._cols, row = [], [], 0
        for _, binding in self._constraints:
            rows = binding.evaluator().num_constraints()
            self._rows.append(slice(row, row + rows))
            self._cols.append(columns(binding))
            row += rows
        self.m = row
        self._cost_cols = [columns(b) for b in prog.quadratic_costs()]
        self._linear_costs = [(b.evaluator(), columns(b)) for b in prog.linear_costs()]
        # The fixed pattern: each binding's whole block (P: its upper triangle).
        P_mask, A_mask = np.zeros((n, n), bool), np.zeros((self.m, n), bool)
        for cols in self._cost_cols:
            P_mask[np.ix_(*(np.arange(n)[cols],) * 2)] = True
        P_mask = np.triu(P_mask | P_mask.T)
        for (kind, _), rows, cols in zip(self._constraints, self._rows, self._cols, strict=True):
            if kind == "box":   # the identity on its variables
                A_mask[np.arange(rows.start, rows.stop), np.arange(n)[cols]] = True
            else:
                block = A_mask[rows]
                block[:, cols] = True
        # Dense coefficient buffers in column-major order, so that their CSC values
        # are one take at the pattern's flat indices.
        self._P = np.zeros((n, n), order="F")
        self._A = np.zeros((self.m, n), order="F")
        self._q, self._l, self._u = np.zeros(n), np.zeros(self.m), np.zeros(self.m)
        self._P_flat, self._A_flat = self._P.ravel(order="F"), self._A.ravel(order="F")  # views
        self._P_nz = np.flatnonzero(P_mask.ravel(order="F"))
        self._A_nz = np.flatnonzero(A_mask.ravel(order="F"))
        # Held, so each evaluator's Python object (and its id) stays the one callers hold.
        self._evaluators = ([b.evaluator() for _, b in self._constraints]
                            + [b.evaluator() for b in prog.quadratic_costs()])
        self._constraint_index = {id(b.evaluator()): k
                                  for k, (_, b) in enumerate(self._constraints)}
        self._cost_index = {id(b.evaluator()): k for k, b in enumerate(prog.quadratic_costs())}
        self.load_program()
        P, A = sp.csc_matrix(P_mask, dtype=float), sp.csc_matrix(A_mask, dtype=float)
        P.data[:], A.data[:] = self.csc_values()
        # What the setup saw (OSQP scales the problem from it): ``restart`` repeats it.
        self._setup = (P, self._q.copy(), A, self._l.copy(), self._u.copy(), dict(settings))
        self.restart()

    def restart(self) -> None:
        """A new OSQP workspace, set up as at construction: nothing of earlier solves
        is left (a warm start, adapted ρ, iterates), as at the start of a new run."""
        P, q, A, lower, upper, settings = self._setup
        self.solver = osqp.OSQP()
        self.solver.setup(P, q, A, lower, upper, warm_starting=True, **settings)
        # The osqp package's compiled solver: its update/solve without the Python
        # wrapper's per-call bookkeeping (derivative caches, a namespace per result).
        self._osqp = self.solver._solver
        self._rho = float(settings.get("rho", self.solver.settings.rho))
        self._cold = True

    # --- coefficients ------------------------------------------------------
    def set_quadratic_cost(self, evaluator, Q: np.ndarray, b: np.ndarray) -> None:
        """A quadratic cost's ½xᵀQx + bᵀx (its ``UpdateCoefficients(Q, b)``); the only
        quadratic cost if there are linear costs on its variables."""
        cols = self._cost_cols[self._cost_index[id(evaluator)]]
        if isinstance(cols, slice):
            self._P[cols, cols] = Q
        else:
            self._P[np.ix_(cols, cols)] = Q
        if self._linear_costs:
            self._q[:] = 0.0
            self._q[cols] += b
            self._add_linear_costs()
        else:
            self._q[cols] = b

    def set_linear_constraint(self, evaluator, A: np.ndarray, lb: np.ndarray,
                              ub: np.ndarray) -> None:
        """lb ≤ A x ≤ ub of a linear (or equality: lb = ub) constraint."""
        k = self._constraint_index[id(evaluator)]
        rows, cols = self._rows[k], self._cols[k]
        block = self._A[rows]
        block[:, cols] = A
        np.maximum(lb, -OSQP_INFTY, out=self._l[rows])
        np.minimum(ub, OSQP_INFTY, out=self._u[rows])

    def load_program(self) -> None:
        """Every binding's coefficients, read from the program."""
        self._q[:] = 0.0
        self._add_linear_costs()
        for binding in self.prog.quadratic_costs():
            e = binding.evaluator()
            self.set_quadratic_cost(e, e.Q(), e.b())
        for (kind, binding), rows, cols in zip(self._constraints, self._rows, self._cols,
                                               strict=True):
            e = binding.evaluator()
            if kind == "box":
                self._A[np.arange(rows.start, rows.stop), np.arange(self.n)[cols]] = 1.0
                np.maximum(e.lower_bound(), -OSQP_INFTY, out=self._l[rows])
                np.minimum(e.upper_bound(), OSQP_INFTY, out=self._u[rows])
            else:
                self.set_linear_constraint(e, e.GetDenseA(), e.lower_bound(), e.upper_bound())

    def _add_linear_costs(self) -> None:
        for evaluator, cols in self._linear_costs:
            self._q[cols] += evaluator.a()

    def csc_values(self) -> tuple[np.ndarray, np.ndarray]:
        """The CSC values of P and A (in the fixed pattern) from the dense buffers."""
        return self._P_flat[self._P_nz], self._A_flat[self._A_nz]

    # --- solving -----------------------------------------------------------
    def solve(self, warm: bool = True) -> Solution:
        """Hands the current values to OSQP and solves, from the last solution (x, y and
        the adapted ρ) if ``warm`` and the last solve solved, else as a new workspace
        would (x = y = 0, the initial ρ)."""
        t0 = time.perf_counter()
        Px, Ax = self.csc_values()
        self._osqp.update_data_vec(q=self._q, l=self._l, u=self._u)
        self._osqp.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
        if not warm or self._cold:   # as a new workspace: x = y = 0, the initial ADMM ρ
            self._osqp.warm_start(np.zeros(self.n), np.zeros(self.m))
            self._osqp.update_rho(self._rho)
        self._osqp.solve()
        info = self._osqp.info
        status = int(info.status_val)
        if status == INTERRUPTED:   # the user's Ctrl-C, taken by OSQP: hand it back
            raise KeyboardInterrupt("Ctrl-C during an OSQP solve")
        x = np.array(self._osqp.solution.x)
        self._cold = status != SOLVED     # OSQP reports "solved" only for a finite x
        return Solution(status, x, float(info.run_time), time.perf_counter() - t0)

    def memory(self) -> tuple:
        """What the next warm-started solve starts from (outside any Drake context):
        the last solution's x, y, whether it solved and the ADMM ρ it adapted to
        (``set_memory`` restores it)."""
        sol = self._osqp.solution
        return (np.array(sol.x), np.array(sol.y), self._cold,
                float(self._osqp.get_settings().rho))

    def set_memory(self, memory: tuple) -> None:
        """The next solve warm-started from ``memory`` (a ``memory()`` of this workspace),
        in a workspace set up anew: OSQP keeps more than x, y and ρ between solves, and a
        restored memory on a used workspace does not give the same solve twice."""
        x, y, cold, rho = memory
        self.restart()   # a fresh workspace (nothing of the solves since), then the memory
        self._osqp.update_rho(rho)
        self._osqp.warm_start(x, y)
        self._cold = cold

    def reset(self) -> None:
        """The next solve starts from zero (as a new workspace would)."""
        self._cold = True
