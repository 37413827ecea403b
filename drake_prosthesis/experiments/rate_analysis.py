"""Rate stability of the estimated-force QP, predicted before it runs.

Eq. 9 holds 𝓕 fixed over a tick and eq. 11 measures it from the last tick.
In the knee's scalar picture the QP commands u_k = u_des − 𝓕̂_k / (per unit
of its own authority a_m = ∂ÿ_knee/∂u_s of its subsystem model), and the
residual of tick j is r_j = ẍ̃_j / a_m − u_j, where ẍ̃_j is the knee output
acceleration the estimator sees. In the closed loop that acceleration is
affine in the torques of the current and earlier ticks,

    ẍ_k = Σ_j b_j u_{k−j} + (state terms),   b_0 = a_held + (a_react − a_held) w_0,
                                               b_j = (a_react − a_held) w_j,

with a_held the authority with the human's torque held, a_react with the
human reacting (continuously: the paper's feedback-linearizing human) and
w_j the fraction of tick k during which the human's torque responds to
u_{k−j} (its sample-and-hold and its neuromuscular delay). The sensors
smooth ẍ over ticks (ideal: tick k−1; encoder differences: half of ticks
k−1 and k−2), and eq. 12 averages N residuals. The torque error e_k = u_k −
u* then obeys the linear recursion

    e_k = Σ_m g_m e_{k−m},   g_m = (1/N) [m ≤ N] − (1/(N a_m)) Σ_{i+l+j=m} κ_l b_j,

the fixed-point iteration of time-delay-estimation control; its
contraction factor is the spectral radius of the companion matrix. With
one lag term only (continuous human, ideal sensors, N = 1) it is |1 − a_react
/ a_m|. ``contraction_factor`` computes it; ``authority_samples`` measures
a_m, a_held and a_react along a stance of the walk; ``predict`` turns the
factor into walk / fall: the iteration's time constant −T / ln r must be
shorter than the RES-CLF's own, ε (its error decays like e^(−t/ε)).
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from drake_prosthesis.control.human_controller import HumanController
from drake_prosthesis.control.reflected_inertia import ReflectedHumanModel, ReflectedInertiaConfig
from drake_prosthesis.gait.gait_file import DomainGait
from drake_prosthesis.gait.outputs import output_terms
from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.names import PS
from drake_prosthesis.models.params import load_model_params
from drake_prosthesis.plant.constraints import stack
from drake_prosthesis.plant.dynamics import solve_constrained, solve_kkt
from drake_prosthesis.plant.hybrid_plant import HumanProsthesisPlant
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.plant.subsystem import ProsthesisSubsystem, subsystem_state_from_full
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import ScenarioConfig
from drake_prosthesis.sim.simulation import simulate

#: The acceleration kernel κ of each velocity source over ticks k−1, k−2, …
SENSOR_KERNELS = {"ideal": (1.0,), "difference": (0.5, 0.5)}


@dc.dataclass
class AuthoritySample:
    """∂ÿ_knee/∂u_s (1/(kg m²)) at one stance state: the closed loop with the human
    reacting and with its torque held, and each subsystem model's."""

    tau: float
    react: float
    held: float
    model: dict[str, float]


def knee_output_accel(sub: PlanarModel, gait: DomainGait, q: np.ndarray, v: np.ndarray,
                      vdot: np.ndarray) -> float:
    """ÿ_knee = J_y q̈̄ + J̇_y q̄̇ at a subsystem state."""
    o = output_terms(sub, q, v, gait)
    return float((o.J @ vdot + o.Jdot_v)[0])


def closed_loop_authority(plant: HumanProsthesisPlant, human: HumanController,
                          sub: PlanarModel, gait: DomainGait, q: np.ndarray, v: np.ndarray
                          ) -> tuple[float, float]:
    """(a_react, a_held) of the full model at (q, v) in ps (both exact: q̈ is affine
    in the torques, and the human's law is affine in u_s)."""
    anchor = plant.model.point_position(q, plant.feet[PS])
    constraints = plant.constraints(PS, anchor)
    nu = len(plant.prosthesis_actuators)

    def accel(u_s: np.ndarray, u_r: np.ndarray) -> float:
        sol = solve_constrained(plant.model, constraints, q, v, plant.torque_vector(u_r, u_s))
        s = subsystem_state_from_full(plant.model, sub, q, v, sol.vdot)
        return knee_output_accel(sub, gait, s.q, s.v, s.vdot)

    u0, u1 = np.zeros(nu), np.eye(nu)[0]
    ur0, ur1 = (human.torque(q, v, u, PS)[0] for u in (u0, u1))
    a0 = accel(u0, ur0)
    return accel(u1, ur1) - a0, accel(u1, ur0) - a0


