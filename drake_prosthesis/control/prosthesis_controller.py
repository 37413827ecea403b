"""The prosthesis controller: a discrete LeafSystem at the controller's rate.

In prosthesis stance (ps) it runs the configured stance law — the
model-independent ``pd`` baseline or one of the ID-CLF-QP variants of eq.
8-9 (``id-clf-qp``, ``id-clf-qp-ff``, ``id-clf-qp-fest``, and beyond the paper
``id-clf-qp-fest-ri``: +F_est on a subsystem model with the human's inertia
reflected at the socket, ``control.reflected_inertia``; ``id-clf-qp-ffx``:
+F_f with the exact F_f consistent with the QP's own torque, F_f(u_s) =
F⁰ + G u_s from the oracle, simulation-only; ``id-clf-qp-lc-x``: the socket load
cell's reading made affine in the QP's torque the same way, its Ĝ from the
human's reflected inertia, ``estimation.load_cell_force``) — and in swing
(pns) the swing law (feedback linearization of the knee, or PD). Beyond the
paper, ``impedance`` is the clinic's finite-state impedance controller as
both laws (``control.impedance``; its phase is part of the tick memory). Its
outputs are held between ticks (a zero-order hold).

It reads only what a prosthesis could: its own state x̄ = (q̄, q̄̇) (from the
sensor system), the domain (foot switch), the swing phase, the force
estimator's 𝓕^avg, and — only where a law asks for the exact F_f of eq. 3
(``id-clf-qp-ff``, ``id-clf-qp-ffx``, and the paper simulation's swing law,
``swing_force: exact``) — the F_f oracle's. Which it needs it declares (``force_source``:
``FORCE_SOURCES``); the Prosthesis diagram wires the F_f input only then.

A QP that OSQP does not solve is solved again with Clarabel
(``qp_fallback_solver``); one that still fails (or is only "solved
inaccurate") never reaches the motor: that tick falls back to the PD law
and is counted. Every torque is clipped
to the motor limits (``hardware.motor.saturate``). Faults (``faults``): a
measurement that is not finite (a NaN reading) holds the last torque for
up to ``fault_hold_s``, then commands zero torque (a passive knee) until
the sensors recover; a missed tick holds every output for another tick.
Each is flagged in the tick's ``Diagnostics`` (``sensor_invalid``,
``torque_held``, ``torque_zeroed``, ``missed_tick``), so the summary counts
them with their times.
"""


import dataclasses as dc
import math

import numpy as np
from pydrake.common.containers import namedview
from pydrake.systems.framework import LeafSystem

from drake_prosthesis.common.config_io import require_positive
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.control.ankle_pd import ANKLE, AnklePDConfig, ankle_pd_torque
from drake_prosthesis.control.id_clf_qp import IDCLFQP, QP_BACKENDS, QPWeights
from drake_prosthesis.control.impedance import (
    UNSET,
    ImpedanceConfig,
    Phase,
    impedance_torque,
    load_impedance,
    next_phase,
)
from drake_prosthesis.control.interaction_force_oracle import AffineForce
from drake_prosthesis.control.joint_laws import (
    pd_torque,
    swing_feedback_linearization,
    swing_outputs,
)
from drake_prosthesis.control.reflected_inertia import ReflectedInertiaConfig
from drake_prosthesis.control.res_clf import RESCLF
from drake_prosthesis.control.swing_clf_qp import SwingCLFQP, swing_torque_given_base
from drake_prosthesis.control.swing_hold import (
    SWING_HOLDS,
    held_swing_torque,
    offset_swing_knee_end,
)
from drake_prosthesis.gait.gait_file import Gait
from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.hardware.faults import FaultConfig, InjectedSoftwareFault
from drake_prosthesis.hardware.motor import saturate
from drake_prosthesis.plant.hybrid_plant import PS
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem

STANCE_LAWS = ("pd", "id-clf-qp", "id-clf-qp-ff", "id-clf-qp-fest", "id-clf-qp-fest-ri",
               "id-clf-qp-mo", "id-clf-qp-mo-ri", "id-clf-qp-lc", "id-clf-qp-ffx", "impedance",
               "id-clf-qp-lc-x")
#: Stance laws that are also the swing law (one FSM over the whole stride: the clinic's).
WHOLE_STRIDE_LAWS = ("impedance",)
#: Laws whose stance QP model carries the human's reflected inertia (beyond the paper).
REFLECTED_LAWS = ("id-clf-qp-fest-ri", "id-clf-qp-mo-ri")
#: The force source behind each estimated-force law's ``F_hat`` (beyond the paper:
#: the generalized-momentum observer and the socket load cell; the Prosthesis wires it).
FORCE_ESTIMATORS = {"id-clf-qp-fest": "eq12", "id-clf-qp-fest-ri": "eq12",
                    "id-clf-qp-mo": "momentum-observer", "id-clf-qp-mo-ri": "momentum-observer",
                    "id-clf-qp-lc": "load-cell", "id-clf-qp-lc-x": "load-cell"}
