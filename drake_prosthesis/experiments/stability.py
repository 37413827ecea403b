"""A Poincaré stability certificate of a closed-loop gait (beyond the paper).

On the section Σ of ``return_map`` (the start of a prosthesis stance; a stride
of two steps, the gait being asymmetric):

1. a run of ``steps_to_converge`` steps from the gait's orbit gives ξ₀;
2. Newton on P(ξ) − ξ = 0 from ξ₀, its Jacobian ∂P/∂ξ by central differences
   (P(ξ + h e_i) − P(ξ − h e_i)) / 2h, the step h in units of ``scales`` (rad,
   10 rad/s, 1000 N): a chord iteration on the first Jacobian; the Jacobian
   is taken again at ξ* if Newton moved ξ more than one step h;
3. the eigenvalues of ∂P/∂ξ(ξ*): the largest |λ| is the stride-to-stride
   contraction of the slowest perturbation, and ln ½ / ln |λ_max| strides
   (twice as many steps) halve it;
4. ``validate``: the real closed loop (clocks running, nothing restarted) from
   ξ* and from ξ* + δ v_max, 6 strides each; the deviation's component along
   the dominant mode (the left eigenvector w: wᴴΔ_k = λᵏ wᴴΔ₀ in the linear
   regime) gives the measured per-stride ratio, against |λ_max|.

The map is piecewise smooth only: a sampled controller's first tick after an
impact jumps by a period when the impact crosses a tick, and the integrator's
error control makes P rough at the level of its accuracy, so h is a secant
step large enough to average those (``docs/stability.md`` measures h, h/3).
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.experiments.return_map import Crossing, ReturnMap, WalkerFell
from drake_prosthesis.sim.scenarios import ScenarioConfig
from drake_prosthesis.sim.simulation import gait_initial_state


@dc.dataclass
class StabilityOptions:
    #: Steps of the run from the gait's orbit whose last section crossing starts Newton
    #: (even: the section is the start of a prosthesis stance).
    steps_to_converge: int = 10
    #: The central-difference step, in units of ``SectionCoordinates.scales``.
    step: float = 1e-2
    #: Newton iterations at most, and the scaled residual ‖P(ξ) − ξ‖ that ends them.
    newton_iterations: int = 4
    tolerance: float = 1e-3
    #: The controller's stance prior: a section coordinate ("state") or held ("held").
    prior: str = "state"
    #: Strides of the prediction check (0: none), and the perturbation's scaled size.
    validate_strides: int = 6
    validate_size: float = 5e-2

    def validate(self) -> None:
        if self.steps_to_converge < 2 or self.steps_to_converge % 2:
            raise UserError("--steps-to-converge must be an even number >= 2 (the section is "
                            f"the start of a prosthesis stance), not {self.steps_to_converge}")
        if not self.step > 0 or not self.validate_size > 0 or not self.tolerance > 0:
            raise UserError("--step, the validation size and the tolerance must be > 0")
        if self.newton_iterations < 0 or self.validate_strides < 0:
            raise UserError("--newton-iterations and --validate-strides must be >= 0")


@dc.dataclass
class Certificate:
    """What ``certify`` found (a JSON-able dict via ``as_dict``)."""

    labels: list[str]
    scales: np.ndarray
    xi0: np.ndarray
    xi_star: np.ndarray
    residual0: float
    residual: float
    newton_iterations: int
    jacobian: np.ndarray
    jacobian_at: str
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    stride_s: float
    step_s: tuple[float, float]
    converge_strides_s: list[float]
    evaluations: int
    wall_s: float
    validation: dict | None = None
    #: max |λ| of ∂P/∂ξ at ξ₀ (the run's crossing), beside the one at ξ*.
    lambda_max_at_xi0: float = float("nan")

    @property
    def lambda_max(self) -> float:
        return float(np.abs(self.eigenvalues).max())

    @property
    def dominant(self) -> int:
        return int(np.argmax(np.abs(self.eigenvalues)))

    def strides_to_halve(self) -> float:
        lam = self.lambda_max
        return math.log(0.5) / math.log(lam) if 0 < lam < 1 else math.inf

    def as_dict(self) -> dict:
        lam = self.eigenvalues
        return {
            "section": "start of prosthesis stance (post-impact); coordinates " +
                       ", ".join(self.labels),
            "labels": self.labels, "scales": self.scales.tolist(),
            "xi0": self.xi0.tolist(), "xi_star": self.xi_star.tolist(),
            "residual0_scaled": self.residual0, "residual_scaled": self.residual,
            "newton_iterations": self.newton_iterations, "jacobian_at": self.jacobian_at,
            "jacobian": self.jacobian.tolist(),
            "eigenvalues_re": lam.real.tolist(), "eigenvalues_im": lam.imag.tolist(),
            "lambda_max": self.lambda_max, "lambda_max_at_xi0": self.lambda_max_at_xi0,
            "strides_to_halve": self.strides_to_halve(),
            "steps_to_halve": 2 * self.strides_to_halve(),
            "stride_s": self.stride_s, "step_s": list(self.step_s),
            "converge_strides_s": self.converge_strides_s,
            "map_evaluations": self.evaluations, "wall_s": self.wall_s,
            "validation": self.validation,
        }


def scaled_residual(P, xi: np.ndarray, image: np.ndarray) -> float:
    return float(np.linalg.norm((image - xi) / P.coords.scales()))


def jacobian(P, xi: np.ndarray, step: float) -> np.ndarray:
    """∂P/∂ξ by central differences, the step ``step`` × ``scales`` per coordinate."""
    h = step * P.coords.scales()
    J = np.zeros((len(xi), len(xi)))
    for i in range(len(xi)):
        e = np.zeros(len(xi))
        e[i] = h[i]
        J[:, i] = (P(xi + e) - P(xi - e)) / (2 * h[i])
    return J


def newton_fixed_point(P, xi0: np.ndarray, image: np.ndarray, options: StabilityOptions,
                       log=print
                       ) -> tuple[np.ndarray, np.ndarray, float, int, np.ndarray, str, np.ndarray]:
    """Newton (a chord iteration on the Jacobian at ξ₀, damped: a step is halved
    until the residual falls) on P(ξ) − ξ = 0.

    ``P``: the map (a callable with ``coords.scales()``), ``image`` = P(ξ₀).
    Returns ξ*, P(ξ*), the scaled residual, the iterations, ∂P/∂ξ and where it
    was taken ("xi0", or "xi_star" when Newton moved ξ more than one step h),
    and ∂P/∂ξ(ξ₀).
    """
    J = J0 = jacobian(P, xi0, options.step)
    at = "xi0"
    xi, r, it = xi0.copy(), scaled_residual(P, xi0, image), 0
    A = J - np.eye(len(xi))
    while r > options.tolerance and it < options.newton_iterations:
        it += 1
        step = -np.linalg.solve(A, image - xi)
        for _ in range(4):  # damped: halve the step until the residual falls
            trial = xi + step
            trial_image = P(trial)
            trial_r = scaled_residual(P, trial, trial_image)
            log(f"  Newton {it}: residual {trial_r:.3g} (scaled), "
                f"step {np.linalg.norm(step / P.coords.scales()):.3g}")
            if trial_r < r:
                break
            step = step / 2
        if trial_r >= r:
            log("  Newton: no step lowers the residual; the best iterate is kept")
            break
        xi, image, r = trial, trial_image, trial_r
    moved = float(np.linalg.norm((xi - xi0) / P.coords.scales()))
    if moved > options.step:
        J = jacobian(P, xi, options.step)
        at = "xi_star"
    log(f"  fixed point moved {moved:.3g} (scaled) from xi0; Jacobian at {at}")
    return xi, image, r, it, J, at, J0


def converged_crossing(P: ReturnMap, steps: int) -> tuple[Crossing, list[float]]:
    """The run from the gait's orbit (as ``simulate`` starts it): its crossing of Σ
    after ``steps`` steps, and each stride's duration."""
    q, v, _ = gait_initial_state(P.plant, P.built.gait)
    P.start_state(q, v, None)
    crossings = P.advance_strides(steps // 2)
    times = [0.0] + [c.t for c in crossings]
    return crossings[-1], list(np.diff(times))


def certify(config: ScenarioConfig, options: StabilityOptions,
            log=print) -> Certificate:
    """Fixed point, Jacobian and eigenvalues of the scenario's stride map (module doc)."""
    options.validate()
    wall0 = time.perf_counter()
    P = ReturnMap(config, options.prior)
    start, strides = converged_crossing(P, options.steps_to_converge)
    P.held_prior = start.prior if options.prior == "held" else None
    xi0 = start.xi
    image = P(xi0)
    r0 = scaled_residual(P, xi0, image)
    log(f"  xi0 after {options.steps_to_converge} steps: residual {r0:.3g} (scaled); "
        f"strides {np.round(strides, 4).tolist()} s")
    xi, image, r, it, J, at, J0 = newton_fixed_point(P, xi0, image, options, log)
    lam, V = np.linalg.eig(J)
    order = np.argsort(-np.abs(lam))
    P(xi)  # the stride at ξ* once more, for its timing
    first = P.last_crossing
    step1 = first.t_mid
    cert = Certificate(P.coords.labels(), P.coords.scales(), xi0, xi, r0, r, it, J, at,
                       lam[order], V[:, order], first.t, (step1, first.t - step1), strides,
                       P.evaluations, 0.0)
    lam0 = np.linalg.eigvals(J0)
    cert.lambda_max_at_xi0 = float(np.abs(lam0).max())
    if options.validate_strides:
        cert.validation = validate(P, cert, options)
    cert.evaluations = P.evaluations
    cert.wall_s = time.perf_counter() - wall0
    return cert


def validate(P: ReturnMap, cert: Certificate, options: StabilityOptions) -> dict:
    """The prediction check: the closed loop from ξ* and from ξ* + δ v_max."""
    k = cert.dominant
    scales = P.coords.scales()
    v = cert.eigenvectors[:, k]
    direction = np.real(v) if np.linalg.norm(np.real(v)) > 1e-9 else np.imag(v)
    direction = direction / np.linalg.norm(direction / scales)
    w = np.linalg.inv(cert.eigenvectors)[k]  # the left eigenvector of λ_max (wᴴ v_j = δ_kj)
    runs = {}
    for name, xi in (("base", cert.xi_star),
                     ("perturbed", cert.xi_star + options.validate_size * direction)):
        P.start(xi)
        try:
            runs[name] = [xi] + [c.xi for c in P.advance_strides(options.validate_strides)]
        except WalkerFell as e:
            runs[name] = None
            fell = str(e)
    if runs["base"] is None or runs["perturbed"] is None:
        return {"fell": fell, "predicted_ratio": cert.lambda_max}
    deltas = [p - b for p, b in zip(runs["perturbed"], runs["base"], strict=True)]
    modal = np.array([abs(w @ d) for d in deltas])
    norms = np.array([np.linalg.norm(d / scales) for d in deltas])
    ratios = modal[1:] / modal[:-1]
    n = options.validate_strides
    measured = float((modal[-1] / modal[0]) ** (1.0 / n))
    slope = float(np.exp(np.polyfit(np.arange(n + 1), np.log(modal), 1)[0]))
    predicted = cert.lambda_max
    return {"strides": n, "size_scaled": options.validate_size,
            "predicted_ratio": predicted, "measured_ratio": measured,
            "measured_ratio_fit": slope, "per_stride_ratios": ratios.tolist(),
            "modal_deviation": modal.tolist(), "deviation_norm_scaled": norms.tolist(),
            "relative_error": abs(measured - predicted) / predicted,
            "within_20_percent": bool(abs(measured - predicted) <= 0.2 * predicted)}
