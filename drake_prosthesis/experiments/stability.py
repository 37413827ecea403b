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

#: ``StabilityOptions.jacobian``: how ∂P/∂ξ is estimated.
JACOBIANS = ("central", "forward", "regression", "real-loop")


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
    #: Broyden's secant update of the Newton Jacobian (False: a chord on ∂P/∂ξ(ξ₀)).
    broyden: bool = True
    #: Newton steps with the Jacobian taken again at the best iterate (0: none).
    polish: int = 2
    #: The controller's stance prior: a section coordinate ("state") or held ("held").
    prior: str = "state"
    #: Strides of the prediction check (0: none), and the perturbation's scaled size.
    validate_strides: int = 6
    validate_size: float = 5e-2
    #: Newton's trust radius: a step longer than this (scaled) is shortened to it.
    max_newton_step: float = math.inf
    #: How ∂P/∂ξ is estimated: "central" differences at ±``step``, or "regression":
    #: a least-squares affine fit over ``samples`` points at radius ``step`` (``jacobian``).
    jacobian: str = "central"
    #: The regression's samples (0: 3 per coordinate) and its random seed.
    samples: int = 0
    seed: int = 0
    #: With a cached first Jacobian and no Newton step: keep it (no new estimate; the
    #: check only, ``--check-only``).
    keep_cached_jacobian: bool = False
    #: ``jacobian="real-loop"``: strides each start is followed (``experiments.real_loop``).
    real_loop_strides: int = 4

    def validate(self) -> None:
        if self.steps_to_converge < 0 or self.steps_to_converge % 2:
            raise UserError("--steps-to-converge must be an even number >= 2 (the section is "
                            f"the start of a prosthesis stance; 0 with --start-from: no run), "
                            f"not {self.steps_to_converge}")
        if not self.step > 0 or self.validate_size == 0 or not self.tolerance > 0:
            raise UserError("--step and the tolerance must be > 0, the validation size not 0 "
                            "(negative: the other side of the fixed point)")
        if self.newton_iterations < 0 or self.validate_strides < 0:
            raise UserError("--newton-iterations and --validate-strides must be >= 0")
        if not self.max_newton_step > 0:
            raise UserError(f"--max-newton-step must be > 0, not {self.max_newton_step}")
        if self.jacobian not in JACOBIANS:
            raise UserError(f"--jacobian must be one of {', '.join(JACOBIANS)}, "
                            f"not '{self.jacobian}'")
        if self.real_loop_strides < 1:
            raise UserError(f"--real-loop-strides must be >= 1, not {self.real_loop_strides}")
        if self.samples < 0:
            raise UserError(f"--samples must be >= 0 (0: 3 per coordinate), not {self.samples}")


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
    #: Newton's residual history, the Jacobians' step noise, the polish's moves.
    newton: dict = dc.field(default_factory=dict)
    #: With ``prior="held"``: the prior every stride started with.
    held_prior: list | None = None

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
            "validation": self.validation, "newton": self.newton,
            "held_prior": self.held_prior,
        }


def scaled_residual(P, xi: np.ndarray, image: np.ndarray) -> float:
    return float(np.linalg.norm((image - xi) / P.coords.scales()))


def jacobian(P, xi: np.ndarray, step: float, image: np.ndarray | None = None,
             noise: list | None = None) -> np.ndarray:
    """∂P/∂ξ by central differences, the step ``step`` × ``scales`` per coordinate.

    With ``image`` = P(ξ) and a list ``noise``: appends the scaled size of the
    central difference's second-order term, max over columns of
    ‖(P(ξ + h e_i) + P(ξ − h e_i))/2 − P(ξ)‖ — what the linear model misses at
    the step h (the map's curvature and roughness there): the level below which a
    Newton residual cannot be told from the Jacobian's own error.
    """
    h = step * P.coords.scales()
    J = np.zeros((len(xi), len(xi)))
    worst = 0.0
    for i in range(len(xi)):
        e = np.zeros(len(xi))
        e[i] = h[i]
        plus, minus = P(xi + e), P(xi - e)
        J[:, i] = (plus - minus) / (2 * h[i])
        if image is not None:
            worst = max(worst, float(np.linalg.norm(((plus + minus) / 2 - image)
                                                    / P.coords.scales())))
    if noise is not None and image is not None:
        noise.append(worst)
    return J


