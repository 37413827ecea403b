"""The two-domain hybrid-zero-dynamics gait optimization (paper §IV).

One ``MathematicalProgram`` holds a Drake ``DirectCollocation`` per domain —
ps (prosthesis stance) then pns (prosthesis non-stance), each on its
``PinnedModel`` (stance sole pinned at the world; 5 DOF, 4 actuators; the
paper's simulation configuration: ankles locked, point feet) — joined by the
impact maps ps → pns and pns → ps (the second closes the periodic orbit):

* **dynamics**: Hermite-Simpson collocation of each pinned plant (Drake);
* **outputs** y = q_a − B(τ(q), α) on the Bézier curves (degree M ≥ 5) at
  every knot, with τ = (θ(q) − θ⁺)/(θ⁻ − θ⁺) the gait file's phase variable
  (``phase_variable``); at the first and last knot of a domain also ẏ = 0,
  which makes the coefficients impact invariant: α₀ = y_a(q⁺),
  α₁ = α₀ + ẏ_a(q⁺, q̇⁺)/(M τ̇⁺) follow from the post-impact state;
* **impact** a → b: positions continue (q_b = P q_a, a linear map of the
  angles) and D(q)(T_b q̇_b⁺ − T_a q̇_a⁻) = J_bᵀ Λ on the full model with the
  interface rigid (D the mass matrix, T the pinned → full velocity maps,
  J_b the new stance sole's Jacobian, Λ the impulse, itself in the friction
  cone); the trailing foot must leave the ground (ż ≥ 0 after the impact);
* **contact**: the stance foot's ground force (Newton-Euler on the pinned
  plant) has F_z ≥ a fraction of body weight and |F_x| ≤ μ F_z (μ = 0.6) at
  every knot;
* **feasibility**: torque limits (prosthesis knee 120 Nm), swing-foot
  clearance, the swing foot on the ground and moving down at the guard, the
  phase variable increasing, the torso pitch in a band around the data's
  trunk lean, step length and speed near the data's;
* **human-likeness**: joint speeds at most 1.25× the data's fastest joint,
  knees hyperextended by at most 2°, normal force at most twice body weight,
  and 20 % of every torque limit left to the controllers' feedback. Without
  them the optimum "snaps" the stance knee at up to 18 rad/s just before each
  impact to buy data tracking after it (the point-foot model has no double
  support to do that work);
* **cost**: squared distance of the four joint outputs from the human data at
  the knots (time normalised per domain, the left leg half a cycle later),
  plus a small effort term and a small curvature term ∫ B''(τ)² dτ that keeps
  the Bézier outputs free of sharp bumps at the impacts.

SNOPT (or IPOPT) from the drake wheel solves it from a data-based initial
guess (the data's angles posed on the pinned models, velocities and torques
by differentiation and inverse dynamics).
"""

import dataclasses as dc
import math
import time
from collections.abc import Callable

import numpy as np
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.planning import DirectCollocation
from pydrake.solvers import IpoptSolver, MathematicalProgram, SnoptSolver

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.gait.bezier import bernstein_derivatives, fit_bezier
from drake_prosthesis.gait.gait_file import PHASE_DEFINITION, DomainGait, Gait
from drake_prosthesis.gait_design.mocap import HumanGait
from drake_prosthesis.gait_design.pinned_model import PIN, PinnedModel
from drake_prosthesis.models.generation import model_filename, model_path
from drake_prosthesis.models.names import INTERFACE_JOINTS, SOCKET_FRAME
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.planar_model import PlanarModel

#: The outputs: the four actuated joints of the full sim model, both domains.
OUTPUTS = ("left_hip", "left_knee", "right_hip", "prosthesis_knee")
#: Which data joint each output follows and how far (percent) behind the right leg.
DATA_OF_OUTPUT = {"left_hip": ("hip", 50.0), "left_knee": ("knee", 50.0),
                  "right_hip": ("hip", 0.0), "prosthesis_knee": ("knee", 0.0),
                  # the knee-ankle gait's (``ankle_gait``)
                  "left_ankle": ("ankle", 50.0), "prosthesis_ankle": ("ankle", 0.0)}
_DATA_ROW = {"hip": 0, "knee": 1, "ankle": 2}


@dc.dataclass(frozen=True)
class DomainSpec:
    name: str
    stance_sole: str
    swing_sole: str
    #: Where the domain starts in the gait cycle (percent; 0 = prosthesis heel strike).
    start_percent: float


DOMAINS = (DomainSpec("ps", "prosthesis_sole", "left_sole", 0.0),
           DomainSpec("pns", "left_sole", "prosthesis_sole", 50.0))