#: Force-source laws whose source also gives the term's answer to u_s (``F_per_u``:
#: the load cell's reading made consistent with the QP's torque through the human's
#: reflected inertia, ``estimation.load_cell_force``; beyond the paper).
AFFINE_SOURCE_LAWS = ("id-clf-qp-lc-x",)
#: Laws that report the physical socket force from their source's ``net_force``.
NET_FORCE_LAWS = (*REFLECTED_LAWS, "id-clf-qp-mo", "id-clf-qp-lc")
SWING_LAWS = ("feedback-linearization", "pd", "clf-qp", "impedance")
#: Swing laws that use the model and the interaction term (``swing_force``).
MODEL_SWING_LAWS = ("feedback-linearization", "clf-qp")
SWING_FORCES = ("exact", "estimate", "none", "imu")
#: Where a law's interaction force comes from: nowhere ("none"), the force
#: estimator's 𝓕^avg (eq. 10-12, "estimator") or the exact F_f of eq. 3 under
#: the full-order feedback-linearizing torque ("oracle", a simulation-only
#: signal). Listed from the least to the most the prosthesis must be given.
FORCE_SOURCES = ("none", "estimator", "oracle")
#: The force each stance law needs (eq. 8: none or exact F_f; eq. 9: 𝓕^est).
STANCE_FORCE = {"pd": "none", "id-clf-qp": "none", "id-clf-qp-ff": "oracle",
                **{law: "estimator" for law in FORCE_ESTIMATORS}, "id-clf-qp-ffx": "oracle",
                "impedance": "none"}
#: The interaction term each QP stance law puts into eq. 4 ("exact-affine": J̄_fᵀ(F⁰ +
#: G u_s), the exact F_f as a function of the QP's own torque, the oracle's ``F_f_affine``).
STANCE_TERM = {"id-clf-qp": "none", "id-clf-qp-ff": "exact",
               **{law: "estimate" for law in FORCE_ESTIMATORS}, "id-clf-qp-ffx": "exact-affine",
               **{law: "estimate-affine" for law in AFFINE_SOURCE_LAWS}}
#: OSQP settings of the -fest-ri QP, whose model carries the human (``QPWeights``).
REFLECTED_QP = {"scale_dynamics": True, "adaptive_rho_interval": 50, "admm_rho": 1e-3}
#: The force of each ``swing_force`` setting of the swing feedback linearization.
SWING_FORCE = {"exact": "oracle", "estimate": "estimator", "none": "none", "imu": "none"}
#: ``swing_force: imu`` (beyond the paper): no force at all; the base's acceleration
#: (ẍ, z̈, θ̈), measured by the socket IMU's filter, fixes eq. 4's base rows, and the
#: knee row gives the torque (the socket force is whatever the base rows need).

Diagnostics = namedview("Diagnostics", [
    "domain", "tau", "y", "y_dot", "y_desired", "V", "Vdot", "bound", "delta", "qp_status",
    "qp_solve_us", "qp_solved", "qp_failed", "fallback", "u", "u_raw", "estimate_available",
    "sensor_invalid", "torque_held", "torque_zeroed", "missed_tick", "impedance_phase"])
#: Diagnostics fields that flag a tick whose measurement the controller did not use.
UNMEASURED_FLAGS = ("sensor_invalid", "missed_tick")


#: What the controller remembers between ticks besides its held outputs: the
#: ticks in a row with a non-finite measurement, the domain of the last tick
#: (−1 before the first), and for the "last-stance" prior whether one is
#: held and whether this stance's has been taken; the impedance FSM's phase
#: (``impedance.Phase``, −1 before the first tick) and when it was entered (s);
#: the ticks in a row up to the last that ran a model-based swing law (the last one's
#: torque held in ``swing_u``).
TickMemory = namedview("TickMemory", ["invalid_ticks", "previous_domain", "prior_held",
                                      "prior_captured", "impedance_phase",
                                      "impedance_entered_s", "swing_law_ticks"])


def diagnostics_fields() -> tuple[str, ...]:
    """The names of a ``diagnostics`` row's columns, in order."""
    return tuple(Diagnostics.get_fields())


def diagnostic(rows: np.ndarray, name: str) -> np.ndarray:
    """One ``Diagnostics`` field over logged rows (ticks × fields)."""
    return rows[:, diagnostics_fields().index(name)]


@dc.dataclass
class Held:
    """What a tick leaves held until the next: the five outputs, the memory, the
    stance prior (``ReflectedInertiaConfig.prior``: "last-stance") and the model-based
    swing law's own torque of the tick (``swing_hold``: "midpoint")."""

    u: np.ndarray
    JtL: np.ndarray
    F: np.ndarray
    Fs: np.ndarray
    diag: np.ndarray
    memory: np.ndarray
    prior: np.ndarray
    swing_u: np.ndarray