def model_authority(sub: ProsthesisSubsystem, gait: DomainGait, q: np.ndarray,
                    v: np.ndarray) -> float:
    """a_m: ∂ÿ_knee/∂u_s of the QP's model (eq. 4-5, 𝓕 held) at a subsystem state."""
    m = sub.model
    c = stack(m, sub.stance_constraints(), q, v)
    qdd, _ = solve_kkt(m.mass_matrix(q), c.J, m.B[:, 0], np.zeros(c.J.shape[0]))
    return float(output_terms(m, q, v, gait).J[0] @ qdd)


def human_lag_weights(period_s: float, human_rate_hz: float, delay_s: float,
                      samples: int = 400) -> np.ndarray:
    """w_j: the fraction of a controller tick [t_k, t_k + T) during which the human's
    torque responds to u_{k−j}.

    The human sees u_s at s(t) = t − delay, snapped down to its own update
    grid when held (``human_rate_hz`` > 0). A human update at a controller
    tick's instant reads the torque before that tick's update (Drake's
    simultaneous discrete updates), hence the small offset below the tick.
    """
    t = (np.arange(samples) + 0.5) / samples * period_s
    seen = t - delay_s
    if human_rate_hz > 0:
        h = 1.0 / human_rate_hz
        seen = np.floor(seen / h + 1e-9) * h - 1e-12
    lag = -np.floor(seen / period_s).astype(int)
    w = np.bincount(lag, minlength=lag.max() + 1).astype(float)
    return w / samples


def recursion_coefficients(a_model: float, a_react: float, a_held: float,
                           lag_weights: np.ndarray, sensor_kernel: tuple[float, ...],
                           n_average: int) -> np.ndarray:
    """g_1, g_2, …: e_k = Σ_m g_m e_{k−m} (module docstring)."""
    b = (a_react - a_held) * np.asarray(lag_weights, float)
    b[0] += a_held
    kappa = np.asarray(sensor_kernel, float)
    smoothed = np.convolve(kappa, b)               # Σ_{l+j=n} κ_l b_j
    size = n_average + len(smoothed)
    g = np.zeros(size + 1)
    for i in range(1, n_average + 1):
        g[i] += 1.0 / n_average
        g[i:i + len(smoothed)] -= smoothed / (n_average * a_model)
    return g[1:]


def contraction_factor(a_model: float, a_react: float, a_held: float,
                       lag_weights: np.ndarray, sensor_kernel: tuple[float, ...] = (1.0,),
                       n_average: int = 1) -> float:
    """Spectral radius of the tick-to-tick torque-error recursion."""
    g = recursion_coefficients(a_model, a_react, a_held, lag_weights, sensor_kernel,
                               n_average)
    g[np.abs(g) < 1e-12] = 0.0  # round-off: a root of 1e-17 is 0.02 at degree 10
    g = np.trim_zeros(g, "b")
    if len(g) == 0:
        return 0.0
    companion = np.zeros((len(g), len(g)))
    companion[0] = g
    companion[1:, :-1] = np.eye(len(g) - 1)
    return float(np.max(np.abs(np.linalg.eigvals(companion))))


def time_constant(factor: float, period_s: float) -> float:
    """−T / ln r: the error's e-folding time (∞ when r ≥ 1, 0 when r = 0)."""
    if factor >= 1.0:
        return math.inf
    if factor <= 0.0:
        return 0.0
    return -period_s / math.log(factor)


def predict(factor: float, period_s: float, epsilon: float) -> bool:
    """Walks when the torque iteration converges faster than the RES-CLF (time constant ε)."""
    return time_constant(factor, period_s) < epsilon


@dc.dataclass
class Timing:
    """What sets the lag structure: controller period, the human's rate and delay,
    the sensors' velocity kernel and eq. 12's N."""

    period_s: float
    human_rate_hz: float = 0.0
    human_delay_s: float = 0.0
    sensor_kernel: tuple[float, ...] = (1.0,)
    n_average: int = 1

    def describe(self) -> str:
        human = ("continuous" if self.human_rate_hz == 0
                 else f"held at {self.human_rate_hz:g} Hz")
        if self.human_delay_s > 0:
            human += f", {self.human_delay_s * 1e3:g} ms delay"
        return f"{1 / self.period_s:g} Hz, human {human}, N = {self.n_average}"