def affine_fit(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, ...]:
    """Ordinary least squares Y ≈ a + X Jᵀ (rows: samples): (A, B, R, σ, se) with A =
    [1, X], B = [a; Jᵀ], R the residuals, σ the residual's standard deviation per output
    and se[i, j] the standard error of J[i, j]."""
    n = X.shape[1]
    A = np.hstack([np.ones((len(X), 1)), X])
    B, *_ = np.linalg.lstsq(A, Y, rcond=None)
    R = Y - A @ B
    sigma = np.sqrt((R**2).sum(axis=0) / max(len(X) - (n + 1), 1))
    se = np.outer(np.sqrt(np.diag(np.linalg.pinv(A.T @ A)))[1:], sigma).T
    return A, B, R, sigma, se

def regression_jacobian(P, xi: np.ndarray, radius: float, samples: int = 0, seed: int = 0,
                        image: np.ndarray | None = None, noise: list | None = None,
                        info: dict | None = None) -> np.ndarray:
    """∂P/∂ξ as the least-squares affine fit P(ξ + d) ≈ a + J d over a cloud of points
    at the scaled radius ``radius`` around ξ (and ξ itself, with ``image`` = P(ξ)).

    For a map that is only piecewise smooth — a sampled controller's ticks make P
    jump by up to ~0.05 (scaled) when an impact crosses a tick, ``docs/stability.md``
    — a central difference at a step near the jumps' spacing is a difference of two
    jumps; the fit averages them: with residual σ per coordinate over N samples at
    radius r in n coordinates, the error of an entry of J is about σ √n / (r √N),
    shrinking with r and N where a central difference's is σ / h at any N.

    The cloud: ``samples`` points (0: 3 per coordinate), antithetic pairs ±r u of
    random unit directions u (scaled units; the pairs cancel the map's quadratic
    term in J as a central difference does). A sample whose stride falls is left
    out (counted). ``noise`` (a list) receives the fit's rms residual (scaled):
    what the affine model misses over the cloud, the analogue of the central
    difference's step noise. ``info`` receives the fit's residual, the entries'
    standard errors, the fitted P(ξ), a bootstrap of |λ_max| over the samples, and
    the fixed point of the affine model.
    """
    scales = P.coords.scales()
    n = len(xi)
    count = samples or 3 * n
    if count < n + 2:
        raise UserError(f"--samples must exceed the coordinates + 1 ({n + 1}), not {count}")
    rng = np.random.default_rng(seed)
    dirs = []
    while len(dirs) < count:
        u = rng.normal(size=n)
        u /= np.linalg.norm(u)
        dirs.extend([u, -u])
    dirs = np.array(dirs[:count])
    X, Y, dropped = [], [], 0
    if image is not None:
        X.append(np.zeros(n))
        Y.append((image - xi) / scales)
    for u in dirs:
        d = radius * u * scales
        try:
            y = P(xi + d)
        except WalkerFell:
            dropped += 1
            continue
        X.append(d / scales)
        Y.append((y - xi) / scales)
    X, Y = np.array(X), np.array(Y)
    if len(X) < n + 2:
        raise WalkerFell(f"the regression Jacobian has {len(X)} samples that walked "
                         f"({dropped} fell), fewer than the {n + 2} it needs")
    A, B, R, sigma, se = affine_fit(X, Y)
    Js = B[1:].T
    J = np.diag(scales) @ Js @ np.diag(1 / scales)
    rms = float(np.sqrt((R**2).sum(axis=1).mean()))
    if noise is not None:
        noise.append(rms)
    if info is not None:
        boot = []
        for _ in range(200):
            idx = rng.integers(0, len(X), len(X))
            Bb, *_ = np.linalg.lstsq(A[idx], Y[idx], rcond=None)
            boot.append(float(np.abs(np.linalg.eigvals(Bb[1:].T)).max()))
        fitted = xi + B[0] * scales
        try:
            offset = np.linalg.solve(np.eye(n) - Js, B[0])
            affine_star = (xi + offset * scales).tolist()
            affine_offset = float(np.linalg.norm(offset))
        except np.linalg.LinAlgError:
            affine_star, affine_offset = None, math.inf
        info.update(
            method="regression", radius_scaled=radius, samples=int(count),
            samples_used=int(len(X)), samples_fell=int(dropped),
            fit_residual_rms_scaled=rms, fit_sigma_scaled=sigma.tolist(),
            signal_rms_scaled=float(np.sqrt(((X @ Js.T)**2).sum(axis=1).mean())),
            jacobian_se_scaled_max=float(se.max()),
            jacobian_se_scaled=se.tolist(),
            fitted_image=fitted.tolist(),
            fitted_residual_scaled=float(np.linalg.norm(B[0])),
            lambda_max_bootstrap_5_50_95=np.percentile(boot, [5, 50, 95]).tolist(),
            affine_fixed_point=affine_star, affine_fixed_point_offset_scaled=affine_offset)
    return J