@dc.dataclass
class Command:
    """One tick's result: torque, the QP's J̄_hᵀλ̄_h (for the estimator; zero
    without a QP), the interaction term the law assumed (zero if none) and
    that term as the physical socket force J̄_fᵀ F_f of eq. 4 (``socket``; the
    same as ``force`` except for -fest-ri, whose QP assumes the residual of
    its augmented model: there the estimator's net force on the prosthesis
    minus this tick's J̄_hᵀ λ̄_h, so that J̄_hᵀ λ̄_h + socket is the estimate
    the paper's Fig. 4b compares)."""

    u: np.ndarray
    JtL: np.ndarray
    force: np.ndarray
    socket: np.ndarray | None = None


@dc.dataclass
class ProsthesisControlConfig:
    """The prosthesis's laws and its tick. Defaults: the paper's simulation (1 kHz, N = 1).

    ``rate_hz`` is the prosthesis's one rate: its sensors, force estimator,
    controller and motor drive all tick every ``period_s``.
    """

    stance: str = "id-clf-qp-fest"
    swing: str = "feedback-linearization"
    #: Force used by the swing feedback linearization (the paper's simulation
    #: computes it from the model: "exact").
    swing_force: str = "exact"
    rate_hz: float = 1000.0
    #: RES-CLF: ε and the diagonal of Q (for ξ = (y, ẏ)).
    epsilon: float = 0.05
    clf_q_diag: list[float] = dc.field(default_factory=lambda: [1.0, 1.0])
    qp_sigma: float = 1e-7
    qp_rho: float = 1e4
    #: OSQP's iteration cap; a solve that hits it is a failed tick (PD fallback).
    qp_max_iter: int = 20000
    #: Start each tick's OSQP solve from the last tick's solution.
    qp_warm_start: bool = False
    #: A tick OSQP does not solve is solved again with Clarabel (interior point)
    #: before it counts as a QP failure (``QPWeights.fallback_solver``).
    qp_fallback_solver: bool = True
    #: How the stance QP is solved (``QP_BACKENDS``): one persistent OSQP workspace,
    #: warm-started every tick, or Drake's ``OsqpSolver`` (a new OSQP setup every tick;
    #: the reference). ``qp_warm_start`` is the latter's option.
    qp_backend: str = "osqp-workspace"
    #: PD gains on the knee (Nm/rad, Nm s/rad): the stance baseline and fallback.
    #: Stiff enough to carry body weight on a bent knee (softer gains buckle it).
    pd_kp: float = 3000.0
    pd_kd: float = 100.0
    #: PD gains of the swing knee (the paper's hardware swing law).
    swing_pd_kp: float = 150.0
    swing_pd_kd: float = 6.0
    #: Swing feedback linearization gains (1/s², 1/s).
    swing_kp: float = 400.0
    swing_kd: float = 40.0
    #: The swing ID-CLF-QP's RES-CLF ε (``swing: clf-qp``); 0 = the stance's ``epsilon``.
    swing_epsilon: float = 0.0
    #: The torque a model-based swing law (``MODEL_SWING_LAWS``) holds over a tick
    #: (``swing_hold.SWING_HOLDS``): "tick" (its torque at the tick, the reference)
    #: or "midpoint" (extrapolated to the middle of the hold from the last tick's).
    swing_hold: str = "tick"
    #: A model-based swing law's knee offset at the strike (deg), blended in over late
    #: swing (``swing_hold.offset_swing_knee_end``); negative extends the knee and lifts
    #: the foot against the default gait's grazing strike. 0 = the gait as designed.
    swing_knee_end_offset_deg: float = 0.0
    #: Force estimator average length N (eq. 12).
    estimator_n: int = 1
    #: On a measurement that is not finite, hold the last torque this long
    #: (s), then command zero torque until the measurement recovers.
    fault_hold_s: float = 0.02
    #: The human's inertia reflected at the socket (``id-clf-qp-fest-ri`` only).
    reflected_inertia: ReflectedInertiaConfig = dc.field(default_factory=ReflectedInertiaConfig)
    #: The impedance FSM's parameter file (``impedance`` laws; "" = the packaged
    #: ``data/impedance_fsm.yaml``, its sources stated in it).
    impedance_file: str = ""
    #: The prosthesis's own model of its stance foot (``ProsthesisSubsystem``): "point"
    #: (the paper's simulation) or "flat" (heel and toe held: the knee-ankle hardware).
    foot: str = "point"
    #: The ankle of a knee-ankle prosthesis: "output" (tracked with the knee where the
    #: gait has an ankle output) or "pd" (the paper's hardware, §IV-V: the
    #: varying-set-point PD of ``ankle_pd``, in both domains; the knee's law alone
    #: tracks, its QP with the ankle's torque fixed).
    ankle: str = "output"
    ankle_pd: AnklePDConfig = dc.field(default_factory=AnklePDConfig)

    def validate(self, path: str) -> None:
        for name, valid in (("stance", STANCE_LAWS), ("swing", SWING_LAWS),
                            ("swing_force", SWING_FORCES), ("qp_backend", QP_BACKENDS),
                            ("swing_hold", SWING_HOLDS)):
            if getattr(self, name) not in valid:
                raise UserError(f"unknown {path}{name} '{getattr(self, name)}' "
                                f"(valid: {', '.join(valid)})")
        require_positive(path, "rate_hz", self.rate_hz)
        if not 0 < self.epsilon < 1:
            raise UserError(f"{path}epsilon must lie in (0, 1), got {self.epsilon}")
        if not 0 <= self.swing_epsilon < 1:
            raise UserError(f"{path}swing_epsilon must lie in [0, 1) (0: epsilon), "
                            f"got {self.swing_epsilon}")
        if not (math.isfinite(self.swing_knee_end_offset_deg)
                and abs(self.swing_knee_end_offset_deg) <= 10.0):
            raise UserError(f"{path}swing_knee_end_offset_deg must be a number in [-10, 10], "
                            f"got {self.swing_knee_end_offset_deg}")
        if self.estimator_n < 1:
            raise UserError(f"{path}estimator_n must be >= 1, got {self.estimator_n}")
        if len(self.clf_q_diag) != 2 or min(self.clf_q_diag) <= 0:
            raise UserError(f"{path}clf_q_diag must be two positive numbers")
        if not (self.fault_hold_s >= 0 and math.isfinite(self.fault_hold_s)):
            raise UserError(f"{path}fault_hold_s must be a finite number >= 0, "
                            f"got {self.fault_hold_s}")
        if self.uses_impedance:
            load_impedance(self.impedance_file)  # a bad file: its one-line error
        if self.foot not in ("point", "flat") or self.ankle not in ("output", "pd"):
            raise UserError(f"{path}foot must be point or flat and {path}ankle output or "
                            f"pd (got '{self.foot}', '{self.ankle}')")
        if self.ankle == "pd" and self.swing in MODEL_SWING_LAWS:
            raise UserError(f"{path}ankle pd needs a model-free swing law ({path}swing: pd): "
                            "the swing feedback linearization drives every prosthesis joint")

    @property
    def uses_impedance(self) -> bool:
        """Whether a law is the impedance FSM (``control.impedance``)."""
        return "impedance" in (self.stance, self.swing)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def force_source(config: ProsthesisControlConfig) -> str:
    """The F_f source the configured laws need: the most of the stance law's
    (``STANCE_FORCE``) and, for the swing feedback linearization, its ``swing_force``."""
    needs = [STANCE_FORCE[config.stance]]
    if config.swing in MODEL_SWING_LAWS:
        needs.append(SWING_FORCE[config.swing_force])
    return max(needs, key=FORCE_SOURCES.index)