def sensor_kernel(config: ScenarioConfig) -> tuple[float, ...]:
    """The weights of ticks k−1, k−2 in the acceleration the estimator sees: a
    velocity that is a backward difference over T_d is the velocity T_d/2 ago,
    so its tick-to-tick difference spans [t_{k−1} − T_d/2, t_k − T_d/2]: (1 − r/2,
    r/2), r = T_d/T (the tick's own difference: r = 1; the drive's: T_d = 1/drive_rate)."""
    if config.prosthesis.sensors == "ideal":
        return SENSOR_KERNELS["ideal"]
    hardware = config.prosthesis.hardware
    if hardware.velocity != "drive":
        return SENSOR_KERNELS["difference"]
    r = 1.0 / (hardware.drive_rate_hz * config.prosthesis.period_s)
    return (1.0 - r / 2, r / 2)


def timing_of(config: ScenarioConfig) -> Timing:
    """The ``Timing`` of a scenario."""
    kernel = sensor_kernel(config)
    return Timing(config.prosthesis.period_s, config.human.rate_hz,
                  config.human.delay_samples / config.human.rate_hz
                  if config.human.rate_hz > 0 else 0.0,
                  kernel, config.prosthesis.estimator_n)


@dc.dataclass
class Prediction:
    """The contraction factor along the stance (its worst sample), its time
    constant and the walk / fall it predicts."""

    factor: float
    factor_median: float
    time_constant_s: float
    walks: bool


def predict_variant(samples: list[AuthoritySample], model: str, timing: Timing,
                    epsilon: float) -> Prediction:
    """The recursion's factor at each sample for the QP model ``model`` and ``timing``."""
    w = human_lag_weights(timing.period_s, timing.human_rate_hz, timing.human_delay_s)
    factors = [contraction_factor(s.model[model], s.react, s.held, w, timing.sensor_kernel,
                                  timing.n_average) for s in samples]
    worst = max(factors)
    tc = time_constant(worst, timing.period_s)
    return Prediction(worst, float(np.median(factors)), tc, tc < epsilon)


def stance_samples(logs: dict[str, np.ndarray], count: int, margin: int = 5) -> np.ndarray:
    """Indices of ``count`` logged states spread over the first full stance (ps)."""
    domain = np.round(logs["domain"][:, 0])
    ps = np.flatnonzero(domain == PS)
    breaks = np.flatnonzero(np.diff(ps) > 1)
    end = ps[breaks[0]] if len(breaks) else ps[-1]
    return np.linspace(ps[0] + margin, end - margin, count).astype(int)


def authority_samples(config: ScenarioConfig, count: int = 12,
                      reflected: dict[str, ReflectedInertiaConfig] | None = None
                      ) -> list[AuthoritySample]:
    """a_react, a_held and each variant's a_m at ``count`` states of a stance.

    The states come from an id-clf-qp-ff walk of ``config`` with a continuous
    human (the gait's orbit: the authorities are functions of the state; the
    timing enters only through ``Timing``). Models: ``fest`` (eq. 4, the
    prosthesis alone) and one reflected-inertia model per entry of
    ``reflected`` (default: ``fest-ri``, ``config.prosthesis.reflected_inertia``).
    """
    if reflected is None:
        reflected = {"fest-ri": config.prosthesis.reflected_inertia}
    run = dc.replace(config, controller="id-clf-qp-ff", steps=2,
                     human=dc.replace(config.human, rate_hz=0.0, delay_s=0.0),
                     prosthesis=dc.replace(config.prosthesis, stance="id-clf-qp-ff"))
    logs = simulate(run).logs
    built = build_diagram(run)
    plant, gait = built.plant, built.gait
    human = built.diagram.GetSubsystemByName("human_controller")
    params = load_model_params(config.params_file or None)
    sub_urdf = model_path(params, "prosthesis", config.model_config)
    full = PlanarModel(model_path(params, "human_prosthesis", config.model_config))
    models = {"fest": ProsthesisSubsystem(PlanarModel(sub_urdf))}
    for name, ri in reflected.items():
        models[name] = ProsthesisSubsystem(ReflectedHumanModel(sub_urdf, full, gait.domain("ps"),
                                                               ri))
    sub, g = PlanarModel(sub_urdf), gait.domain("ps").prosthesis_part()
    nq = plant.model.nq
    samples = []
    for i in stance_samples(logs, count):
        q, v = logs["x"][i, :nq], logs["x"][i, nq:]
        react, held = closed_loop_authority(plant, human, sub, g, q, v)
        s = subsystem_state_from_full(plant.model, sub, q, v)
        tau = output_terms(sub, s.q, s.v, g).tau
        samples.append(AuthoritySample(tau, react, held, {
            name: model_authority(m, g, s.q, s.v) for name, m in models.items()}))
    return samples