def estimate_jacobian(P, xi: np.ndarray, options: StabilityOptions,
                      image: np.ndarray | None = None, noise: list | None = None,
                      info: dict | None = None) -> np.ndarray:
    """∂P/∂ξ(ξ) by ``options.jacobian`` ("central" or "regression")."""
    if options.jacobian == "regression":
        return regression_jacobian(P, xi, options.step, options.samples, options.seed,
                                   image, noise, info)
    if options.jacobian == "forward":
        return forward_jacobian(P, xi, options.step, image, noise)
    return jacobian(P, xi, options.step, image, noise)


def forward_jacobian(P, xi: np.ndarray, step: float, image: np.ndarray | None = None,
                     noise: list | None = None) -> np.ndarray:
    """∂P/∂ξ by forward differences (P(ξ + h e_i) − P(ξ)) / h: half the strides of a
    central difference, an error of the map's curvature × h (a continuation's
    tracking; a certificate's Jacobian is the central one). ``noise`` receives NaN
    (no second difference to measure it by)."""
    image = P(xi) if image is None else image
    h = step * P.coords.scales()
    J = np.zeros((len(xi), len(xi)))
    for i in range(len(xi)):
        e = np.zeros(len(xi))
        e[i] = h[i]
        J[:, i] = (P(xi + e) - image) / h[i]
    if noise is not None:
        noise.append(math.nan)
    return J


def broyden_update(J: np.ndarray, dxi: np.ndarray, dimage: np.ndarray,
                   scales: np.ndarray) -> np.ndarray:
    """Broyden's rank-one update of ∂P/∂ξ (in scaled units) so that J dξ = dP along
    the last Newton step (the secant condition); the rest of J unchanged."""
    s = dxi / scales
    y = dimage / scales
    Js = np.diag(1 / scales) @ J @ np.diag(scales)
    Js = Js + np.outer(y - Js @ s, s) / float(s @ s)
    return np.diag(scales) @ Js @ np.diag(1 / scales)


