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
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces

from drake_prosthesis.common.config_io import dump_typed
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_text
from drake_prosthesis.control.ankle_pd import AnklePDConfig, AnkleSetPoints
from drake_prosthesis.gait.bezier import fit_bezier
from drake_prosthesis.gait.gait_file import (
    DEFAULT_GAIT_FILE,
    REPO_GAIT_DIR,
    Gait,
    load_gait,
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
#: The centre of pressure stays this fraction of the way from the sole to heel / toe.
COP_MARGIN = 0.8


def _side(sole: str) -> str:
    return sole.removesuffix("_sole")


class AnkleGaitProblem(GaitProblem):
    """The two-domain program of ``GaitProblem`` on the knee-ankle model, flat feet."""

    config = "full"
    outputs = ANKLE_OUTPUTS
    impulse_size = 3

    def __init__(self, human, options: GaitOptions | None = None, params=None,
                 seed: Gait | None = None):
        """``seed``: a point-foot gait (the default one) to start from, its feet made flat
        (hips and knees from its Bézier outputs, both ankles keeping their feet level;
        velocities by differences, torques by inverse dynamics); None: the data posed."""
        self.seed = seed
        super().__init__(human, options, params)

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
        return COP_MARGIN * heel, COP_MARGIN * toe, i_m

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
        # The flat-foot strike: the swing foot level at the guard.
        prog.AddLinearEqualityConstraint(m.swing_pitch_row.reshape(1, -1), [0.0],
                                         d.q(d.n - 1))
        side = _side(d.spec.swing_sole)
        points = (f"{side}_heel", f"{side}_toe")
        nq = m.nq

        def lift_off(z, m=m):   # the trailing foot's heel and toe move up after the impact
            return np.array([m.point_state(z[:nq], z[nq:], p)[1][1] for p in points])

        prog.AddConstraint(lift_off, [0.0, 0.0], [np.inf, np.inf], d.x(0),
                           description=f"{d.spec.name}_lift_off")
        for k in range(1, d.n - 1):
            prog.AddConstraint(lambda q, m=m: np.array([m.point(q, p)[1] for p in points]),
                               [0.0, 0.0], [np.inf, np.inf], d.q(k),
                               description=f"{d.spec.name}_swing_heel_toe_{k}")

    def _impact_jacobian(self, plant, ctx, sole) -> np.ndarray:
        """The new flat stance foot's (x, z, pitch) rows: the impulse Λ and its moment."""
        return plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, sole, np.zeros(3), plant.world_frame(),
            plant.world_frame())[[3, 5, PITCH]]

    def _add_impact(self, a: _Domain, b: _Domain) -> None:
        super()._add_impact(a, b)
        heel, toe = self._foot(b.spec.stance_sole)
        lam = b.impulse   # (Λ_x, Λ_z, Λ_M): the impulse's centre of pressure on the foot
        self.prog.AddLinearConstraint(COP_MARGIN * heel * lam[1] - lam[2] >= 0.0)
        self.prog.AddLinearConstraint(COP_MARGIN * toe * lam[1] + lam[2] >= 0.0)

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
        if self.seed is not None:
            for d in self.domains:
                self._seed_domain(d, self.seed.domain(d.spec.name))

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
        forces = MultibodyForces(m.plant)
        for k in range(n):
            m.plant.SetPositions(m.context, q[k])
            m.plant.SetVelocities(m.context, v[k])
            m.plant.CalcForceElementsContribution(m.context, forces)   # gravity
            tau_id = m.plant.CalcInverseDynamics(m.context, a[k], forces)
            u = np.linalg.lstsq(m.B, tau_id, rcond=None)[0]
            self.prog.SetInitialGuess(d.x(k), np.concatenate([q[k], v[k]]))
            self.prog.SetInitialGuess(d.u(k), np.clip(u, -m.effort_limits, m.effort_limits))
        for k in range(n - 1):
            self.prog.SetInitialGuess(d.dircol.time_step(k)[0], T / (n - 1))
        self.prog.SetInitialGuess(d.alpha, fit_bezier(s, q[:, d.out_q],
                                                      self.options.bezier_degree))
        self.prog.SetInitialGuess(d.theta, [stance_angle(m, q[0], v[0])[0],
                                            stance_angle(m, q[-1], v[-1])[0]])

    def make_gait(self, sol: GaitSolution) -> Gait:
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m drake_prosthesis.gait_design.ankle_gait",
                                description="the knee-ankle flat-foot gait")
    p.add_argument("--out", type=Path, default=KNEE_ANKLE_GAIT_FILE)
    p.add_argument("--data", type=Path, default=None)
    p.add_argument("--solver", choices=("snopt", "ipopt"), default="snopt")
    p.add_argument("--knots", type=int, default=GaitOptions.knots)
    p.add_argument("--max-iterations", type=int, default=GaitOptions.max_iterations)
    p.add_argument("--seed", choices=("data", "point-foot"), default="point-foot",
                   help="initial guess: the data posed, or the default point-foot gait "
                        "with its feet made flat")
    args = p.parse_args(argv)
    try:
        options = GaitOptions(solver=args.solver, knots=args.knots,
                              max_iterations=args.max_iterations)
        seed = load_gait(DEFAULT_GAIT_FILE) if args.seed == "point-foot" else None
        problem = AnkleGaitProblem(load_human_gait(args.data), options, seed=seed)
        sol = problem.solve()
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rms = ankle_rms_deg(sol)
    print(f"{sol.solver}: {sol.status} (success {sol.success}) in {sol.solve_time_s:.1f} s, "
          f"{sol.evaluations} evaluations, cost {sol.cost:.6g}")
    for j, r in rms.items():
        print(f"  rms {j:18s} {r:6.2f} deg")
    for ds in sol.domains:
        print(f"  {ds.name}: duration {ds.duration:.3f} s, step {ds.step_length:.3f} m")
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