#: The grid of issue 14: controller rate × the human's timing × variant.
GRID_RATES_HZ = (200.0, 1000.0, 5000.0, 20000.0)
GRID_HUMANS = (("continuous", 0.0, 0.0), ("held at 1 kHz", 1000.0, 0.0),
               ("10 ms delay", 1000.0, 0.01))
GRID_VARIANTS = ("fest", "fest-ri")


@dc.dataclass
class TableRow:
    rate_hz: float
    human: str
    variant: str
    prediction: Prediction


def prediction_table(samples: list[AuthoritySample], config: ScenarioConfig,
                     rates_hz=GRID_RATES_HZ, humans=GRID_HUMANS, variants=GRID_VARIANTS
                     ) -> list[TableRow]:
    """The predicted factor and walk / fall of each grid cell, with ``config``'s
    sensors and N."""
    base = timing_of(config)
    rows = []
    for rate in rates_hz:
        for label, human_rate, delay in humans:
            timing = dc.replace(base, period_s=1.0 / rate, human_rate_hz=human_rate,
                                human_delay_s=delay)
            for variant in variants:
                rows.append(TableRow(rate, label, variant, predict_variant(
                    samples, variant, timing, config.prosthesis.epsilon)))
    return rows


def format_table(rows: list[TableRow], measured: dict | None = None) -> str:
    """A text table; ``measured`` maps (rate_hz, human, variant) to (walks, text)."""
    lines = [f"{'rate':>7} {'human':<15} {'variant':<8} {'factor':>8} {'median':>7} "
             f"{'t_c (ms)':>9} {'predicted':<9} measured"]
    agree = total = 0
    for r in rows:
        p = r.prediction
        tc = "inf" if math.isinf(p.time_constant_s) else f"{p.time_constant_s * 1e3:.1f}"
        line = (f"{r.rate_hz:>7g} {r.human:<15} {r.variant:<8} {p.factor:>8.3f} "
                f"{p.factor_median:>7.3f} {tc:>9} {'walk' if p.walks else 'fall':<9}")
        key = (r.rate_hz, r.human, r.variant)
        if measured and key in measured:
            walks, text = measured[key]
            agree, total = agree + (walks == p.walks), total + 1
            line += f" {'walk' if walks else 'fall'} ({text})"
        lines.append(line)
    if total:
        lines.append(f"agreement: {agree}/{total} = {agree / total:.0%}")
    return "\n".join(lines)


def best_scale(samples: list[AuthoritySample], scales: dict[str, float], timing: Timing,
               epsilon: float) -> tuple[float, Prediction]:
    """The scale s whose model (sampled under the name in ``scales``) has the
    smallest worst-case factor under ``timing``: the analysis, not a run, picks s."""
    best = min(scales, key=lambda name: predict_variant(samples, name, timing, epsilon).factor)
    return scales[best], predict_variant(samples, best, timing, epsilon)


#: A measured walk: all steps, and a stance knee that tracks (rms at most this).
WALK_RMS_DEG = 2.0
VARIANT_LAWS = {"fest": "id-clf-qp-fest", "fest-ri": "id-clf-qp-fest-ri"}


def grid_config(config: ScenarioConfig, rate_hz: float, human_rate_hz: float, delay_s: float,
                variant: str, steps: int) -> ScenarioConfig:
    """``config`` at one grid cell (the prosthesis's one rate ``rate_hz``)."""
    law = VARIANT_LAWS[variant]
    return dc.replace(
        config, controller=law, steps=steps,
        human=dc.replace(config.human, rate_hz=human_rate_hz, delay_s=delay_s),
        prosthesis=dc.replace(config.prosthesis, stance=law, rate_hz=rate_hz))


def measure_cell(config: ScenarioConfig) -> tuple[bool, str]:
    """Runs one cell: (walks, "steps, rms")."""
    s = simulate(config).summary
    rms = s.get("rms_stance_knee_deg", math.nan)
    walks = not s["fell"] and s["steps_completed"] >= config.steps and rms <= WALK_RMS_DEG
    return walks, f"{s['steps_completed']} steps, {rms:.2f} deg"


def measure_grid(config: ScenarioConfig, rows: list[TableRow], steps: int = 4) -> dict:
    """The measured outcome of each row's cell, keyed as ``format_table`` expects."""
    humans = {label: (rate, delay) for label, rate, delay in GRID_HUMANS}
    measured = {}
    for r in rows:
        human_rate, delay = humans[r.human]
        cell = grid_config(config, r.rate_hz, human_rate, delay, r.variant, steps)
        measured[(r.rate_hz, r.human, r.variant)] = measure_cell(cell)
    return measured