@dc.dataclass
class GaitOptions:
    """Settings of the gait optimization; the defaults make ``models/gait/default.yaml``."""

    knots: int = 13
    #: The gait may use this fraction of each actuator's torque limit (the rest
    #: is the controllers' headroom for feedback).
    torque_limit_fraction: float = 0.8
    bezier_degree: int = 8
    friction_coefficient: float = 0.6
    #: Smallest normal force at a knot, as a fraction of body weight.
    min_normal_force_fraction: float = 0.05
    #: Largest normal force at a knot, as a fraction of body weight.
    max_normal_force_fraction: float = 2.0
    #: Swing-foot height at mid-swing (m); a parabola in knot index from 0 at the ends.
    swing_clearance_m: float = 0.02
    #: Swing foot's downward speed at the guard (m/s).
    strike_speed_mps: float = 0.02
    step_length_tolerance: float = 0.1
    speed_tolerance: float = 0.1
    step_time_tolerance: float = 0.25
    #: Torso pitch band around the data's mean trunk lean (deg).
    torso_pitch_band_deg: float = 12.0
    #: Largest joint speed at a knot, as a multiple of the data's fastest hip or
    #: knee (Winter: the knee, 6.5 rad/s): keeps the outputs from snapping at impacts.
    max_joint_speed_factor: float = 1.25
    #: Knee hyperextension limit (deg; flexion positive), both knees.
    min_knee_deg: float = -2.0
    #: Smallest θ̇ of the phase variable at a knot (rad/s).
    min_phase_rate: float = 0.1
    effort_weight: float = 3e-7
    #: Weight of ∫ B''(τ)² dτ of each output's Bézier curve (smooth outputs).
    bezier_smoothness_weight: float = 1e-5
    #: Stride time when the data has none (a joint-angle CSV without metadata).
    default_stride_time_s: float = 1.0
    solver: str = "snopt"
    max_iterations: int = 3000
    feasibility_tolerance: float = 1e-9
    optimality_tolerance: float = 1e-5

    def validate(self, path: str = "") -> None:
        if self.knots < 5:
            raise UserError(f"{path}knots must be at least 5, got {self.knots}")
        if self.bezier_degree < 5:
            raise UserError(f"{path}bezier_degree must be at least 5, got {self.bezier_degree}")
        if self.solver not in ("snopt", "ipopt"):
            raise UserError(f"{path}solver must be 'snopt' or 'ipopt', got '{self.solver}'")
        if not 0 < self.friction_coefficient:
            raise UserError(f"{path}friction_coefficient must be positive")


@dc.dataclass
class Targets:
    """What the optimization stays near, from the human data (see ``data_targets``)."""

    step_time_s: float
    step_length_m: float
    speed_mps: float
    trunk_lean: float
    #: The data's fastest hip or knee (rad/s).
    max_joint_speed_radps: float
    #: Data step length measured on the subject (heel to heel), when known.
    measured_step_length_m: float | None = None


@dc.dataclass
class DomainSolution:
    """One domain of the optimized gait, on its pinned model."""

    name: str
    spec: DomainSpec
    model: PinnedModel
    times: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    alpha: np.ndarray
    theta_plus: float
    theta_minus: float
    impulse: np.ndarray
    state_trajectory: object
    input_trajectory: object

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @property
    def step_length(self) -> float:
        return float(self.model.point(self.q[-1], self.spec.swing_sole)[0])


@dc.dataclass
class GaitSolution:
    gait: Gait | None
    success: bool
    status: str
    solver: str
    solve_time_s: float
    evaluations: int
    cost: float
    domains: list[DomainSolution]
    targets: Targets
    human: HumanGait
    full: PlanarModel
    prog: MathematicalProgram
    result: object


# --- helpers --------------------------------------------------------------------
def stance_angle(model: PinnedModel, q, v):
    """θ and θ̇ of the phase variable on a pinned model (the sole is at the origin)."""
    (x, z), (xd, zd) = model.point_state(q, v, SOCKET_FRAME)
    sx, sz = model.point(q, model.stance_sole)
    x, z = x - sx, z - sz
    return np.arctan2(x, z), (z * xd - x * zd) / (x * x + z * z)


def human_targets(human: HumanGait, spec: DomainSpec, s: np.ndarray,
                  outputs: tuple[str, ...] = OUTPUTS) -> np.ndarray:
    """Data values (rad) of the outputs at normalized domain times ``s``,
    (len(s), len(outputs))."""
    percent = spec.start_percent + 50.0 * np.asarray(s)
    out = []
    for name in outputs:
        joint, shift = DATA_OF_OUTPUT[name]
        out.append(human.angles(percent - shift)[_DATA_ROW[joint]])
    return np.array(out).T