def newton_fixed_point(P, xi0: np.ndarray, image: np.ndarray, options: StabilityOptions,
                       log=print, info: dict | None = None,
                       initial_jacobian: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray, float, int, np.ndarray, str, np.ndarray]:
    """Newton on P(ξ) − ξ = 0 from ξ₀, damped (a step is halved until the residual
    falls), its Jacobian the central difference at ξ₀ updated by Broyden's rank-one
    secant after every evaluated step (``options.broyden``; else a chord on it).

    If Newton moved ξ more than one step h, ∂P/∂ξ is taken again at the best
    iterate, and up to ``options.polish`` more Newton steps are made with it
    (each kept only if it lowers the residual; the certificate's Jacobian is the
    one taken, at most the polish's steps from the reported ξ*).

    ``P``: the map (a callable with ``coords.scales()``), ``image`` = P(ξ₀).
    Returns ξ*, P(ξ*), the scaled residual, the iterations, ∂P/∂ξ and where it
    was taken ("xi0", or "xi_star"), and ∂P/∂ξ(ξ₀). ``info`` (a dict) receives
    the residual history, the Jacobians' step noise (``jacobian``) and the
    polish's moves.

    ``initial_jacobian``: ∂P/∂ξ(ξ₀) already known (a cached result's, or the last
    fixed point's in a continuation): Newton starts with it instead of estimating
    one. A step longer than ``options.max_newton_step`` (scaled) is shortened to it
    (a trust radius: near |λ| = 1 the linear model's step is ~1/(1 − λ) times the
    residual); a trial whose stride falls counts as a failed trial (halved).
    """
    scales = P.coords.scales()
    noise: list = []
    fit: dict = {}
    if initial_jacobian is not None:
        J = J0 = np.asarray(initial_jacobian, dtype=float)
    else:
        J = J0 = estimate_jacobian(P, xi0, options, image, noise, fit)
    at = "xi0"
    xi, r, it = xi0.copy(), scaled_residual(P, xi0, image), 0
    history = [r]

    def newton_steps(J, xi, image, r, iterations, update):
        done = 0
        while r > options.tolerance and done < iterations:
            done += 1
            radius = options.max_newton_step
            trial_r = math.inf
            for _ in range(4):  # damped: shrink the step until the residual falls
                # The step from the current model: after a failed trial Broyden's update
                # has corrected J along that trial (e.g. a slow eigenvalue estimated at
                # 1.005 where the secant says 0.95, which reversed the step), so the
                # step is recomputed with it inside half the failed step's length (a
                # chord, or a fall, gives the same direction halved).
                step = -np.linalg.solve(J - np.eye(len(xi)), image - xi)
                length = float(np.linalg.norm(step / scales))
                if length > radius:
                    step = step * (radius / length)
                    length = radius
                radius = length / 2
                trial = xi + step
                try:
                    trial_image = P(trial)
                except WalkerFell as e:
                    log(f"  Newton {len(history)}: step {length:.3g} fell ({e}); halved")
                    trial_r = math.inf
                    continue
                trial_r = scaled_residual(P, trial, trial_image)
                log(f"  Newton {len(history)}: residual {trial_r:.3g} (scaled), "
                    f"step {length:.3g}")
                if update:
                    J = broyden_update(J, trial - xi, trial_image - image, scales)
                if trial_r < r:
                    break
            if trial_r >= r:
                log("  Newton: no step lowers the residual; the best iterate is kept")
                break
            xi, image, r = trial, trial_image, trial_r
            history.append(r)
        return J, xi, image, r, done

    _, xi, image, r, it = newton_steps(J, xi, image, r, options.newton_iterations,
                                       options.broyden)
    moved = float(np.linalg.norm((xi - xi0) / scales))
    polish_moves = []
    if moved > options.step or (initial_jacobian is not None and not noise
                                and not options.keep_cached_jacobian):
        fit = {}
        J = estimate_jacobian(P, xi, options, image, noise, fit)
        at = "xi_star"
        if options.polish:
            before = xi.copy()
            _, xi, image, r, done = newton_steps(J, xi, image, r, options.polish, False)
            it += done
            polish_moves.append(float(np.linalg.norm((xi - before) / scales)))
    log(f"  fixed point moved {moved:.3g} (scaled) from xi0; Jacobian at {at}; "
        f"residual {r:.3g}; the Jacobian's step noise "
        f"{noise[-1] if noise else math.nan:.3g}")
    if info is not None:
        info.update(residual_history=history, jacobian_step_noise=noise,
                    polish_moved_scaled=polish_moves, jacobian_method=options.jacobian,
                    moved_scaled=moved)
        if fit:
            info["regression"] = fit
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
            log=print, start_from: np.ndarray | None = None,
            initial_jacobian: np.ndarray | None = None,
            return_map: ReturnMap | None = None) -> Certificate:
    """Fixed point, Jacobian and eigenvalues of the scenario's stride map (module doc).

    ``start_from``: a cached ξ* (a previous certificate's) to start Newton from
    instead of the run's crossing; the run from the orbit is still made (its
    strides and, with ``prior="held"``, the prior it holds) unless
    ``options.steps_to_converge`` is 0. ``initial_jacobian``: ∂P/∂ξ at
    ``start_from`` already known (``newton_fixed_point``). ``return_map``: the map
    to use (built from ``config`` if None).
    """
    options.validate()
    wall0 = time.perf_counter()
    P = return_map if return_map is not None else ReturnMap(config, options.prior)
    if options.steps_to_converge == 0:
        if start_from is None or options.prior == "held":
            raise UserError("--steps-to-converge 0 (no run from the orbit) needs --start-from "
                            "and a prior that is not held (the held prior is the run's)")
        start, strides = None, []
        xi0 = np.asarray(start_from, dtype=float)
        if np.size(xi0) != P.coords.size:
            raise UserError(f"the cached fixed point has {np.size(xi0)} coordinates, "
                            f"this section {P.coords.size}")
    else:
        start, strides = converged_crossing(P, options.steps_to_converge)
        P.held_prior = start.prior if options.prior == "held" else None
        xi0 = start.xi
    if start_from is not None:
        if np.shape(start_from) != np.shape(xi0):
            raise UserError(f"the cached fixed point has {np.size(start_from)} coordinates, "
                            f"this section {np.size(xi0)}")
        xi0 = np.asarray(start_from, dtype=float)
    if initial_jacobian is not None and np.shape(initial_jacobian) != (len(xi0), len(xi0)):
        raise UserError(f"the cached Jacobian is {np.shape(initial_jacobian)}, this section "
                        f"has {len(xi0)} coordinates")
    image = P(xi0)
    r0 = scaled_residual(P, xi0, image)
    log(f"  xi0 {'(cached)' if start_from is not None else ''} after "
        f"{options.steps_to_converge} steps: residual {r0:.3g} (scaled); "
        f"strides {np.round(strides, 4).tolist()} s")
    info: dict = {}
    cpu0 = time.process_time()
    xi, image, r, it, J, at, J0 = newton_fixed_point(P, xi0, image, options, log, info,
                                                     initial_jacobian)
    info["newton_and_jacobian_cpu_s"] = time.process_time() - cpu0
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
    cert.newton = info
    cert.held_prior = None if P.held_prior is None else np.asarray(P.held_prior).tolist()
    if options.validate_strides:
        cpu0 = time.process_time()
        cert.validation = validate(P, cert, options)
        cert.validation["cpu_s"] = time.process_time() - cpu0
    cert.evaluations = P.evaluations
    cert.wall_s = time.perf_counter() - wall0
    cert.newton["process_cpu_s"] = time.process_time()
    return cert