def stance_clf(config: ProsthesisControlConfig, n_outputs: int) -> RESCLF:
    """The RES-CLF of eq. 6 for ``n_outputs`` prosthesis outputs: ε and Q = diag(q ⊗ 1)."""
    q_diag = np.array(config.clf_q_diag, float)
    return RESCLF(n_outputs, config.epsilon, np.diag(np.repeat(q_diag, n_outputs)))


class ProsthesisController(LeafSystem):
    """Stance and swing laws of the prosthesis, updated every ``period_s``.

    Inputs: ``x_bar`` (q̄, q̄̇), ``domain``, ``swing_phase`` (τ, τ̇ in pns),
    ``F_hat`` (𝓕^avg), ``F_f`` (exact; declared only when ``force_source`` is
    "oracle"), ``F_f_affine`` (the oracle's ``AffineForce``; -ffx only), and the
    estimator's ``net_force`` (D̄ q̈̄^est + H̄ − B̄ u_s on the prosthesis's own model;
    -fest-ri reports the socket force from it) and
    ``estimate_count`` (the residuals in 𝓕^avg; none: the PD fallback).
    Outputs (held): ``u_s``, ``Jh_T_lambda`` (J̄_hᵀ λ̄_h of the last QP, for
    the estimator), ``F_used``, ``F_socket`` (``Command.socket``) and
    ``diagnostics`` (a ``Diagnostics`` vector). The
    ``ProsthesisControllerProtocol`` of ``prosthesis/`` is this class's
    outside. ``stance_subsystem`` (default ``subsystem``) is the stance QP's
    model: the reflected-inertia model for -fest-ri.
    """

    def __init__(self, subsystem: ProsthesisSubsystem, gait: Gait, u_max: np.ndarray,
                 config: ProsthesisControlConfig, faults: FaultConfig | None = None,
                 stance_subsystem: ProsthesisSubsystem | None = None):
        super().__init__()
        self.sub, self.model, self.config = subsystem, subsystem.model, config
        self.faults = faults or FaultConfig()
        self.gait_ps = gait.domain("ps").prosthesis_part()
        self.gait_pns = gait.domain("pns").prosthesis_part()
        #: The ankle under the varying-set-point PD: (its u column, q and v index), or None.
        self.ankle_pd, self._ankle = None, None
        if config.ankle == "pd":
            if ANKLE not in self.model.actuator_names():
                raise UserError("prosthesis.ankle pd needs a model with the prosthesis ankle "
                                "(model_config: full)")
            self.ankle_pd = config.ankle_pd.with_gait(self.gait_ps, self.gait_pns)
            self._ankle = (self.model.actuator_names().index(ANKLE),
                           self.model.q_index(ANKLE), self.model.v_index(ANKLE))
            knee_only = [j for j in self.gait_ps.outputs if j != ANKLE]
            self.gait_ps, self.gait_pns = (g.subset(knee_only)
                                           for g in (self.gait_ps, self.gait_pns))
        if config.swing in MODEL_SWING_LAWS:
            self.gait_pns = offset_swing_knee_end(
                self.gait_pns, math.radians(config.swing_knee_end_offset_deg))
        self.u_max = np.asarray(u_max, float)
        self.force_source = force_source(config)
        self.joints = self.gait_ps.outputs
        self._v_idx = [self.model.v_index(j) for j in self.joints]
        self._q_idx = [self.model.q_index(j) for j in self.joints]
        self.clf = stance_clf(config, len(self.joints))
        weights = QPWeights(config.qp_sigma, config.qp_rho, config.qp_max_iter,
                            config.qp_warm_start, fallback_solver=config.qp_fallback_solver,
                            backend=config.qp_backend)
        if config.stance in (*REFLECTED_LAWS, *AFFINE_SOURCE_LAWS):  # rows ~ the human's
            weights = dc.replace(weights, **REFLECTED_QP)
        self.qp = IDCLFQP(stance_subsystem or subsystem, self.clf, self.u_max, weights)
        # Beyond the paper: the ID-CLF-QP in swing, on the prosthesis's own model.
        swing_clf = (stance_clf(dc.replace(config, epsilon=config.swing_epsilon),
                                len(self.joints)) if config.swing_epsilon else self.clf)
        self.swing_qp = (SwingCLFQP(self.model, self._v_idx, swing_clf, self.u_max,
                                    dc.replace(weights, **REFLECTED_QP))
                         if config.swing == "clf-qp" else None)
        nq, nv, nu = self.model.nq, self.model.nv, self.model.B.shape[1]
        self.nq, self.nv, self.nu = nq, nv, nu
        self.x_port = self.DeclareVectorInputPort("x_bar", nq + nv)
        self.domain_port = self.DeclareVectorInputPort("domain", 1)
        self.phase_port = self.DeclareVectorInputPort("swing_phase", 2)
        self.F_hat_port = self.DeclareVectorInputPort("F_hat", nv)
        self.net_force_port = self.DeclareVectorInputPort("net_force", nv)
        self.count_port = self.DeclareVectorInputPort("estimate_count", 1)
        # The exact F_f only for a law that needs it: what it cannot see has no port.
        self.F_f_port = (self.DeclareVectorInputPort("F_f", 3)
                         if self.force_source == "oracle" else None)
        self.F_f_affine_port = (
            self.DeclareVectorInputPort("F_f_affine", AffineForce.size(nu))
            if STANCE_TERM.get(config.stance) == "exact-affine" else None)
        self.F_per_u_port = (self.DeclareVectorInputPort("F_per_u", nv * nu)
                             if STANCE_TERM.get(config.stance) == "estimate-affine" else None)
        self.base_acceleration_port = (
            self.DeclareVectorInputPort("base_acceleration", 3)
            if config.swing_force == "imu" and config.swing in MODEL_SWING_LAWS else None)
        self._base_v_idx = [self.model.v_index(j) for j in ("base_x", "base_z", "base_pitch")]
        self._n_diag = len(diagnostics_fields())
        self.impedance: ImpedanceConfig | None = None
        if config.uses_impedance:
            if self.joints != ["prosthesis_knee"]:
                raise UserError(f"the impedance law drives the knee alone; this model's "
                                f"prosthesis outputs are {self.joints} (use model_config: sim)")
            self.impedance = load_impedance(config.impedance_file)
        self._declare_held_state()
        # The QP's warm start lives outside the context: a Simulator that is initialized
        # again (a reused diagram: the stability return map) starts it cold, as a new run.
        self.DeclareInitializationPublishEvent(self._cold_start)

    def _cold_start(self, context) -> None:
        self.qp.cold_start()

    def _declare_held_state(self) -> None:
        """Discrete state, one group per held output (each its state output
        port) and the ``TickMemory``; all updated every ``period_s``."""
        memory = TickMemory(np.zeros(len(TickMemory.get_fields())))
        memory.previous_domain = -1.0
        memory.impedance_phase = UNSET
        sizes = {"u": self.nu, "JtL": self.nv, "F": self.nv, "Fs": self.nv,
                 "diag": self._n_diag, "prior": self.nv, "swing_u": self.nu}
        self._groups = {key: self.DeclareDiscreteState(n) for key, n in sizes.items()}
        self._groups["memory"] = self.DeclareDiscreteState(memory[:])
        self.DeclarePeriodicDiscreteUpdateEvent(self.config.period_s, 0.0, self._update)
        for port, key in (("u_s", "u"), ("Jh_T_lambda", "JtL"), ("F_used", "F"),
                          ("F_socket", "Fs"), ("diagnostics", "diag")):
            self.DeclareStateOutputPort(port, self._groups[key])

    @property
    def carries_stance_prior(self) -> bool:
        """Whether a stance starts from the last stance's first residual (the
        "last-stance" prior): the one state this controller carries across impacts."""
        return self._stance_prior() == "last-stance"

    def stance_prior(self, context) -> np.ndarray | None:
        """The held "last-stance" prior (its own context), None if none is held."""
        memory = TickMemory(context.get_discrete_state(self._groups["memory"]).get_value())
        if not memory.prior_held:
            return None
        return context.get_discrete_state(self._groups["prior"]).get_value().copy()

    def set_stance_prior(self, context, prior: np.ndarray) -> None:
        """Holds ``prior`` as the last stance's first residual (its own context)."""
        memory = TickMemory(context.get_discrete_state(self._groups["memory"]).get_value().copy())
        memory.prior_held = 1.0
        context.SetDiscreteState(self._groups["prior"], np.asarray(prior, dtype=float))
        context.SetDiscreteState(self._groups["memory"], memory[:])

    def _held(self, context) -> Held:
        return Held(**{key: context.get_discrete_state(group).get_value()
                       for key, group in self._groups.items()})

    # --- the tick ------------------------------------------------------------
    def _update(self, context, discrete_state) -> None:
        t, held = context.get_time(), self._held(context)
        if self.faults.active("software-exception", t, self.config.period_s):
            raise InjectedSoftwareFault(f"injected software fault at t = {t:.3f} s")
        if self.faults.active("missed-tick", t, self.config.period_s):
            held = self._missed_tick(held)
        else:
            held = self._tick(context, held)
        for key, group in self._groups.items():
            discrete_state.get_mutable_vector(group).SetFromVector(getattr(held, key))

    def _tick(self, context, held: Held) -> Held:
        x = self.x_port.Eval(context)
        domain = int(round(self.domain_port.Eval(context)[0]))
        if not np.all(np.isfinite(x)):
            return self._invalid_measurement(held, domain)
        old = TickMemory(held.memory)
        first_tick = domain != int(old.previous_domain)
        q, v = x[:self.nq], x[self.nq:]
        d = Diagnostics(np.zeros(self._n_diag))
        d.domain = domain
        memory = TickMemory(np.zeros(len(TickMemory.get_fields())))
        memory.previous_domain = domain
        memory.prior_held = old.prior_held
        memory.prior_captured = 0.0 if first_tick else old.prior_captured
        memory.impedance_phase, memory.impedance_entered_s = (
            old.impedance_phase, old.impedance_entered_s)
        if self.impedance is not None:
            self._impedance_fsm(context.get_time(), domain, old, memory, q, v)
        d.impedance_phase = memory.impedance_phase
        prior = held.prior
        if domain == PS:
            cmd = self._stance(context, q, v, first_tick, d,
                               prior if old.prior_held else None)
            if self.carries_stance_prior and d.estimate_available and not memory.prior_captured:
                prior = cmd.force.copy()  # this stance's first residual: the next's prior
                memory.prior_held = memory.prior_captured = 1.0
        else:
            cmd = self._swing(context, q, v, d)
        if self._ankle is not None:
            cmd = dc.replace(cmd, u=self._with_ankle(cmd.u, domain, d.tau, q, v))
        swing_u = held.swing_u
        if domain != PS and self.config.swing in MODEL_SWING_LAWS and not d.fallback:
            # The law's own torque, held as swing_hold says. Not extrapolated from a
            # swing's first tick: its base acceleration (swing_force: imu) reads zero.
            swing_u = cmd.u.copy()
            cmd = dc.replace(cmd, u=held_swing_torque(
                cmd.u, held.swing_u if old.swing_law_ticks >= 2 else None,
                self.config.swing_hold))
            memory.swing_law_ticks = old.swing_law_ticks + 1
        u = cmd.u
        d.u_raw = u[0]
        if not np.all(np.isfinite(u)):
            u, d.fallback = np.zeros(self.nu), 1.0
        u = saturate(u, self.u_max)
        d.u = u[0]
        socket = cmd.force if cmd.socket is None else cmd.socket
        return Held(u, cmd.JtL, cmd.force, socket, d[:], memory[:], prior, swing_u)

    def _ankle_torque(self, domain: int, tau: float, q, v) -> float:
        """The ankle's varying-set-point PD (``ankle_pd``) at the domain's phase τ."""
        _, iq, iv = self._ankle
        return ankle_pd_torque(self.ankle_pd, domain, tau, float(q[iq]), float(v[iv]))

    def _with_ankle(self, u: np.ndarray, domain: int, tau: float, q, v) -> np.ndarray:
        """The knee law's torque (knee only, or both with the ankle's to replace) with
        the ankle's PD torque in its column."""
        col = self._ankle[0]
        full = np.zeros(self.nu)
        others = [i for i in range(self.nu) if i != col]
        u = np.asarray(u, float)
        full[others] = u if len(u) == len(others) else u[others]
        full[col] = self._ankle_torque(domain, tau, q, v)
        return full

    def _ankle_fixed(self, q, v, force: np.ndarray, force_per_u: np.ndarray | None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The QP's interaction term with the ankle's torque fixed at its PD value: B̄_a u_a
        moves to the known side of eq. 4 and the QP's ankle column is taken out of it
        (its variable then enters only W(Υ); ``_with_ankle`` replaces it)."""
        col = self._ankle[0]
        out = output_terms(self.model, q, v, self.gait_ps)
        B_a = self.model.B[:, col]
        per_u = np.zeros((self.nv, self.nu)) if force_per_u is None else np.array(force_per_u)
        u_a = self._ankle_torque(PS, out.tau, q, v)
        if force_per_u is not None:   # the affine term at the fixed ankle torque
            force = force + per_u[:, col] * u_a
        per_u[:, col] = -B_a
        return force + B_a * u_a, per_u

    def _invalid_measurement(self, held: Held, domain: int) -> Held:
        """A NaN reading: hold the last torque for ``fault_hold_s``, then zero torque.

        The previous domain is kept, so the first good tick after an impact
        inside the fault still knows the estimator has nothing to go on.
        """
        memory = TickMemory(held.memory.copy())
        memory.invalid_ticks += 1
        memory.swing_law_ticks = 0.0  # no swing law ran: nothing to extrapolate from
        hold = memory.invalid_ticks * self.config.period_s <= self.config.fault_hold_s + 1e-12
        u = held.u if hold else np.zeros(self.nu)
        d = Diagnostics(np.zeros(self._n_diag))
        d.tau = d.y = d.y_dot = d.y_desired = np.nan  # not measured this tick
        d.domain, d.sensor_invalid, d.u, d.u_raw = domain, 1.0, u[0], u[0]
        d.impedance_phase = memory.impedance_phase
        d.torque_held, d.torque_zeroed = float(hold), float(not hold)
        return Held(u, held.JtL, held.F, held.Fs, d[:], memory[:], held.prior, held.swing_u)

    def _missed_tick(self, held: Held) -> Held:
        """The controller did not run: every output holds; only the flags change."""
        d = Diagnostics(held.diag.copy())
        for flag in ("qp_solve_us", "qp_solved", "qp_failed", "fallback", "sensor_invalid",
                     "torque_held", "torque_zeroed"):
            setattr(d, flag, 0.0)
        d.missed_tick = 1.0
        memory = TickMemory(held.memory.copy())
        memory.swing_law_ticks = 0.0  # the last law torque is two ticks old now
        return dc.replace(held, diag=d[:], memory=memory[:])

    def _force(self, context, q, v, which: str) -> np.ndarray:
        if which == "exact":
            return self.sub.interaction_jacobian(q, v).T @ self.F_f_port.Eval(context)
        if which == "estimate":
            return self.F_hat_port.Eval(context)
        return np.zeros(self.nv)

    def _affine_force(self, context, q, v) -> tuple[np.ndarray, np.ndarray]:
        """J̄_fᵀ F⁰ and J̄_fᵀ G: the interaction term J̄_fᵀ F_f(u_s) as (term at u_s = 0,
        its derivative in u_s)."""
        F = AffineForce.from_vector(self.F_f_affine_port.Eval(context))
        J_f = self.sub.interaction_jacobian(q, v)
        return J_f.T @ F.F0, J_f.T @ F.G

    def _command(self, u: np.ndarray, JtL=None, force=None, socket=None) -> Command:
        zero = np.zeros(self.nv)
        return Command(u, zero if JtL is None else JtL, zero if force is None else force,
                       socket)

    def _pd_stance(self, q, v, d) -> np.ndarray:
        g = self.gait_ps
        out = output_terms(self.model, q, v, g)
        d.tau, d.y, d.y_dot, d.y_desired = out.tau, out.y[0], out.y_dot[0], out.y_desired[0]
        return pd_torque(out.y, out.y_dot, self.config.pd_kp, self.config.pd_kd)

    def _stance_prior(self) -> str:
        """What the stance law does before the estimator has a residual (PRIORS)."""
        if self.config.stance in REFLECTED_LAWS:
            return self.config.reflected_inertia.prior
        return "pd"

    def _stance(self, context, q, v, first_tick: bool, d,
                prior: np.ndarray | None = None) -> Command:
        """The stance law; ``prior``: the last stance's first residual, if held."""
        law = self.config.stance
        if law == "pd":
            return self._command(self._pd_stance(q, v, d))
        if law == "impedance":
            self._pd_stance(q, v, d)  # the gait's output error: a diagnostic only
            return self._command(self._impedance(q, v, d))
        which = STANCE_TERM[law]
        no_estimate = which.startswith("estimate") and (first_tick or self._no_estimate(context))
        kind = self._stance_prior()
        if no_estimate and (kind == "pd" or (kind == "last-stance" and prior is None)):
            # The estimator's history ends at the impact: nothing to estimate from yet.
            d.fallback = 1.0
            return self._command(self._pd_stance(q, v, d))
        d.estimate_available = float(not no_estimate)
        force_per_u = None
        if which == "exact-affine":
            force, force_per_u = self._affine_force(context, q, v)
        elif which == "estimate-affine" and not no_estimate:   # -lc-x: F_hat + Ĝ u_s
            force = self.F_hat_port.Eval(context)
            force_per_u = self.F_per_u_port.Eval(context).reshape(self.nv, self.nu)
        elif not no_estimate:
            force = self._force(context, q, v, which)
        else:
            force = np.zeros(self.nv) if kind == "zero" else prior
        if self._ankle is not None:
            qp_force, qp_per_u = self._ankle_fixed(q, v, force, force_per_u)
            r = self.qp.solve(q, v, self.gait_ps, qp_force, qp_per_u)
        else:
            r = self.qp.solve(q, v, self.gait_ps, force, force_per_u)
        socket = None
        if law in NET_FORCE_LAWS:  # the physical socket force, as Fig. 4b compares it
            socket = self.net_force_port.Eval(context) - (r.J_h.T @ r.lam if r.success else 0)
        out = r.outputs
        d.tau, d.y, d.y_dot, d.y_desired = out.tau, out.y[0], out.y_dot[0], out.y_desired[0]
        d.V, d.Vdot, d.bound, d.delta = r.V, r.Vdot, r.bound, r.delta
        d.qp_status, d.qp_solve_us = r.status, r.solve_time_s * 1e6
        if not r.success:
            d.qp_failed, d.fallback = 1.0, 1.0
            u = self._pd_stance(q, v, d)
            if force_per_u is not None:          # the term at the torque applied
                force = force + force_per_u @ saturate(u, self.u_max)
            return self._command(u, force=force, socket=socket)
        d.qp_solved = 1.0
        if force_per_u is not None:              # the term at the QP's torque
            force = force + force_per_u @ r.u
        return self._command(r.u, r.J_h.T @ r.lam, force, socket)

    def _no_estimate(self, context) -> bool:
        """The estimator holds no residual of this domain yet (an unconnected count
        port: the first tick of a domain only)."""
        return self.count_port.HasValue(context) and self.count_port.Eval(context)[0] < 1

    def _swing(self, context, q, v, d) -> Command:
        tau, tau_dot = self.phase_port.Eval(context)
        g = self.gait_pns
        y, y_dot, ydd_d = swing_outputs(q[self._q_idx], v[self._v_idx], g.curves, tau, tau_dot)
        d.tau, d.y, d.y_dot = tau, y[0], y_dot[0]
        d.y_desired = q[self._q_idx][0] - y[0]
        if self.config.swing == "pd":
            return self._command(pd_torque(y, y_dot, self.config.swing_pd_kp,
                                           self.config.swing_pd_kd))
        if self.config.swing == "impedance":
            return self._command(self._impedance(q, v, d))
        force = self._force(context, q, v, self.config.swing_force)
        base_acc = (self.base_acceleration_port.Eval(context)
                    if self.base_acceleration_port is not None else None)
        if self.swing_qp is not None:
            return self._swing_qp(q, v, y, y_dot, ydd_d, force, d, base_acc)
        qdd = ydd_d - self.config.swing_kp * y - self.config.swing_kd * y_dot
        if base_acc is not None:
            return self._command(swing_torque_given_base(self.model, q, v, self._v_idx, qdd,
                                                         self._base_v_idx, base_acc))
        u = swing_feedback_linearization(self.model, q, v, self._v_idx, qdd, force)
        return self._command(u, force=force)

    def _swing_qp(self, q, v, y, y_dot, ydd_d, force, d, base_acc=None) -> Command:
        """The swing ID-CLF-QP (``swing_clf_qp``); a tick it does not solve falls back to
        the swing PD law and is counted."""
        r = self.swing_qp.solve(q, v, y, y_dot, ydd_d, force, base_acc)
        d.V, d.Vdot, d.bound, d.delta = r.V, r.Vdot, r.bound, r.delta
        d.qp_status, d.qp_solve_us = r.status, r.solve_time_s * 1e6
        if not r.success:
            d.qp_failed, d.fallback = 1.0, 1.0
            return self._command(pd_torque(y, y_dot, self.config.swing_pd_kp,
                                           self.config.swing_pd_kd), force=force)
        d.qp_solved = 1.0
        return self._command(r.u, force=force)

    # --- the clinic's impedance FSM (control.impedance) -----------------------
    def _impedance_fsm(self, t: float, domain: int, old, memory, q, v) -> None:
        """The FSM's tick on the knee encoder, its velocity and the foot switch
        (the domain: loaded in ps); writes the phase into ``memory``."""
        was = None if old.previous_domain < 0 else int(old.previous_domain) == PS
        memory.impedance_phase, memory.impedance_entered_s = next_phase(
            int(old.impedance_phase), float(old.impedance_entered_s), t, domain == PS, was,
            float(q[self._q_idx][0]), float(v[self._v_idx][0]), self.impedance.transitions)

    def _impedance(self, q, v, d) -> np.ndarray:
        """τ = −k (θ − θ_e) − b θ̇ with the current phase's (k, b, θ_e)."""
        params = self.impedance.phase(Phase(int(d.impedance_phase)))
        return np.array([impedance_torque(params, float(q[self._q_idx][0]),
                                          float(v[self._v_idx][0]))])