def _posed_full_q(full: PlanarModel, human: HumanGait, percent: float, lean: float,
                  outputs: tuple[str, ...] = OUTPUTS) -> np.ndarray:
    q = np.zeros(full.nq)
    q[full.q_index("base_pitch")] = lean
    for name in outputs:
        joint, shift = DATA_OF_OUTPUT[name]
        q[full.q_index(name)] = human.angles(percent - shift)[_DATA_ROW[joint], 0]
    return q


def data_targets(human: HumanGait, full: PlanarModel, options: GaitOptions) -> Targets:
    """Step time, step length and speed the optimization stays near.

    The step length is the model's own at the data's heel-strike poses (the
    soles' distance with the data's angles at 0 % and 50 %): with point feet
    and locked ankles the human's foot roll-over cannot add to it. The speed
    is the data's when its stride length is known, else step / step time.
    """
    stride_time = human.stride_time_s or options.default_stride_time_s
    lean = human.trunk_lean_mean()
    steps = []
    for percent, lead, trail in ((0.0, "prosthesis_sole", "left_sole"),
                                 (50.0, "left_sole", "prosthesis_sole")):
        q = _posed_full_q(full, human, percent, lean)
        steps.append(full.point_position(q, lead)[0] - full.point_position(q, trail)[0])
    step = float(np.mean(steps))
    if step <= 0.05:
        raise UserError(f"{human.source}: the data's heel-strike pose has no forward step "
                        f"({step:.3f} m): are the hip angles flexion-positive?")
    measured = human.stride_length_m / 2 if human.stride_length_m else None
    speed = (human.stride_length_m / stride_time if human.stride_length_m
             else 2 * step / stride_time)
    rates = [np.gradient(y, human.percent) * 100.0 / stride_time for y in (human.hip, human.knee)]
    fastest = float(max(np.abs(r).max() for r in rates))
    return Targets(stride_time / 2, step, speed, lean, fastest, measured)


# --- the problem ------------------------------------------------------------------
class _Domain:
    """A domain's DirectCollocation and the gait variables attached to it."""

    def __init__(self, prog: MathematicalProgram, spec: DomainSpec, model: PinnedModel,
                 options: GaitOptions, targets: Targets, outputs: tuple[str, ...] = OUTPUTS,
                 impulse_size: int = 2):
        self.spec, self.model, self.options = spec, model, options
        self.outputs = outputs
        n = options.knots
        h_nom = targets.step_time_s / (n - 1)
        self.dircol = DirectCollocation(
            model.plant, model.context, n, 0.3 * h_nom, 3.0 * h_nom,
            model.plant.get_actuation_input_port().get_index(), prog=prog)
        self.dircol.AddEqualTimeIntervalsConstraints()
        tol = options.step_time_tolerance
        self.dircol.AddDurationBounds(targets.step_time_s * (1 - tol),
                                      targets.step_time_s * (1 + tol))
        m = options.bezier_degree
        self.alpha = prog.NewContinuousVariables(len(outputs), m + 1, f"alpha_{spec.name}")
        self.theta = prog.NewContinuousVariables(2, f"theta_{spec.name}")  # θ⁺, θ⁻
        self.impulse = prog.NewContinuousVariables(impulse_size, f"impulse_into_{spec.name}")
        self.out_q = [model.q_index(j) for j in outputs]
        self.n = n

    def x(self, k: int):
        return self.dircol.state(k)

    def q(self, k: int):
        return self.dircol.state(k)[: self.model.nq]

    def v(self, k: int):
        return self.dircol.state(k)[self.model.nq:]

    def u(self, k: int):
        return self.dircol.input(k)

    def h(self):
        return np.array([self.dircol.time_step(k)[0] for k in range(self.n - 1)])


