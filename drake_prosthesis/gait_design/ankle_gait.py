"""A gait for the knee-ankle model with flat feet (issue 18 item 1; paper §IV, §V).

The same two-domain DirectCollocation as ``optimization`` (the same data, the
same phase variable, costs and feasibility constraints), on the full
configuration: ankles actuated, each domain's stance foot **flat** on the ground
(the hardware's assumption, §IV), and six outputs — the four of the paper's
simulation plus the human's left ankle and the prosthesis ankle, each following
the data's ankle angle (the left half a cycle later).

What the flat foot changes, domain by domain (``PinnedModel`` on the full model):

* the stance pin (the stance foot's pitch) is held at 0 at every knot, and its
  input is the **ground's moment** on the foot about the sole (an actuator on the
  pin, ``GROUND_MOMENT``): the centre of pressure it implies, −M/F_z, must lie
  between heel and toe (two rows of ``KnotConstraint``);
* the **flat-foot strike**: at the guard the swing foot's pitch is 0 (heel and toe
  reach the ground together, since its sole is on the ground), and the impact map
  has three rows for the new stance foot (sole x, z and the foot's pitch), its
  impulse (Λ_x, Λ_z, Λ_M) in the friction cone and its centre of pressure on the
  foot;
* the trailing foot leaves the ground flat or heel first: its heel and toe move up
  (ż ≥ 0) just after the impact, and the swing foot's heel and toe stay above the
  ground in swing.

The result is a gait file (``models/gait/knee_ankle.yaml``) beside the default one;
the default gait file and the default problem are untouched (``GaitProblem``'s
defaults build the same program as before).

    python -m drake_prosthesis.gait_design.ankle_gait [--out models/gait/knee_ankle.yaml]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.planning import DirectCollocationConstraint

from drake_prosthesis.common.config_io import dump_typed
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_text
from drake_prosthesis.control.ankle_pd import AnklePDConfig, AnkleSetPoints
from drake_prosthesis.gait.bezier import fit_bezier
from drake_prosthesis.gait.gait_file import (
    REPO_GAIT_DIR,
    Gait,
    save_gait,
)
from drake_prosthesis.gait_design.mocap import load_human_gait
from drake_prosthesis.gait_design.optimization import (
    DOMAINS,
    DomainSpec,
    GaitOptions,
    GaitProblem,
    GaitSolution,
    _Domain,
    _posed_full_q,
    human_targets,
    stance_angle,
)
from drake_prosthesis.gait_design.pinned_model import PinnedModel
from drake_prosthesis.models.names import PITCH
from drake_prosthesis.plant.flat_foot import flat_foot_contact
from drake_prosthesis.plant.stance_pinned import PIN

#: The outputs of the knee-ankle gait: the paper's four and both ankles.
ANKLE_OUTPUTS = ("left_hip", "left_knee", "left_ankle", "right_hip", "prosthesis_knee",
                 "prosthesis_ankle")
#: The pin's input: the ground's moment on the flat stance foot about its sole (N m, +y).
GROUND_MOMENT = "ground_moment"
KNEE_ANKLE_GAIT_FILE = REPO_GAIT_DIR / "knee_ankle.yaml"
#: The prosthesis ankle PD whose set points reproduce the gait's ankle torque.
KNEE_ANKLE_PD_FILE = REPO_GAIT_DIR / "knee_ankle_ankle_pd.yaml"
#: Its gains (N m/rad, N m s/rad): ESTIMATES (the paper gives none), near a human
#: ankle's stance quasi-stiffness.
ANKLE_PD_GAINS = (400.0, 5.0)
#: The swing ankle's torque bound in the gait (N m; a human's is a few N m in swing).
SWING_ANKLE_TORQUE_NM = 20.0
#: The trailing foot's heel and toe leave the ground at least this fast after the
#: impact (m/s). At 0 the optimum lifts it off at rest: heel, toe and sole rows active
#: together with the impulse's friction bound and the trailing ankle's impact row, a
#: degenerate active set (SNOPT's multipliers 1e10, "infeasibilities minimized").
LIFT_OFF_SPEED_MPS = 0.02
#: SNOPT's scale of the swing ankle's torque (N m; the others' is 50).
SWING_ANKLE_TORQUE_SCALE = 1.0
#: The centre of pressure stays this fraction of the way from the sole to heel / toe.
COP_MARGIN = 0.8


def _side(sole: str) -> str:
    return sole.removesuffix("_sole")


class _HeldDynamics:
    """The pinned chain's dynamics with its pin (the flat stance foot) held at rest:
    v̇_J = M_JJ⁻¹ (B_J u + (g − C)_J) on the joints J, v̇_pin = 0, and the pin's
    generalized force that holds it (the ground's moment about the sole),
    τ_pin = M_pJ v̇_J − (g − C)_p — each with its Jacobian in (x, u), from one
    ``knot_terms`` pass (x must have the pin at rest)."""

    def __init__(self, model: PinnedModel):
        self.m = model
        self.pin = model.plant.GetJointByName(PIN).velocity_start()
        self.J = [i for i in range(model.nv) if i != self.pin]
        self.nx, self.nu = 2 * model.nq, model.B.shape[1]

    def __call__(self, x: np.ndarray):
        """(f, ∂f/∂x, ∂f/∂u, τ_pin, ∂τ_pin/∂x, ∂τ_pin/∂u) at x for the input u given
        later: returns a function of u (the terms are linear in u)."""
        m, J, p, nq = self.m, self.J, self.pin, self.m.nq
        t = m.knot_terms(x, ())
        MJJ = t.M[np.ix_(J, J)]
        BJ = m.B[J]
        def at(u: np.ndarray):
            vdJ = np.linalg.solve(MJJ, BJ @ u + t.rhs[J])
            dvdJ_x = np.linalg.solve(MJJ, t.drhs[J] - np.einsum("ijk,j->ik",
                                                                t.dM[np.ix_(J, J)], vdJ))
            dvdJ_u = np.linalg.solve(MJJ, BJ)
            f = np.concatenate([x[nq:], np.zeros(m.nv)])
            f[nq + np.array(J)] = vdJ
            df_x = np.zeros((self.nx, self.nx))
            df_x[:nq, nq:] = np.eye(nq)
            df_x[nq + np.array(J)] = dvdJ_x
            df_u = np.zeros((self.nx, self.nu))
            df_u[nq + np.array(J)] = dvdJ_u
            tau = t.M[p, J] @ vdJ - t.rhs[p]
            dtau_x = (np.einsum("jk,j->k", t.dM[p, J], vdJ) + t.M[p, J] @ dvdJ_x
                      - t.drhs[p])
            dtau_u = t.M[p, J] @ dvdJ_u
            return f, df_x, df_u, tau, dtau_x, dtau_u
        return at


def _autodiff_wrap(evaluate, z):
    """Calls ``evaluate(values) -> (f, J)`` for float or AutoDiffXd ``z``."""
    z = np.asarray(z)
    if z.dtype != object:
        return evaluate(z)[0]
    zv = np.array([e.value() for e in z])
    f, J = evaluate(zv)
    return InitializeAutoDiff(f, J @ ExtractGradient(z)).ravel()


class HeldFootCollocation:
    """Hermite-Simpson defects of one segment (Drake's ``DirectCollocationConstraint``
    form: ẋ_c − f(x_c, u_c), x_c = (x₀ + x₁)/2 + h (f₀ − f₁)/8, ẋ_c = −3 (x₀ − x₁)/(2h)
    − (f₀ + f₁)/4, u_c = (u₀ + u₁)/2) for the dynamics with the stance foot held
    (``_HeldDynamics``), over z = (h, x₀, x₁, u₀, u₁). The pin's rows vanish
    identically (its q = v = 0 at the knots, v̇ = 0) and are left out; the joints'
    velocity rows are times M_ii at q = 0 (torque units: M_ii runs from 84 kg m² at
    the stance ankle to 0.007 kg m² at the swing foot)."""

    def __init__(self, model: PinnedModel):
        self.dyn = _HeldDynamics(model)
        nq = model.nq
        pin = self.dyn.pin
        self.keep = [i for i in range(nq) if i != pin] + [nq + i for i in self.dyn.J]
        model.plant.SetPositions(model.context, np.zeros(nq))
        diag = np.diag(model.plant.CalcMassMatrix(model.context))
        self.scale = np.concatenate([np.ones(nq), diag])[self.keep]
        self.rows = len(self.keep)

    def __call__(self, z):
        return _autodiff_wrap(self.evaluate, z)

    def evaluate(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dyn = self.dyn
        nx, nu = dyn.nx, dyn.nu
        h, x0, x1 = z[0], z[1:1 + nx], z[1 + nx:1 + 2 * nx]
        u0, u1 = z[1 + 2 * nx:1 + 2 * nx + nu], z[1 + 2 * nx + nu:]
        f0, f0x, f0u = dyn(x0)(u0)[:3]
        f1, f1x, f1u = dyn(x1)(u1)[:3]
        xc = 0.5 * (x0 + x1) + h / 8 * (f0 - f1)
        uc = 0.5 * (u0 + u1)
        fc, fcx, fcu = dyn(xc)(uc)[:3]
        xdc = -1.5 * (x0 - x1) / h - 0.25 * (f0 + f1)
        r = xdc - fc
        n = len(z)
        dxc = np.zeros((nx, n))   # ∂x_c/∂z
        dxc[:, 0] = (f0 - f1) / 8
        dxc[:, 1:1 + nx] = 0.5 * np.eye(nx) + h / 8 * f0x
        dxc[:, 1 + nx:1 + 2 * nx] = 0.5 * np.eye(nx) - h / 8 * f1x
        dxc[:, 1 + 2 * nx:1 + 2 * nx + nu] = h / 8 * f0u
        dxc[:, 1 + 2 * nx + nu:] = -h / 8 * f1u
        dxd = np.zeros((nx, n))   # ∂ẋ_c/∂z
        dxd[:, 0] = 1.5 * (x0 - x1) / h**2
        dxd[:, 1:1 + nx] = -1.5 / h * np.eye(nx) - 0.25 * f0x
        dxd[:, 1 + nx:1 + 2 * nx] = 1.5 / h * np.eye(nx) - 0.25 * f1x
        dxd[:, 1 + 2 * nx:1 + 2 * nx + nu] = -0.25 * f0u
        dxd[:, 1 + 2 * nx + nu:] = -0.25 * f1u
        dfc = fcx @ dxc
        dfc[:, 1 + 2 * nx:1 + 2 * nx + nu] += 0.5 * fcu
        dfc[:, 1 + 2 * nx + nu:] += 0.5 * fcu
        dr = dxd - dfc
        k, s = self.keep, self.scale
        return s * r[k], s[:, None] * dr[k]


class GroundMomentConstraint:
    """u_pin − τ_pin(x, u) at a knot, z = (x, u): the ground-moment input is the moment
    that holds the flat stance foot (``_HeldDynamics``), so the pinned forward dynamics
    (``KnotConstraint``'s ground force and centre of pressure) have v̇_pin = 0."""

    def __init__(self, model: PinnedModel):
        self.dyn = _HeldDynamics(model)
        self.i_m = model.actuated.index(PIN)

    def __call__(self, z):
        return _autodiff_wrap(self.evaluate, z)

    def evaluate(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nx = self.dyn.nx
        x, u = z[:nx], z[nx:]
        tau, dtau_x, dtau_u = self.dyn(x)(u)[3:]
        jac = np.concatenate([-dtau_x, -dtau_u])
        jac[nx + self.i_m] += 1.0
        return np.array([u[self.i_m] - tau]), jac.reshape(1, -1)


class AnkleGaitProblem(GaitProblem):
    """The two-domain program of ``GaitProblem`` on the knee-ankle model, flat feet."""

    config = "full"
    outputs = ANKLE_OUTPUTS
    impulse_size = 3

    #: The data-based guess's torques with gravity (the base problem's leave it out).
    initial_guess_gravity = True

    def __init__(self, human, options: GaitOptions | None = None, params=None,
                 seed: Gait | GaitSolution | None = None, cop_margin: float = COP_MARGIN,
                 ankle_weight: float = 1.0, warm: np.ndarray | None = None):
        """``seed``: a point-foot gait (the default one) to start from, its feet made flat
        (hips and knees from its Bézier outputs, both ankles keeping their feet level;
        velocities by differences, torques by inverse dynamics); a converged point-foot
        ``GaitSolution`` (its knots and time law, ``_seed_from_solution``); None: the
        data posed. ``cop_margin``: the centre of pressure stays within this fraction of
        the heel and toe distances (the homotopy widens it: > 1 is off the foot).
        ``ankle_weight``: the ankle outputs' weight in the data cost (the others 1).
        ``warm``: all decision variables from an earlier solve of the same shape."""
        if not cop_margin > 0:
            raise UserError(f"cop_margin must be positive, got {cop_margin}")
        if not ankle_weight >= 0:
            raise UserError(f"ankle_weight must be non-negative, got {ankle_weight}")
        self.seed = seed
        self.cop_margin, self.ankle_weight = cop_margin, ankle_weight
        super().__init__(human, options, params)
        self._scale_collocation()
        if warm is not None:
            warm = np.asarray(warm, dtype=float)
            if warm.shape != (self.prog.num_vars(),):
                raise UserError(f"the warm start has {warm.size} values, the problem "
                                f"{self.prog.num_vars()} (same knots and degree needed)")
            self.prog.SetInitialGuess(self.prog.decision_variables(), warm)

    def _scale_collocation(self) -> None:
        """Each domain's collocation: Drake's ``DirectCollocationConstraint``s replaced by
        ``HeldFootCollocation`` (the same Hermite-Simpson defects, on the dynamics with the
        stance foot held), and the ground moment tied to the reaction that holds it
        (``GroundMomentConstraint``, every knot).

        Why (measured, docs/knee_ankle.md): with the pin a free joint driven by the
        ground-moment input and held only at the knots, Hermite-Simpson with the
        input's first-order hold asks at each midpoint for the pin's acceleration at
        the *mean* of the knots' moments to vanish: n − 2 extra conditions on the
        motion, on which SNOPT stops ("nonlinear infeasibilities minimized", INFO 13,
        defects of 10⁻³-10⁻¹ on the pin's and the ankles' rows). And its explicit form
        v̇ − M⁻¹(Bu + g − C) on a chain whose M_ii runs from 94 kg m² (pin) to 0.007
        kg m² (the swing foot) leaves the swing ankle's rows 10⁴ times more sensitive
        than the rest; the velocity rows here are times M_ii (torque units).
        The replaced constraints are kept (``unscaled_collocation``) for the report."""
        self.unscaled_collocation = []
        self.held_collocation = []
        for d in self.domains:
            for b in list(self.prog.GetAllConstraints()):
                c = b.evaluator()
                if not isinstance(c, DirectCollocationConstraint) or not self._in(d, b):
                    continue
                self.prog.RemoveConstraint(b)
                self.unscaled_collocation.append(b)
                held = HeldFootCollocation(d.model)
                self.held_collocation.append((held, b.variables()))
                self.prog.AddConstraint(held, np.zeros(held.rows), np.zeros(held.rows),
                                        b.variables(),
                                        description=f"{d.spec.name} {c.get_description()} "
                                                    "(foot held)")
            moment = GroundMomentConstraint(d.model)
            for k in range(d.n):
                self.prog.AddConstraint(moment, [0.0], [0.0],
                                        np.concatenate([d.x(k), d.u(k)]),
                                        description=f"{d.spec.name}_ground_moment_{k}")

    @staticmethod
    def _in(d: _Domain, b) -> bool:
        """Whether a collocation binding is one of domain ``d``'s (its state variables)."""
        ids = {v.get_id() for k in range(d.n) for v in d.x(k)}
        return any(v.get_id() in ids for v in b.variables())

    def defect_max(self, sol: GaitSolution) -> float:
        """The largest held-foot collocation defect, unscaled (rad/s and rad/s²)."""
        x = sol.result.GetSolution(self.prog.decision_variables())
        worst = 0.0
        for held, variables in self.held_collocation:
            z = x[self.prog.FindDecisionVariableIndices(variables)]
            worst = max(worst, float(np.abs(held(z) / held.scale).max()))
        return worst

    def _output_weights(self) -> np.ndarray:
        return np.array([self.ankle_weight if j.endswith("_ankle") else 1.0
                         for j in self.outputs])

    def _pinned_model(self, spec: DomainSpec) -> PinnedModel:
        return PinnedModel(self.params, spec.stance_sole, spec.swing_sole, self.config,
                           GROUND_MOMENT)

    def _foot(self, sole: str):
        """(heel distance behind, toe distance ahead of the sole) of the flat foot."""
        side = _side(sole)
        c = flat_foot_contact(self.full, side)
        q0 = np.zeros(self.full.nq)
        toe = self.full.point_position(q0, f"{side}_toe")[0] - self.full.point_position(
            q0, sole)[0]
        return -c.heel_dx, float(toe)

    def _centre_of_pressure(self, d: _Domain) -> tuple[float, float, int]:
        heel, toe = self._foot(d.spec.stance_sole)
        i_m = d.model.actuated.index(PIN)
        return self.cop_margin * heel, self.cop_margin * toe, i_m

    # --- the flat foot ----------------------------------------------------------
    def _add_domain_constraints(self, d: _Domain) -> None:
        super()._add_domain_constraints(d)
        m, prog = d.model, self.prog
        pin_q, pin_v = m.q_index(PIN), m.nq + m.plant.GetJointByName(PIN).velocity_start()
        swing_ankle = m.actuated.index(f"{_side(d.spec.swing_sole)}_ankle")
        for k in range(d.n):   # the stance foot flat and still
            prog.AddBoundingBoxConstraint(0.0, 0.0, d.x(k)[[pin_q, pin_v]])
            # The swing foot (about 1 kg, 0.005 kg m² about the ankle) needs a few N m:
            # the 0.8 × 400 N m box would leave its collocation badly scaled.
            prog.AddBoundingBoxConstraint(-SWING_ANKLE_TORQUE_NM, SWING_ANKLE_TORQUE_NM,
                                          d.u(k)[swing_ankle])
        # The flat-foot strike, the swing foot level at the guard, needs no row of its
        # own: the impact's position map makes the next domain's pin (held at 0) this
        # swing foot's pitch. (A row here made the linear constraints rank deficient:
        # three rows for two conditions, a zero singular value of the active Jacobian.)
        side = _side(d.spec.swing_sole)
        points = (f"{side}_heel", f"{side}_toe")
        nq = m.nq

        def lift_off(z, m=m):   # the trailing foot's heel and toe move up after the impact
            return np.array([m.point_state(z[:nq], z[nq:], p)[1][1] for p in points])

        prog.AddConstraint(lift_off, [LIFT_OFF_SPEED_MPS] * 2, [np.inf, np.inf], d.x(0),
                           description=f"{d.spec.name}_lift_off")
        for k in range(1, d.n - 1):
            prog.AddConstraint(lambda q, m=m: np.array([m.point(q, p)[1] for p in points]),
                               [0.0, 0.0], [np.inf, np.inf], d.q(k),
                               description=f"{d.spec.name}_swing_heel_toe_{k}")

    def _set_scaling(self) -> None:
        """As the base problem's, but the swing ankle's torque at the scale it has: the
        swing foot's inertia about its ankle is about 0.01 kg m², so a step of the base
        problem's 50 N m in it is an acceleration of thousands of rad/s² (SNOPT's
        swing-ankle collocation rows then dominate and it diverges)."""
        super()._set_scaling()
        if self.options.solver != "snopt":
            return
        for d in self.domains:
            swing_ankle = d.model.actuated.index(f"{_side(d.spec.swing_sole)}_ankle")
            for k in range(d.n):
                self.prog.SetVariableScaling(d.u(k)[swing_ankle], SWING_ANKLE_TORQUE_SCALE)

    def _stance_ankle_output(self, d: _Domain) -> int:
        return self.outputs.index(f"{_side(d.spec.stance_sole)}_ankle")

    def _knot_output_rows(self, d: _Domain, boundary: bool) -> list[int]:
        """All outputs at a domain's ends; between them all but the **stance ankle**.

        With the stance foot held, the phase variable θ (the socket about the stance
        sole) is a function of the stance ankle and knee alone, so holding both on
        their curves at a knot is two equations for one unknown (τ): at every interior
        knot the curves would have to satisfy θ(B_ankle(τ_k), B_knee(τ_k)) = θ(τ_k),
        and the rows' Jacobian, with the pin's bounds, is singular to 10⁻¹⁰ (measured
        at a near-feasible point: SNOPT then stops on "nonlinear infeasibilities
        minimized" at a feasible point). It is the controllers' singularity too
        (J_y B'(τ) = 0): the hardware's stance ankle is a PD, not a tracked output.
        Its curve is fitted to the orbit after the solve (``_fit_stance_ankle``)."""
        rows = list(range(len(self.outputs)))
        if not boundary:
            rows.remove(self._stance_ankle_output(d))
        return rows

    def _fit_stance_ankle(self, sol: GaitSolution) -> dict[str, float]:
        """The stance ankle's Bézier coefficients α₂ … α_{M−2} least-squares fitted to the
        orbit's stance ankle at the knots' τ (α₀, α₁, α_{M−1}, α_M stay: they are the
        ends' y = ẏ = 0, so impact invariance is untouched). Returns the fit's largest
        error (deg) per domain."""
        from drake_prosthesis.gait.bezier import bernstein_derivatives
        worst = {}
        for d, ds in zip(self.domains, sol.domains, strict=True):
            j = self._stance_ankle_output(d)
            m = ds.model
            th = np.array([stance_angle(m, q, np.zeros(m.nq))[0] for q in ds.q])
            tau = (th - ds.theta_plus) / (ds.theta_minus - ds.theta_plus)
            A = np.array([bernstein_derivatives(ds.alpha.shape[1] - 1, t)[0] for t in tau])
            y = ds.q[:, m.q_index(self.outputs[j])]
            alpha = ds.alpha[j].copy()
            free = list(range(2, alpha.size - 2))
            fixed = [i for i in range(alpha.size) if i not in free]
            alpha[free] = np.linalg.lstsq(A[:, free], y - A[:, fixed] @ alpha[fixed],
                                          rcond=None)[0]
            ds.alpha = ds.alpha.copy()
            ds.alpha[j] = alpha
            worst[ds.name] = math.degrees(float(np.abs(A @ alpha - y).max()))
        return worst

    def _lift_off_bounds(self) -> tuple[list[float], list[float]]:
        """None on the sole: the trailing foot's heel and toe rows (``lift_off``) imply
        it (the sole lies between them), and with all three at zero the active rows are
        linearly dependent (a zero singular value; SNOPT stops on it)."""
        return [-np.inf], [np.inf]

    def _impact_jacobian(self, plant, ctx, sole) -> np.ndarray:
        """The new flat stance foot's (x, z, pitch) rows: the impulse Λ and its moment."""
        return plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, sole, np.zeros(3), plant.world_frame(),
            plant.world_frame())[[3, 5, PITCH]]

    def _add_impact(self, a: _Domain, b: _Domain) -> None:
        super()._add_impact(a, b)
        heel, toe = self._foot(b.spec.stance_sole)
        lam = b.impulse   # (Λ_x, Λ_z, Λ_M): the impulse's centre of pressure on the foot
        self.prog.AddLinearConstraint(self.cop_margin * heel * lam[1] - lam[2] >= 0.0)
        self.prog.AddLinearConstraint(self.cop_margin * toe * lam[1] + lam[2] >= 0.0)

    def _posed_pinned(self, d: _Domain, percent: np.ndarray) -> np.ndarray:
        """The data posed on the pinned model with the stance foot made flat (its ankle
        takes the foot's pitch, the rest of the chain keeps its orientation)."""
        m = d.model
        lean = self.targets.trunk_lean
        pin, ankle = m.q_index(PIN), m.q_index(f"{_side(d.spec.stance_sole)}_ankle")
        row = m.torso_pitch_row
        out = []
        for p in percent:
            q = m.from_full(self.full, _posed_full_q(self.full, self.human, p, lean,
                                                     self.outputs))
            q[ankle] += q[pin] * row[pin] / row[ankle]
            q[pin] = 0.0
            out.append(q)
        return np.array(out)

    def _set_initial_guess(self) -> None:
        super()._set_initial_guess()
        if isinstance(self.seed, GaitSolution):
            for d, ds in zip(self.domains, self.seed.domains, strict=True):
                self._seed_from_solution(d, ds)
        elif self.seed is not None:
            for d in self.domains:
                self._seed_domain(d, self.seed.domain(d.spec.name))

    def _swing_ankle_blend(self, s: np.ndarray) -> np.ndarray:
        """How much of the way from the data's swing ankle to the one that levels the
        swing foot the seed goes: 1 at lift-off and at the strike (the foot is flat on
        the ground there), 0 in mid-swing (smoothsteps over the first and last 30 %)."""
        def smooth(x):
            x = np.clip(x, 0.0, 1.0)
            return x * x * (3 - 2 * x)
        return np.maximum(smooth((0.3 - s) / 0.3), smooth((s - 0.7) / 0.3))

    def _seed_from_solution(self, d: _Domain, ds) -> None:
        """The initial guess of one domain from a converged point-foot domain ``ds``
        (``GaitProblem``'s ``DomainSolution``): its state trajectory (collocation
        cubic) sampled densely in time — the point-foot gait's own time law, so the
        accelerations are its dynamics' — with the stance ankle turned to keep the
        stance foot flat (the shank keeps its orientation) and the swing ankle going
        from level at lift-off to the data's ankle in mid-swing to level at the strike.
        Velocities and accelerations by differences of the dense samples; torques (the
        ground moment among them) by inverse dynamics with gravity; the impulse is the
        point foot's with no moment."""
        m, n, T = d.model, d.n, ds.duration
        point, traj = ds.model, ds.state_trajectory
        sim_names = [nm for nm in self.full_names if not nm.endswith("_ankle")]
        swing = _side(d.spec.swing_sole)
        i_sw = self.full.q_index(f"{swing}_ankle")

        def flat(qp: np.ndarray, t: float) -> np.ndarray:
            qsim = point.to_full(sim_names, qp)
            qf = np.zeros(self.full.nq)
            for name, value in zip(sim_names, qsim, strict=True):
                qf[self.full.q_index(name)] = value
            level = self._flat_feet(qf)
            s = np.clip(t / T, 0.0, 1.0)
            y = human_targets(self.human, d.spec, np.array([s]), (f"{swing}_ankle",))[0, 0]
            b = self._swing_ankle_blend(np.array([s]))[0]
            level[i_sw] = y + b * (level[i_sw] - y)
            return m.from_full(self.full, level)

        def state(t: float) -> tuple[np.ndarray, np.ndarray]:
            x = traj.value(float(np.clip(t, 0.0, T))).ravel()
            return x[:point.nq], x[point.nq:]

        def velocity(t: float, eps: float = 1e-6) -> np.ndarray:
            # d/dt flat(q_p(t), t): a directional difference along (q̇_p, 1), exact in
            # the point gait's velocity (the spline's v, not differences of its q).
            qp, vp = state(t)
            return (flat(qp + eps * vp, t + eps) - flat(qp - eps * vp, t - eps)) / (2 * eps)

        times = np.linspace(0.0, T, n)
        dt = 1e-4
        q = np.array([flat(state(t)[0], t) for t in times])
        v = np.array([velocity(t) for t in times])
        a = []
        for t in times:   # the point gait's v is C¹ in t (Hermite): differences are fine
            if t - dt < 0.0:
                a.append((-3 * velocity(t) + 4 * velocity(t + dt) - velocity(t + 2 * dt))
                         / (2 * dt))
            elif t + dt > T:
                a.append((3 * velocity(t) - 4 * velocity(t - dt) + velocity(t - 2 * dt))
                         / (2 * dt))
            else:
                a.append((velocity(t + dt) - velocity(t - dt)) / (2 * dt))
        a = np.array(a)
        qf = np.array([flat(state(t)[0], t) for t in np.linspace(0.0, T, 12 * (n - 1) + 1)])
        self._guess_knots(d, q, v, a, T)
        th = np.array([stance_angle(m, qi, np.zeros(m.nq))[0] for qi in qf])
        tau = (th - th[0]) / (th[-1] - th[0])
        self.prog.SetInitialGuess(d.alpha, fit_bezier(tau, qf[:, d.out_q],
                                                      self.options.bezier_degree))
        self.prog.SetInitialGuess(d.theta, [th[0], th[-1]])
        self.prog.SetInitialGuess(d.impulse, list(ds.impulse) + [0.0])

    def _guess_knots(self, d: _Domain, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                     T: float) -> None:
        """The knots' states (q, v), their torques by inverse dynamics along (q, v, a),
        gravity included (least squares through B, clipped to the limits), and equal
        time steps over the duration T."""
        m = d.model
        forces = MultibodyForces(m.plant)
        for k in range(d.n):
            m.plant.SetPositions(m.context, q[k])
            m.plant.SetVelocities(m.context, v[k])
            m.plant.CalcForceElementsContribution(m.context, forces)   # gravity
            tau_id = m.plant.CalcInverseDynamics(m.context, a[k], forces)
            u = np.linalg.lstsq(m.B, tau_id, rcond=None)[0]
            self.prog.SetInitialGuess(d.x(k), np.concatenate([q[k], v[k]]))
            self.prog.SetInitialGuess(d.u(k), np.clip(u, -m.effort_limits, m.effort_limits))
        for k in range(d.n - 1):
            self.prog.SetInitialGuess(d.dircol.time_step(k)[0], T / (d.n - 1))

    def _flat_feet(self, q_full: np.ndarray) -> np.ndarray:
        """q_full with both ankles turned so that both feet are level."""
        q = q_full.copy()
        for side in ("left", "prosthesis"):
            i = self.full.q_index(f"{side}_ankle")
            p0 = self.full.frame_pitch(q, f"{side}_foot")
            q[i] += 1e-3
            slope = (self.full.frame_pitch(q, f"{side}_foot") - p0) / 1e-3
            q[i] -= 1e-3 + p0 / slope
        return q

    def _seed_domain(self, d: _Domain, dg) -> None:
        """The initial guess of one domain from the point-foot gait ``dg``."""
        point = PinnedModel(self.params, d.spec.stance_sole, d.spec.swing_sole)
        sim_names = [n for n in self.full_names if not n.endswith("_ankle")]
        m, n, T = d.model, d.n, dg.duration_s

        def pinned_q(tau: float) -> np.ndarray:
            q = np.zeros(point.nq)
            y = dg.curves.evaluate(float(np.clip(tau, 0.0, 1.0)))[0]
            for j, name in enumerate(dg.outputs):
                q[point.q_index(name)] = y[j]
            target = dg.theta_plus + tau * (dg.theta_minus - dg.theta_plus)
            ip = point.q_index(PIN)
            for _ in range(20):   # the pin (stance foot pitch) that puts θ at τ
                th = stance_angle(point, q, np.zeros(point.nq))[0]
                q[ip] += 1e-6
                dth = (stance_angle(point, q, np.zeros(point.nq))[0] - th) / 1e-6
                q[ip] -= 1e-6 + (th - target) / dth
            qs = point.to_full(sim_names, q)
            qf = np.zeros(self.full.nq)
            for name, value in zip(sim_names, qs, strict=True):
                qf[self.full.q_index(name)] = value
            return m.from_full(self.full, self._flat_feet(qf))

        s = np.linspace(0.0, 1.0, n)
        fine = np.linspace(0.0, 1.0, 12 * (n - 1) + 1)   # the knots among them
        qf = np.array([pinned_q(t) for t in fine])
        vf = np.gradient(qf, fine * T, axis=0, edge_order=2)
        af = np.gradient(vf, fine * T, axis=0, edge_order=2)
        q, v, a = qf[::12], vf[::12], af[::12]
        self._guess_knots(d, q, v, a, T)
        self.prog.SetInitialGuess(d.alpha, fit_bezier(s, q[:, d.out_q],
                                                      self.options.bezier_degree))
        self.prog.SetInitialGuess(d.theta, [stance_angle(m, q[0], v[0])[0],
                                            stance_angle(m, q[-1], v[-1])[0]])

    def make_gait(self, sol: GaitSolution) -> Gait:
        self.stance_ankle_fit_deg = self._fit_stance_ankle(sol)
        gait = super().make_gait(sol)
        gait.description = (
            "Two-domain HZD gait (ps, pns) of the knee-ankle model (ankles actuated, stance "
            "foot flat: heel and toe held; flat-foot strikes), optimized with "
            f"DirectCollocation ({self.options.knots} knots per domain, Bezier degree "
            f"{self.options.bezier_degree}) to match the human data, ankles included.")
        return gait


def ankle_rms_deg(sol: GaitSolution) -> dict[str, float]:
    """RMS (deg) of each output against the data over both domains' knots."""
    sq: dict[str, list[float]] = {j: [] for j in ANKLE_OUTPUTS}
    for ds, spec in zip(sol.domains, DOMAINS, strict=True):
        s = ds.times / ds.times[-1]
        data = human_targets(sol.human, spec, s, ANKLE_OUTPUTS)
        for i, j in enumerate(ANKLE_OUTPUTS):
            sq[j].extend((ds.q[:, ds.model.q_index(j)] - data[:, i]) ** 2)
    return {j: math.degrees(float(np.sqrt(np.mean(v)))) for j, v in sq.items()}


def ankle_pd_from_solution(sol: GaitSolution, kp: float, kd: float,
                           joint: str = "prosthesis_ankle") -> AnklePDConfig:
    """The ankle PD whose set points reproduce the optimized ankle torque on the orbit:
    at each knot, θ_sp = θ + (u + K_d θ̇) / K_p, so that −K_p (θ − θ_sp) − K_d θ̇ = u
    there (the set points over the knots' phase τ; a varying set point, not a
    trajectory: off the orbit the PD is a spring about them)."""
    schedules = []
    for ds in sol.domains:
        m = ds.model
        iq, iv = m.q_index(joint), m.plant.GetJointByName(joint).velocity_start()
        iu = m.actuated.index(joint)
        theta = np.array([stance_angle(m, q, v)[0] for q, v in zip(ds.q, ds.v, strict=True)])
        tau = np.clip((theta - ds.theta_plus) / (ds.theta_minus - ds.theta_plus), 0.0, 1.0)
        sp = ds.q[:, iq] + (ds.u[:, iu] + kd * ds.v[:, iv]) / kp
        keep = np.concatenate([[True], np.diff(tau) > 1e-9])   # strictly increasing τ
        schedules.append(AnkleSetPoints([float(f"{t:.9g}") for t in tau[keep]],
                                        [float(f"{math.degrees(x):.9g}") for x in sp[keep]]))
    return AnklePDConfig(kp_nm_per_rad=kp, kd_nm_s_per_rad=kd, ps=schedules[0],
                         pns=schedules[1])


def most_violated(sol: GaitSolution) -> list[tuple[float, str]]:
    """The constraints violated at the solver's point, largest first (a diagnosis)."""
    prog, x = sol.prog, sol.result.GetSolution(sol.prog.decision_variables())
    out = []
    for b in prog.GetAllConstraints():
        value = np.atleast_1d(prog.EvalBinding(b, x))
        c = b.evaluator()
        viol = np.maximum(c.lower_bound() - value, 0) + np.maximum(value - c.upper_bound(), 0)
        if viol.size and viol.max() > 1e-6:
            name = c.get_description() or type(c).__name__
            out.append((float(viol.max()), f"{name} (row {int(np.argmax(viol))})"))
    return sorted(out, reverse=True)


#: The homotopy (docs/knee_ankle.md): (centre-of-pressure margin, torque-limit fraction,
#: ankle weight) per stage, each warm-started from the last; the first from the
#: converged point-foot gait (``GaitProblem``'s default program, solved first).
STAGES = ((5.0, 1.0, 1.0), (2.0, 0.8, 1.0), (1.2, 0.8, 1.0), (COP_MARGIN, 0.8, 1.0))


def parse_stages(text: str) -> tuple[tuple[float, float, float], ...]:
    """"cop:fraction:ankle_weight,..." (e.g. "5:1:1,0.8:0.8:1") → stages."""
    try:
        stages = tuple(tuple(float(v) for v in part.split(":")) for part in text.split(","))
    except ValueError:
        stages = ()
    if not stages or any(len(st) != 3 for st in stages):
        raise UserError(f"--stages wants cop:torque_fraction:ankle_weight,..., got '{text}'")
    return stages


def solve_staged(human, options: GaitOptions, stages, seed=None, log=print
                 ) -> tuple[AnkleGaitProblem, GaitSolution]:
    """Solves the stages in turn (``STAGES``); stops at the first that does not converge.
    ``seed`` None: the default point-foot problem is solved first (its solution seeds
    the first stage). Logs each stage's status and CPU time."""
    import dataclasses as dc
    import time
    if seed is None:
        t0 = time.process_time()
        seed = GaitProblem(human, dc.replace(options, torque_limit_fraction=0.8)).solve()
        log(f"point-foot seed: {seed.status}, {time.process_time() - t0:.1f} s CPU")
    warm = None
    for i, (cop, fraction, weight) in enumerate(stages):
        t0 = time.process_time()
        problem = AnkleGaitProblem(human, dc.replace(options, torque_limit_fraction=fraction),
                                   seed=seed if warm is None else None, cop_margin=cop,
                                   ankle_weight=weight, warm=warm)
        sol = problem.solve()
        rms = ankle_rms_deg(sol)
        log(f"stage {i + 1} (CoP margin {cop:g}, torque fraction {fraction:g}, ankle weight "
            f"{weight:g}): {sol.status}, {sol.evaluations} evaluations, "
            f"{time.process_time() - t0:.1f} s CPU, cost {sol.cost:.4g}, ankle RMS "
            f"{rms['prosthesis_ankle']:.2f} / {rms['left_ankle']:.2f} deg, defects "
            f"{problem.defect_max(sol):.1e}")
        if not sol.success:
            break
        warm = sol.result.GetSolution(problem.prog.decision_variables())
    return problem, sol


def gait_numbers(problem: AnkleGaitProblem, sol: GaitSolution) -> dict:
    """Steps, durations, speed, the centre of pressure's range (m from the sole; the
    allowed range), largest torques, the held-foot defects and the stance ankle
    curve's fit, rounded for the log and the doc."""
    out = {}
    steps = [ds.step_length for ds in sol.domains]
    period = sum(ds.duration for ds in sol.domains)
    out["step_length_m"] = [round(x, 4) for x in steps]
    out["duration_s"] = [round(ds.duration, 4) for ds in sol.domains]
    out["speed_mps"] = round(sum(steps) / period, 4)
    for d, ds in zip(problem.domains, sol.domains, strict=True):
        heel, toe, i_m = problem._centre_of_pressure(d)
        cop = [-u[i_m] / d.model.ground_force(q, v, u)[1]
               for q, v, u in zip(ds.q, ds.v, ds.u, strict=True)]
        out[f"{ds.name}_cop_m"] = (f"[{min(cop):.4f}, {max(cop):.4f}] of "
                                   f"[{-heel:.4f}, {toe:.4f}]")
        torques = np.abs(ds.u).max(axis=0)
        out[f"{ds.name}_torque_max_nm"] = {j: round(float(t), 1)
                                           for j, t in zip(d.model.actuated, torques,
                                                           strict=True)}
    out["held_foot_defect_max"] = f"{problem.defect_max(sol):.2e}"
    out["stance_ankle_curve_fit_max_deg"] = {
        k: round(v, 3) for k, v in getattr(problem, "stance_ankle_fit_deg", {}).items()}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m drake_prosthesis.gait_design.ankle_gait",
                                description="the knee-ankle flat-foot gait")
    p.add_argument("--out", type=Path, default=KNEE_ANKLE_GAIT_FILE)
    p.add_argument("--data", type=Path, default=None)
    p.add_argument("--solver", choices=("snopt", "ipopt"), default="snopt")
    p.add_argument("--knots", type=int, default=GaitOptions.knots)
    p.add_argument("--max-iterations", type=int, default=GaitOptions.max_iterations)
    p.add_argument("--stages", default=None,
                   help="the homotopy, cop:torque_fraction:ankle_weight,... (default: "
                        + ",".join(":".join(f"{v:g}" for v in st) for st in STAGES) + ")")
    args = p.parse_args(argv)
    try:
        options = GaitOptions(solver=args.solver, knots=args.knots,
                              max_iterations=args.max_iterations)
        stages = parse_stages(args.stages) if args.stages else STAGES
        problem, sol = solve_staged(load_human_gait(args.data), options, stages)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rms = ankle_rms_deg(sol)
    print(f"{sol.solver}: {sol.status} (success {sol.success}) in {sol.solve_time_s:.1f} s, "
          f"{sol.evaluations} evaluations, cost {sol.cost:.6g}")
    for j, r in rms.items():
        print(f"  rms {j:18s} {r:6.2f} deg")
    for key, value in gait_numbers(problem, sol).items():
        print(f"  {key}: {value}")
    if not sol.success:
        for viol, name in most_violated(sol)[:12]:
            print(f"  violated {viol:10.3g}  {name}")
        print("not converged: no gait file written", file=sys.stderr)
        return 1
    print(f"wrote {save_gait(sol.gait, args.out)}")
    pd = ankle_pd_from_solution(sol, *ANKLE_PD_GAINS)
    pd_file = args.out.with_name(f"{args.out.stem}_ankle_pd.yaml")
    header = ("# The prosthesis ankle's varying-set-point PD for the gait beside it: set points "
              "that reproduce its ankle torque on the orbit (ankle_gait.ankle_pd_from_solution)."
              " Gains: estimates.\n")
    print(f"wrote {write_text(pd_file, header + dump_typed(pd))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