def _walk(P: ReturnMap, xi: np.ndarray, strides: int) -> tuple[list[np.ndarray], str | None]:
    """The real closed loop from ξ on Σ (nothing restarted after the start): the
    crossings it reaches, ξ first, within ``strides`` strides, and why it stopped
    early (None: it walked them all)."""
    P.start(xi)
    crossings = [np.asarray(xi, dtype=float)]
    for _ in range(strides):
        try:
            crossings.append(P.advance_strides(1)[0].xi)
        except WalkerFell as e:
            return crossings, str(e)
    return crossings, None


def validate(P: ReturnMap, cert: Certificate, options: StabilityOptions) -> dict:
    """The prediction check: the closed loop from ξ* and from ξ* + δ v_max.

    The deviation Δ_k = ξ_k(perturbed) − ξ_k(base) on the dominant left
    eigenvector, |wᴴΔ_k| = |λ_max|ᵏ |wᴴΔ₀| in the linear regime, over the strides
    both runs walk (a run that falls stops there: with |λ_max| > 1 the check is
    how fast the deviation grows before the fall). Also each run's own deviation
    from ξ*, |wᴴ(ξ_k − ξ*)|, and, with |λ_max| > 1, the strides the eigenvalue
    predicts for the base run to reach the deviation at which the perturbed run
    fell (both start on the same mode: the base one at its Newton residual).
    """
    k = cert.dominant
    scales = P.coords.scales()
    v = cert.eigenvectors[:, k]
    direction = np.real(v) if np.linalg.norm(np.real(v)) > 1e-9 else np.imag(v)
    direction = direction / np.linalg.norm(direction / scales)
    w = np.linalg.inv(cert.eigenvectors)[k]  # the left eigenvector of λ_max (wᴴ v_j = δ_kj)
    n = options.validate_strides
    base, base_fell = _walk(P, cert.xi_star, n)
    pert, pert_fell = _walk(P, cert.xi_star + options.validate_size * direction, n)
    common = min(len(base), len(pert))
    deltas = [pert[i] - base[i] for i in range(common)]
    modal = np.array([abs(w @ d) for d in deltas])
    norms = np.array([np.linalg.norm(d / scales) for d in deltas])
    own = {name: [float(abs(w @ (x - cert.xi_star))) for x in run]
           for name, run in (("base", base), ("perturbed", pert))}
    predicted = cert.lambda_max
    out = {"strides": n, "size_scaled": options.validate_size, "predicted_ratio": predicted,
           "base_strides_walked": len(base) - 1, "perturbed_strides_walked": len(pert) - 1,
           "base_fell": base_fell, "perturbed_fell": pert_fell,
           "modal_deviation": modal.tolist(), "deviation_norm_scaled": norms.tolist(),
           "modal_deviation_from_xi_star": own}
    if base_fell or pert_fell:
        out["fell"] = pert_fell or base_fell
    m = common - 1  # strides over which both walked
    if m < 1:
        return out
    ratios = modal[1:] / modal[:-1]
    measured = float((modal[-1] / modal[0]) ** (1.0 / m))
    slope = (float(np.exp(np.polyfit(np.arange(m + 1), np.log(modal), 1)[0])) if m >= 2
             else measured)
    out.update(measured_strides=m, measured_ratio=measured, measured_ratio_fit=slope,
               per_stride_ratios=ratios.tolist(),
               relative_error=abs(measured - predicted) / predicted,
               within_20_percent=bool(abs(measured - predicted) <= 0.2 * predicted))
    if predicted > 1 and pert_fell and own["base"][0] > 0:
        # The deviation along w at the perturbed run's last crossing before its fall,
        # and the strides |λ|ᵏ needs to take the base run's own deviation there.
        reach = own["perturbed"][-1]
        out["fall_deviation"] = reach
        out["predicted_base_strides_to_fall_deviation"] = float(
            math.log(reach / own["base"][0]) / math.log(predicted))
        out["orbit"] = drift_from_orbit(P, cert, w, reach, 2 * n)
    return out