class KnotConstraint:
    """Everything asked of one knot, as one function of (x, u, α, θ⁺, θ⁻).

    Rows: ground force [F_z, μF_z − F_x, μF_z + F_x] / weight; outputs y (and
    ẏ at a domain's ends); θ̇; swing-foot height (and its rate at the ends).
    Values and the Jacobian are computed in float from one AutoDiffXd pass of
    the pinned plant (``PinnedModel.knot_terms``), so a call is cheap.
    """

    def __init__(self, d: _Domain, mu: float, weight: float, boundary: bool, with_zd: bool,
                 cop: tuple[float, float, int] | None = None,
                 output_rows: list[int] | None = None):
        """``cop`` (heel distance, toe distance, index of the ground-moment input): two
        more rows after the ground force's for a flat foot's centre of pressure.
        ``output_rows``: which outputs get y (and ẏ) rows here (None: all)."""
        self.d, self.mu, self.weight = d, mu, weight
        self.cop = cop
        self.output_rows = (list(range(len(d.outputs))) if output_rows is None
                            else list(output_rows))
        self.boundary, self.with_zd = boundary, with_zd
        self.frames = (SOCKET_FRAME, d.spec.swing_sole)

    def __call__(self, z):
        z = np.asarray(z)
        if z.dtype != object:
            return self.evaluate(z)[0]
        zv = np.array([e.value() for e in z])
        f, J = self.evaluate(zv)
        return InitializeAutoDiff(f, J @ ExtractGradient(z)).ravel()

    def evaluate(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, m = self.d, self.d.model
        nq, nx, nu, no = m.nq, 2 * m.nq, m.B.shape[1], len(d.outputs)
        x, u = z[:nx], z[nx:nx + nu]
        na = no * (d.options.bezier_degree + 1)
        alpha = z[nx + nu:nx + nu + na].reshape(no, -1)
        th_a, th_b = z[-2], z[-1]
        nz = len(z)
        ia = slice(nx + nu, nx + nu + na)
        t = m.knot_terms(x, self.frames)
        rows, jac = [], []

        # ground force: F = m (J_c v̇ + J̇_c q̇ − g), v̇ = M⁻¹ (B u + g − C)
        r = m.B @ u + t.rhs
        vdot = np.linalg.solve(t.M, r)
        dvdot_x = np.linalg.solve(t.M, t.drhs - np.einsum("ijk,j->ik", t.dM, vdot))
        dvdot_u = np.linalg.solve(t.M, m.B)
        a = t.Jc @ vdot + t.bc
        da_x = np.einsum("ijk,j->ik", t.dJc, vdot) + t.Jc @ dvdot_x + t.dbc
        da_u = t.Jc @ dvdot_u
        F = m.mass * (a - np.array([0.0, -9.81]))
        dF = np.zeros((2, nz))
        dF[:, :nx] = m.mass * da_x
        dF[:, nx:nx + nu] = m.mass * da_u
        mu, w = self.mu, self.weight
        rows += [F[1] / w, (mu * F[1] - F[0]) / w, (mu * F[1] + F[0]) / w]
        jac += [dF[1] / w, (mu * dF[1] - dF[0]) / w, (mu * dF[1] + dF[0]) / w]
        if self.cop is not None:   # a flat foot: the ground's moment M (the pin's input)
            heel, toe, i_m = self.cop   # puts the centre of pressure on the foot:
            dM = np.zeros(nz)           # −toe F_z ≤ M ≤ heel F_z
            dM[nx + i_m] = 1.0
            rows += [(heel * F[1] - u[i_m]) / w, (toe * F[1] + u[i_m]) / w]
            jac += [(heel * dF[1] - dM) / w, (toe * dF[1] + dM) / w]

        # phase variable θ, θ̇ of the socket about the stance sole (at the origin)
        (sv, sd) = t.points[SOCKET_FRAME]
        rx, rz, rxd, rzd = sv
        n2 = rx * rx + rz * rz
        theta = math.atan2(rx, rz)
        theta_dot = (rz * rxd - rx * rzd) / n2
        dtheta = np.zeros(nz)
        dtheta[:nx] = (rz * sd[0] - rx * sd[1]) / n2
        dn2 = 2 * (rx * sd[0] + rz * sd[1])
        dthd = np.zeros(nz)
        dthd[:nx] = (sd[1] * rxd + rz * sd[2] - sd[0] * rzd - rx * sd[3]) / n2 \
            - theta_dot * dn2 / n2
        span = th_b - th_a
        tau = (theta - th_a) / span
        tau_dot = theta_dot / span
        dtau = dtheta / span
        dtau[-2] = (theta - th_b) / span**2
        dtau[-1] = -(theta - th_a) / span**2
        dtaud = dthd / span
        dtaud[-2] = theta_dot / span**2
        dtaud[-1] = -theta_dot / span**2
        b, b1, b2 = bernstein_derivatives(alpha.shape[1] - 1, tau)
        B, B1, B2 = alpha @ b, alpha @ b1, alpha @ b2
        for i in self.output_rows:
            qi = d.out_q[i]
            row = -B1[i] * dtau
            row[qi] += 1.0
            row[ia.start + i * len(b):ia.start + (i + 1) * len(b)] -= b
            rows.append(z[qi] - B[i])
            jac.append(row)
        if self.boundary:
            for i in self.output_rows:
                qi = d.out_q[i]
                row = -B2[i] * tau_dot * dtau - B1[i] * dtaud
                row[nq + qi] += 1.0
                row[ia.start + i * len(b):ia.start + (i + 1) * len(b)] -= b1 * tau_dot
                rows.append(z[nq + qi] - B1[i] * tau_dot)
                jac.append(row)
        rows.append(theta_dot)
        jac.append(dthd)
        (wv, wd) = t.points[d.spec.swing_sole]
        row = np.zeros(nz)
        row[:nx] = wd[1]
        rows.append(wv[1])
        jac.append(row)
        if self.with_zd:
            row = np.zeros(nz)
            row[:nx] = wd[3]
            rows.append(wv[3])
            jac.append(row)
        return np.array(rows, dtype=float), np.array(jac)


class GaitProblem:
    """Builds the two-domain program; ``solve()`` runs it.

    The class attributes are what a variant changes (``ankle_gait``: the knee-ankle
    model with flat feet): the model configuration, the outputs and the impulse size.
    """

    config: str = "sim"
    outputs: tuple[str, ...] = OUTPUTS
    impulse_size: int = 2
    #: The data-based initial guess's torques by inverse dynamics with gravity. False
    #: (the default problem's, kept so that ``models/gait/default.yaml`` is reproduced):
    #: ``CalcInverseDynamics`` with zero ``MultibodyForces`` leaves gravity out, so the
    #: guess's torques are M v̇ + C v only.
    initial_guess_gravity: bool = False

    def _output_weights(self) -> np.ndarray:
        """Weights of the outputs' squared distance from the data in the cost (all 1)."""
        return np.ones(len(self.outputs))

    def _pinned_model(self, spec: DomainSpec) -> PinnedModel:
        return PinnedModel(self.params, spec.stance_sole, spec.swing_sole)

    def __init__(self, human: HumanGait, options: GaitOptions | None = None,
                 params: ModelParams | None = None):
        self.human = human
        self.options = options or GaitOptions()
        self.options.validate()
        self.params = params or ModelParams()
        self.full = PlanarModel(model_path(self.params, "human_prosthesis", self.config))
        self.full_names = self.full.joint_names()
        self.full_ad = self.full.plant.ToAutoDiffXd()
        self.full_ad_context = self.full_ad.CreateDefaultContext()
        self.rigid = [i for i, n in enumerate(self.full_names)
                      if n not in INTERFACE_JOINTS]
        self.targets = data_targets(human, self.full, self.options)
        self.prog = MathematicalProgram()
        self.models = [self._pinned_model(s) for s in DOMAINS]
        self.domains = [_Domain(self.prog, s, m, self.options, self.targets, self.outputs,
                                self.impulse_size)
                        for s, m in zip(DOMAINS, self.models, strict=True)]
        self.defect_constraints = list(self.prog.GetAllConstraints())
        for d in self.domains:
            self._add_domain_constraints(d)
            self._add_cost(d)
        for a, b in ((0, 1), (1, 0)):
            self._add_impact(self.domains[a], self.domains[b])
        self._set_scaling()
        self._set_initial_guess()

    # --- per-domain constraints ---------------------------------------------
    def _add_domain_constraints(self, d: _Domain) -> None:
        o, m, prog = self.options, d.model, self.prog
        nq = m.nq
        weight = m.mass * 9.81
        mu = o.friction_coefficient
        lean, band = self.targets.trunk_lean, math.radians(o.torso_pitch_band_deg)
        for k in range(d.n):
            limits = o.torque_limit_fraction * m.effort_limits
            prog.AddBoundingBoxConstraint(-limits, limits, d.u(k))
            joints = [i for i, n in enumerate(m.joint_names) if n != PIN]
            speed = o.max_joint_speed_factor * self.targets.max_joint_speed_radps
            prog.AddBoundingBoxConstraint(-speed, speed, d.v(k)[joints])
            for knee in ("left_knee", "prosthesis_knee"):
                prog.AddBoundingBoxConstraint(math.radians(o.min_knee_deg), np.inf,
                                              d.q(k)[m.q_index(knee)])
            prog.AddLinearConstraint(m.torso_pitch_row.reshape(1, -1), [lean - band],
                                     [lean + band], d.q(k))
            boundary = k in (0, d.n - 1)
            s = k / (d.n - 1)
            if k == 0:
                z_bounds = ([-np.inf], [np.inf])
                zd_bounds = self._lift_off_bounds()  # the trailing foot lifts off
            elif k == d.n - 1:
                z_bounds = ([0.0], [0.0])            # the guard: swing foot on the ground
                zd_bounds = ([-np.inf], [-o.strike_speed_mps])
            else:
                z_bounds = ([4.0 * o.swing_clearance_m * s * (1 - s)], [np.inf])
                zd_bounds = None
            output_rows = self._knot_output_rows(d, boundary)
            ny = len(output_rows) * (2 if boundary else 1)
            cop = self._centre_of_pressure(d)
            nc = 0 if cop is None else 2
            lb = ([o.min_normal_force_fraction, 0.0, 0.0] + [0.0] * nc + [0.0] * ny
                  + [o.min_phase_rate])
            ub = ([o.max_normal_force_fraction] + [np.inf] * (2 + nc) + [0.0] * ny
                  + [np.inf])
            lb, ub = lb + z_bounds[0], ub + z_bounds[1]
            if zd_bounds is not None:
                lb, ub = lb + zd_bounds[0], ub + zd_bounds[1]
            knot = KnotConstraint(d, mu, weight, boundary, zd_bounds is not None, cop,
                                  output_rows)
            prog.AddConstraint(knot, lb, ub,
                               np.concatenate([d.x(k), d.u(k), d.alpha.ravel(), d.theta]),
                               description=f"{d.spec.name}_knot_{k}")

        def theta_ends(z, d=d):
            th0, _ = stance_angle(m, z[:nq], np.zeros(nq))
            th1, _ = stance_angle(m, z[nq:2 * nq], np.zeros(nq))
            return np.array([th0 - z[-2], th1 - z[-1]])

        prog.AddConstraint(theta_ends, [0.0, 0.0], [0.0, 0.0],
                           np.concatenate([d.q(0), d.q(d.n - 1), d.theta]),
                           description=f"{d.spec.name}_theta_ends")
        prog.AddLinearConstraint(d.theta[1] - d.theta[0] >= 0.1)

        t = self.targets
        tol_l, tol_v = o.step_length_tolerance, o.speed_tolerance

        def step(z, d=d):
            x_sw = m.point(z[:nq], d.spec.swing_sole)[0]
            duration = np.sum(z[nq:])
            return np.array([x_sw, x_sw - t.speed_mps * (1 - tol_v) * duration,
                             t.speed_mps * (1 + tol_v) * duration - x_sw])

        prog.AddConstraint(step, [t.step_length_m * (1 - tol_l), 0.0, 0.0],
                           [t.step_length_m * (1 + tol_l), np.inf, np.inf],
                           np.concatenate([d.q(d.n - 1), d.h()]),
                           description=f"{d.spec.name}_step")

    def _knot_output_rows(self, d: _Domain, boundary: bool) -> list[int]:
        """The outputs held on their curves (y = 0, and ẏ = 0 at the ends) at a knot: all."""
        return list(range(len(self.outputs)))

    def _lift_off_bounds(self) -> tuple[list[float], list[float]]:
        """Bounds on the trailing sole's ż right after the impact (it lifts off)."""
        return [0.0], [np.inf]

    def _centre_of_pressure(self, d: _Domain) -> tuple[float, float, int] | None:
        """The flat foot's (heel, toe, ground-moment input) for ``KnotConstraint``; None:
        a point foot."""
        return None

    def _add_cost(self, d: _Domain) -> None:
        o = self.options
        s = np.linspace(0.0, 1.0, d.n)
        data = human_targets(self.human, d.spec, s, self.outputs)
        w = 1.0 / d.n
        no, nu = len(self.outputs), d.model.B.shape[1]
        for k in range(d.n):
            self.prog.AddQuadraticErrorCost(w * np.diag(self._output_weights()), data[k],
                                            d.q(k)[d.out_q])
            self.prog.AddQuadraticErrorCost(o.effort_weight * w * np.eye(nu),
                                            np.zeros(nu), d.u(k))
        if o.bezier_smoothness_weight > 0.0:
            grid = np.linspace(0.0, 1.0, 101)
            A2 = np.array([bernstein_derivatives(o.bezier_degree, g)[2] for g in grid])
            H = 2 * o.bezier_smoothness_weight * A2.T @ A2 / len(grid)
            for j in range(no):
                self.prog.AddQuadraticCost(H, np.zeros(o.bezier_degree + 1), d.alpha[j],
                                           is_convex=True)

    # --- impacts --------------------------------------------------------------
    def position_map(self, a: _Domain, b: _Domain) -> np.ndarray:
        """P with q_b = P q_a at the impact (b's pin is a's swing-foot pitch)."""
        P = np.zeros((b.model.nq, a.model.nq))
        for i, name in enumerate(b.model.joint_names):
            if name == PIN:
                P[i] = a.model.swing_pitch_row
            else:
                P[i, a.model.q_index(name)] = 1.0
        return P

    def impact_residual(self, a: _Domain, b: _Domain, z) -> np.ndarray:
        """D (T_b q̇_b⁺ − T_a q̇_a⁻) − J_bᵀ Λ on the full model's rigid coordinates."""
        nq = a.model.nq
        qa, va, vb, lam = z[:nq], z[nq:2 * nq], z[2 * nq:3 * nq], z[3 * nq:]
        P = self.position_map(a, b)
        qb = P @ qa
        names = self.full_names
        q_full = a.model.to_full(names, qa)
        Ta = a.model.full_velocity_map(names, qa)
        Tb = b.model.full_velocity_map(names, qb)
        ad = np.asarray(z).dtype == object
        if ad:
            plant, ctx = self.full_ad, self.full_ad_context
            plant.SetPositions(ctx, q_full)
        else:
            plant, ctx = self.full.plant, self.full.context_at(q_full)
        D = plant.CalcMassMatrix(ctx)
        J = self._impact_jacobian(plant, ctx, plant.GetFrameByName(b.spec.stance_sole))
        r = D @ (Tb @ vb - Ta @ va) - J.T @ lam
        return r[self.rigid]

    def _impact_jacobian(self, plant, ctx, sole) -> np.ndarray:
        """The rows of the new stance foot's Jacobian the impact's impulse Λ acts on:
        a point foot's (x, z)."""
        return plant.CalcJacobianTranslationalVelocity(
            ctx, JacobianWrtVariable.kV, sole, np.zeros(3), plant.world_frame(),
            plant.world_frame())[[0, 2]]

    def _add_impact(self, a: _Domain, b: _Domain) -> None:
        prog, mu = self.prog, self.options.friction_coefficient
        P = self.position_map(a, b)
        nq = a.model.nq
        A = np.hstack([P, -np.eye(nq)])
        prog.AddLinearEqualityConstraint(A, np.zeros(nq),
                                         np.concatenate([a.q(a.n - 1), b.q(0)]))
        prog.AddConstraint(lambda z, a=a, b=b: self.impact_residual(a, b, z),
                           np.zeros(len(self.rigid)), np.zeros(len(self.rigid)),
                           np.concatenate([a.q(a.n - 1), a.v(a.n - 1), b.v(0), b.impulse]),
                           description=f"impact_{a.spec.name}_to_{b.spec.name}")
        lam = b.impulse
        prog.AddLinearConstraint(lam[1] >= 0.0)
        prog.AddLinearConstraint(mu * lam[1] - lam[0] >= 0.0)
        prog.AddLinearConstraint(mu * lam[1] + lam[0] >= 0.0)

    # --- numerics -------------------------------------------------------------
    def _set_scaling(self) -> None:
        """Torques and impulses to order one (SNOPT; IPOPT ignores variable scaling)."""
        if self.options.solver != "snopt":
            return
        for d in self.domains:
            for k in range(d.n):
                for var in d.u(k):
                    self.prog.SetVariableScaling(var, 50.0)
            for var in d.impulse:
                self.prog.SetVariableScaling(var, 20.0)

    def _posed_pinned(self, d: _Domain, percent: np.ndarray) -> np.ndarray:
        lean = self.targets.trunk_lean
        out = []
        for p in percent:
            qf = _posed_full_q(self.full, self.human, p, lean, self.outputs)
            out.append(d.model.from_full(self.full, qf))
        return np.array(out)

    def _set_initial_guess(self) -> None:
        """The data posed on the pinned models; velocities and torques from it."""
        t = self.targets
        for d in self.domains:
            m = d.model
            s = np.linspace(0.0, 1.0, d.n)
            percent = d.spec.start_percent + 50.0 * s
            rate = 50.0 / t.step_time_s  # percent per second
            dp = 0.5
            q = self._posed_pinned(d, percent)
            qp = self._posed_pinned(d, percent + dp)
            qm = self._posed_pinned(d, percent - dp)
            v = (qp - qm) / (2 * dp) * rate
            a = (qp - 2 * q + qm) / dp**2 * rate**2
            u = []
            forces = MultibodyForces(m.plant)
            for k in range(d.n):
                m.plant.SetPositions(m.context, q[k])
                m.plant.SetVelocities(m.context, v[k])
                if self.initial_guess_gravity:
                    m.plant.CalcForceElementsContribution(m.context, forces)
                tau = m.plant.CalcInverseDynamics(m.context, a[k], forces)
                uk = np.linalg.lstsq(m.B, tau, rcond=None)[0]
                u.append(np.clip(uk, -m.effort_limits, m.effort_limits))
            u = np.array(u)
            times = s * t.step_time_s
            self.prog.SetInitialGuess(d.dircol.time_step(0)[0], times[1])
            for k in range(d.n):
                self.prog.SetInitialGuess(d.x(k), np.concatenate([q[k], v[k]]))
                self.prog.SetInitialGuess(d.u(k), u[k])
            for k in range(d.n - 1):
                self.prog.SetInitialGuess(d.dircol.time_step(k)[0], times[1])
            fine = d.spec.start_percent + np.linspace(0.0, 50.0, 51)
            qf = self._posed_pinned(d, fine)
            th = np.array([stance_angle(m, qi, np.zeros(m.nq))[0] for qi in qf])
            tau = (th - th[0]) / (th[-1] - th[0])
            data = human_targets(self.human, d.spec, np.linspace(0.0, 1.0, 51), self.outputs)
            self.prog.SetInitialGuess(d.alpha, fit_bezier(tau, data, self.options.bezier_degree))
            self.prog.SetInitialGuess(d.theta, [th[0], th[-1]])
            self.prog.SetInitialGuess(d.impulse, [0.0, 0.1 * m.mass]
                                      + [0.0] * (self.impulse_size - 2))

    def _solver(self):
        o = self.options
        if o.solver == "snopt":
            solver = SnoptSolver()
            sid = solver.solver_id()
            self.prog.SetSolverOption(sid, "Major feasibility tolerance", o.feasibility_tolerance)
            self.prog.SetSolverOption(sid, "Minor feasibility tolerance", o.feasibility_tolerance)
            self.prog.SetSolverOption(sid, "Major optimality tolerance", o.optimality_tolerance)
            self.prog.SetSolverOption(sid, "Major iterations limit", o.max_iterations)
            self.prog.SetSolverOption(sid, "Iterations limit", 200000)
            self.prog.SetSolverOption(sid, "Superbasics limit", 2000)
        else:
            solver = IpoptSolver()
            sid = solver.solver_id()
            self.prog.SetSolverOption(sid, "tol", o.optimality_tolerance)
            self.prog.SetSolverOption(sid, "constr_viol_tol", o.feasibility_tolerance)
            self.prog.SetSolverOption(sid, "max_iter", o.max_iterations)
            self.prog.SetSolverOption(sid, "print_level", 0)
        if not solver.available() or not solver.enabled():
            raise UserError(f"solver {o.solver} is not available in this drake build")
        return solver

    def solve(self, progress: Callable[[int, float], None] | None = None) -> GaitSolution:
        solver = self._solver()
        count = [0]
        all_vars = self.prog.decision_variables()

        def callback(x):
            count[0] += 1
            if progress is not None:
                progress(count[0], 0.0)

        binding = self.prog.AddVisualizationCallback(callback, all_vars)
        t0 = time.perf_counter()
        try:
            result = solver.Solve(self.prog, self.prog.GetInitialGuess(all_vars), None)
        finally:
            self.prog.RemoveVisualizationCallback(binding)
        elapsed = time.perf_counter() - t0
        status = result.get_solution_result()
        domains = [self._domain_solution(d, result) for d in self.domains]
        sol = GaitSolution(None, result.is_success(), status.name, solver.solver_id().name(),
                           elapsed, count[0], float(result.get_optimal_cost()), domains,
                           self.targets, self.human, self.full, self.prog, result)
        sol.gait = self.make_gait(sol)
        return sol

    def _domain_solution(self, d: _Domain, result) -> DomainSolution:
        x = d.dircol.GetStateSamples(result)
        u = d.dircol.GetInputSamples(result)
        nq = d.model.nq
        th = result.GetSolution(d.theta)
        return DomainSolution(d.spec.name, d.spec, d.model, d.dircol.GetSampleTimes(result),
                              x[:nq].T, x[nq:].T, u.T, result.GetSolution(d.alpha), th[0], th[1],
                              result.GetSolution(d.impulse),
                              d.dircol.ReconstructStateTrajectory(result),
                              d.dircol.ReconstructInputTrajectory(result))

    def make_gait(self, sol: GaitSolution) -> Gait:
        domains = []
        for ds in sol.domains:
            qg, vg = ds.model.to_full(self.full_names, ds.q[-1], ds.v[-1])
            domains.append(DomainGait(
                name=ds.name, duration_s=_r(ds.duration), stance_foot=ds.spec.stance_sole,
                theta_plus=_r(ds.theta_plus), theta_minus=_r(ds.theta_minus),
                outputs=list(self.outputs), bezier=[[_r(a) for a in row] for row in ds.alpha],
                guard_q=[_r(x) for x in qg], guard_v=[_r(x) for x in vg]))
        steps = [ds.step_length for ds in sol.domains]
        period = sum(ds.duration for ds in sol.domains)
        return Gait(
            description=("Two-domain HZD gait (ps, pns) of the paper's simulation model "
                         "(ankles locked, point feet), optimized with DirectCollocation "
                         f"({self.options.knots} knots per domain, Bezier degree "
                         f"{self.options.bezier_degree}) to match the human data."),
            phase_variable=PHASE_DEFINITION,
            model=model_filename("human_prosthesis", self.config),
            joint_names=list(self.full_names), domains=domains,
            step_length_m=_r(float(np.mean(steps))), speed_mps=_r(sum(steps) / period),
            source=self.human.source)


def _r(x: float) -> float:
    """Rounded for a stable, readable gait file (12 significant digits)."""
    return float(f"{float(x):.12g}")