def drift_from_orbit(P: ReturnMap, cert: Certificate, w: np.ndarray, reach: float,
                     strides: int) -> dict:
    """An unstable fixed point's prediction of the run ``simulate`` makes (from the
    gait's orbit, nothing restarted): its deviation from ξ* along the dominant
    mode, d_k = |wᴴ(ξ_k − ξ*)|, per stride until it falls; the measured growth
    per stride against |λ_max|, and the stride at which d_k reaches ``reach``
    (the deviation at which another run, the check's perturbed one, fell) as
    |λ_max| predicts it from d_1, against the stride the run falls in."""
    q, v, _ = gait_initial_state(P.plant, P.built.gait)
    P.start_state(q, v, None)
    crossings, fell = [], None
    for _ in range(strides):
        try:
            crossings.append(P.advance_strides(1)[0].xi)
        except WalkerFell as e:
            fell = str(e)
            break
    d = [float(abs(w @ (x - cert.xi_star))) for x in crossings]
    lam = cert.lambda_max
    out = {"modal_deviation_from_xi_star": d, "strides_walked": len(crossings),
           "fell": fell}
    if len(d) >= 2 and d[0] > 0:
        out["measured_ratio"] = float((d[-1] / d[0]) ** (1.0 / (len(d) - 1)))
        # stride index (1-based: crossing k is after k strides) where d reaches `reach`
        out["predicted_stride_at_fall_deviation"] = float(
            1 + math.log(reach / d[0]) / math.log(lam))
    return out
