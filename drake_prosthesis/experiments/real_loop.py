"""The real closed loop's stride map: a restart on Σ that carries what the run carries
(beyond the paper; issue 17, the certificate of a sampled controller's gait).

``ReturnMap`` restarts every stride the way a run starts: every clock's first tick at
the strike, every held output, filter and memory fresh. The real loop does not: at a
crossing of Σ (the prosthesis foot's strike) the prosthesis's 200 Hz tick comes up to
5 ms later, the last swing tick's torque held until then, and the human's 1 kHz hold,
the drive's velocity memory, the encoders' last reading, the momentum observer's
state and the QP's warm start all come from the stride before. A **carried state** is
all of that, taken at a real-loop crossing:

* the root context's discrete and abstract state (every system's: the plant's hybrid
  state, the controllers' held outputs and tick memory, the sensors' samples, the
  drive's, the observer's), kept by cloning the context at the crossing;
* the crossing's absolute time t_c. Drake's periodic events fire at offset + k·period
  in absolute time (all of this diagram's at offset 0, periods 1 ms and 5 ms), so a
  restart whose context time is t_c puts each clock's next tick where the run has it,
  φ = (−t_c mod T) after the strike, for the 200 Hz and the 1 kHz clocks alike; the
  times the systems store in their state (a sample's time, the observer's last tick)
  stay consistent with it, and the noise draws of a tick (a function of (seed, k))
  are the run's;
* the QP's warm start, solver memory outside the context
  (``IDCLFQP.solver_memory``);
* the stance sole's position (the plant's state is relative to it on Σ: ``lift`` puts
  the sole at the origin; the restart translates it back, so that nothing that reads
  the base's absolute x sees a jump).

``restart`` sets the plant to ξ (lifted on Σ, translated) with a carried state and
no initialization events (they would re-sample the human's 1 kHz hold and cold-start
the QP at the crossing, which the run does not), the context's time 1 ns before t_c:
a tick due at the strike itself is pending in the run's Simulator (timed events are
handled at the start of the next step, after the impact ended the last), and on
paper-hardware most strikes fall exactly on the 1 kHz grid. From a crossing's own
(q, q̇) and carried state the next crossing is the run's within the real loop's own
roughness (paper-sim 1e-7, paper-hardware 0.004-0.07 scaled: there a QP difference at
OSQP's tolerance moves a strike by a tick; ``tests/test_real_loop.py``, and
``docs/stability.md`` for the table). With ``phase_shift`` the restart's time is moved
by that much (the clocks' phase against the strike shifted): the test measures that it
matters. ``keep="controller"`` carries only the plant's hybrid state, the tick phase
and the prosthesis controller's held state (every other system fresh, as a run starts
it): a perturbed start's sensor and drive memories would otherwise be histories of
positions it does not have.

``real_loop_jacobian`` regresses ξ_{k+1} on ξ_k over real-loop strides: many starts
around the fixed point (ξ* + r u, the carried state of a converged crossing), each
followed for several strides with nothing restarted, so that the tick phase and the
held torques are free as in the run; the pairs (ξ_k, ξ_{k+1}) of all of them fit
ξ_{k+1} ≈ a + J (ξ_k − ξ̄). The fit's residual, the entries' standard errors and a
bootstrap of |λ_max| (resampling whole runs, since a run's pairs are not
independent) say how well the real loop's linearization is known.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np
from pydrake.systems.analysis import InitializeParams, ResetIntegratorFromFlags

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.experiments.return_map import Crossing, ReturnMap, WalkerFell
from drake_prosthesis.experiments.stability import affine_fit
from drake_prosthesis.models.names import PS


@dc.dataclass
class CarriedState:
    """What the real loop carries across Σ besides ξ, at one crossing (module doc)."""

    context: object
    t: float
    sole: np.ndarray
    solver_memory: tuple | None
    xi: np.ndarray

    def phase(self, period_s: float) -> float:
        """The time from the strike to a clock's next tick (0: a tick at the strike)."""
        if not period_s > 0:
            return 0.0
        phase = float((-self.t) % period_s)
        return 0.0 if phase > period_s - 1e-9 else phase   # on the grid to rounding


def _qp(P: ReturnMap):
    controller = P.built.controller
    qp = getattr(controller, "qp", None)
    return qp if qp is not None and hasattr(qp, "solver_memory") else None


def carried_state(P: ReturnMap, crossing: Crossing) -> CarriedState:
    """The carried state of the crossing the map's context is at now (right after
    ``advance_strides`` returned it)."""
    root = P.simulator.get_context()
    if abs(root.get_time() - crossing.t) > 1e-12:
        raise ValueError("carried_state: the context is not at this crossing")
    sole = P.plant.model.point_position(crossing.q, P.coords.stance_sole)
    qp = _qp(P)
    return CarriedState(root.Clone(), crossing.t, np.asarray(sole, float).copy(),
                        None if qp is None else qp.solver_memory(), crossing.xi.copy())


#: The restart's time before the crossing's: a tick due at the strike itself is pending
#: in the run's Simulator (timed events are handled at the start of the next step,
#: after the impact ended the last one), not in its context; a context at t_c would
#: skip it (Drake's next periodic time is strictly later), one at t_c − ε fires it.
PENDING_EPSILON_S = 1e-9


#: ``restart(keep=...)``: "all" the carried state, or "controller": the plant's hybrid
#: state, the tick phase and the prosthesis controller's held state (its torque, tick
#: memory, prior), every other system fresh as a run starts it — the sensors', drive's,
#: observer's and human's memories are histories of measured positions, which a
#: perturbed ξ would contradict (a drive velocity of δq / 1 ms at its first tick).
KEEP = ("all", "controller")
CONTROLLER_KEEPS = ("plant", "prosthesis_controller")


def _leaves(system) -> list:
    from pydrake.systems.framework import LeafSystem

    out = []
    for s in system.GetSystems():
        out.extend([s] if isinstance(s, LeafSystem) else _leaves(s))
    return out


def _freshen(P: ReturnMap, context, keep_names: tuple[str, ...]) -> None:
    """Every leaf system's state but those named ``keep_names`` set to its default."""
    default = getattr(P, "_default_context", None)
    if default is None:
        default = P._default_context = P.built.diagram.CreateDefaultContext()
    for s in _leaves(P.built.diagram):
        if s.get_name() in keep_names:
            continue
        a, b = s.GetMyMutableContextFromRoot(context), s.GetMyContextFromRoot(default)
        for i in range(b.num_discrete_state_groups()):
            a.SetDiscreteState(i, b.get_discrete_state(i).get_value())
        for i in range(b.num_abstract_states()):
            a.get_mutable_abstract_state(i).SetFrom(b.get_abstract_state(i))


def restart(P: ReturnMap, xi: np.ndarray, carried: CarriedState,
            phase_shift: float = 0.0, exact_state: tuple | None = None,
            epsilon: float = PENDING_EPSILON_S, keep: str = "all") -> None:
    """The map's simulator at ξ on Σ with the carried state (module doc); the next
    ``advance_strides`` runs the real loop on from there. ``exact_state``: (q, q̇)
    instead of ξ lifted (a diagnostic: the lift's own error)."""
    if exact_state is not None:
        q, v = (np.asarray(a, float).copy() for a in exact_state)
    else:
        q, v = P.coords.lift(xi)
        m = P.plant.model
        q[m.q_index("base_x")] += carried.sole[0]
        q[m.q_index("base_z")] += carried.sole[1]
    if keep not in KEEP:
        raise UserError(f"restart keep must be one of {', '.join(KEEP)}, not '{keep}'")
    context = carried.context.Clone()
    if keep == "controller":
        _freshen(P, context, CONTROLLER_KEEPS)
    context.SetTime(carried.t + phase_shift - epsilon)
    plant_context = P.plant.GetMyMutableContextFromRoot(context)
    if int(P.plant.hybrid(plant_context).domain) != PS:
        raise ValueError("restart: the carried state is not on Σ (domain ps)")
    plant_context.SetContinuousState(np.concatenate([q, v]))
    P.simulator.reset_context(context)
    root = P.simulator.get_mutable_context()
    cfg = P.config.integrator
    ResetIntegratorFromFlags(P.simulator, "runge_kutta3", cfg.max_step_s)
    integrator = P.simulator.get_mutable_integrator()
    integrator.set_target_accuracy(cfg.accuracy)
    root.SetAccuracy(cfg.accuracy)
    qp = _qp(P)
    P.simulator.Initialize(InitializeParams(suppress_initialization_events=True))
    if qp is not None and carried.solver_memory is not None:
        qp.set_solver_memory(carried.solver_memory)


def walk_carried(P: ReturnMap, xi: np.ndarray, carried: CarriedState, strides: int,
                 keep_carried: bool = False, keep: str = "all"
                 ) -> tuple[list[Crossing], list[CarriedState], str | None]:
    """The real loop from ξ with a carried state (``restart``'s ``keep``), ``strides``
    strides: its crossings, their carried states (with ``keep_carried``) and why it
    stopped early (None)."""
    restart(P, xi, carried, keep=keep)
    crossings, states = [], []
    for _ in range(strides):
        try:
            c = P.advance_strides(1)[0]
        except WalkerFell as e:
            return crossings, states, str(e)
        crossings.append(c)
        if keep_carried:
            states.append(carried_state(P, c))
    return crossings, states, None


def restart_error(P: ReturnMap, strides: int, warmup_strides: int, log=print) -> dict:
    """The restart's error against the real loop (module doc): the run from the gait's
    orbit, ``warmup_strides`` then ``strides`` strides; at each of the latter's
    crossings k the next crossing k+1 of the run against (a) ``ReturnMap``'s restart
    P(ξ_k) (every clock's first tick at the strike, everything fresh) and (b) the
    restart with the crossing's carried state. Scaled (``coords.scales``) max-norm and
    2-norm of each difference (and ``*_plant_norm``: of the plant's coordinates alone,
    without a carried stance prior), the stride time's difference, the tick phase φ_k."""
    from drake_prosthesis.sim.simulation import gait_initial_state

    cpu0 = time.process_time()
    q, v, _ = gait_initial_state(P.plant, P.built.gait)
    P.start_state(q, v, None)
    if warmup_strides:
        P.advance_strides(warmup_strides)
    run, states = [], []
    for _ in range(strides + 1):
        c = P.advance_strides(1)[0]
        run.append(c)
        states.append(carried_state(P, c))
    scales = P.coords.scales()
    period = P.config.prosthesis.period_s
    rows = []
    for k in range(strides):
        c0, c1, s0 = run[k], run[k + 1], states[k]
        row = {"stride": warmup_strides + k + 1, "phase_ms": 1e3 * s0.phase(period),
               "run_stride_s": c1.t - c0.t}
        P._memo.clear()
        try:
            image = P(c0.xi)
            d = (image - c1.xi) / scales
            row.update(plain_max=float(np.abs(d).max()), plain_norm=float(np.linalg.norm(d)),
                       plain_plant_norm=float(np.linalg.norm(P.coords.split(d)[0])),
                       plain_dt_ms=1e3 * (P.last_crossing.t - (c1.t - c0.t)))
        except WalkerFell as e:
            row["plain_fell"] = str(e)
        P.start_state(c0.q, c0.v, c0.prior)
        try:
            c = P.advance_strides(1)[0]
            d = (c.xi - c1.xi) / scales
            row.update(plain_exact_norm=float(np.linalg.norm(d)),
                       plain_exact_plant_norm=float(np.linalg.norm(P.coords.split(d)[0])),
                       plain_exact_dt_ms=1e3 * (c.t - (c1.t - c0.t)))
        except WalkerFell as e:
            row["plain_exact_fell"] = str(e)
        for name, kw in (("carried", {}), ("carried_exact", {"exact_state": (c0.q, c0.v)}),
                         ("controller", {"keep": "controller"}),
                         ("controller_exact", {"keep": "controller",
                                               "exact_state": (c0.q, c0.v)})):
            restart(P, c0.xi, s0, **kw)
            try:
                c = P.advance_strides(1)[0]
            except WalkerFell as e:
                row[f"{name}_fell"] = str(e)
                continue
            d = (c.xi - c1.xi) / scales
            row.update({f"{name}_max": float(np.abs(d).max()),
                        f"{name}_norm": float(np.linalg.norm(d)),
                        f"{name}_plant_norm": float(np.linalg.norm(P.coords.split(d)[0])),
                        f"{name}_dt_ms": 1e3 * (c.t - c1.t),
                        f"{name}_dt_mid_ms": 1e3 * (c.t_mid - c1.t_mid)})
        log(f"  stride {row['stride']}: phase {row['phase_ms']:.3f} ms; plain restart "
            f"{row.get('plain_norm', math.nan):.3g} (max {row.get('plain_max', math.nan):.3g}, "
            f"dt {row.get('plain_dt_ms', math.nan):.3g} ms); carried "
            f"{row.get('carried_norm', math.nan):.3g} (max "
            f"{row.get('carried_max', math.nan):.3g}, dt {row.get('carried_dt_ms', math.nan):.3g}"
            f" ms); carried, exact state {row.get('carried_exact_norm', math.nan):.3g}; plain, "
            f"exact state {row.get('plain_exact_norm', math.nan):.3g}; controller's only "
            f"{row.get('controller_norm', math.nan):.3g} (exact state "
            f"{row.get('controller_exact_norm', math.nan):.3g})")
        rows.append(row)
    return {"strides": rows, "warmup_strides": warmup_strides,
            "run_xi": [c.xi.tolist() for c in run], "cpu_s": time.process_time() - cpu0}


def fit_affine(X: np.ndarray, Y: np.ndarray, groups: np.ndarray, scales: np.ndarray,
               rng: np.random.Generator, boot: int = 400) -> dict:
    """The least-squares fit Y ≈ a + X Jᵀ in scaled units (rows: the pairs (ξ_k, ξ_{k+1})
    minus a reference, divided by ``scales``), the residual, the entries' standard errors
    (ordinary least squares) and a bootstrap of |λ_max| resampling whole ``groups``
    (a run's pairs share its start and phases; they are resampled together)."""
    n = X.shape[1]
    if len(X) < n + 2:
        raise WalkerFell(f"the real-loop regression has {len(X)} pairs, fewer than the "
                         f"{n + 2} it needs")
    A, B, R, sigma, se = affine_fit(X, Y)
    Js = B[1:].T
    J = np.diag(scales) @ Js @ np.diag(1 / scales)
    lam = np.linalg.eigvals(Js)
    ids = np.unique(groups)
    lams = []
    for _ in range(boot):
        pick = rng.choice(ids, len(ids))
        rows = np.concatenate([np.flatnonzero(groups == g) for g in pick])
        if len(rows) < n + 2:
            continue
        Bb, *_ = np.linalg.lstsq(A[rows], Y[rows], rcond=None)
        lams.append(float(np.abs(np.linalg.eigvals(Bb[1:].T)).max()))
    try:
        offset = np.linalg.solve(np.eye(n) - Js, B[0])
    except np.linalg.LinAlgError:
        offset = np.full(n, math.nan)
    return {"J": J, "J_scaled": Js, "a_scaled": B[0], "eigenvalues": lam,
            "lambda_max": float(np.abs(lam).max()),
            "residual_rms_scaled": float(np.sqrt((R**2).sum(axis=1).mean())),
            "signal_rms_scaled": float(np.sqrt((((X - X.mean(0)) @ Js.T)**2)
                                               .sum(axis=1).mean())),
            "sigma_scaled": sigma, "se_scaled": se, "se_scaled_max": float(se.max()),
            "bootstrap": np.array(lams), "fixed_point_offset_scaled": offset,
            "pairs": len(X), "groups": len(ids)}


def real_loop_jacobian(walk, xi_star: np.ndarray, scales: np.ndarray, radius: float,
                       starts: int, strides: int, seed: int = 0, log=print) -> dict:
    """∂P/∂ξ of the real loop by regression over real-loop strides (module doc).

    ``walk(x0, strides)`` -> (the crossings' ξ after each stride, why it stopped early or
    None): the real loop from x0 with a converged crossing's carried state, nothing
    restarted after the start (``walk_carried``). ``starts`` runs from ξ* + r u (u
    random unit directions in scaled units, antithetic pairs), each followed ``strides``
    strides; every pair of consecutive crossings (ξ_k, ξ_{k+1}) is a row of the fit
    ξ_{k+1} − ξ* ≈ a + J (ξ_k − ξ*) (scaled). A run that falls keeps the pairs it
    walked. Returns the fit (``fit_affine``), its affine fixed point, the bootstrap's
    5/50/95 % of |λ_max|, and every run's crossings.
    """
    n = len(xi_star)
    rng = np.random.default_rng(seed)
    dirs = []
    while len(dirs) < starts:
        u = rng.normal(size=n)
        u /= np.linalg.norm(u)
        dirs.extend([u, -u])
    X, Y, groups, runs, fell = [], [], [], [], 0
    cpu0 = time.process_time()
    for g, u in enumerate(dirs[:starts]):
        x0 = xi_star + radius * u * scales
        crossings, why = walk(x0, strides)
        chain = [x0] + [np.asarray(c, float) for c in crossings]
        runs.append({"start": x0.tolist(), "crossings": [c.tolist() for c in chain[1:]],
                     "fell": why})
        fell += why is not None
        for k in range(len(chain) - 1):
            X.append((chain[k] - xi_star) / scales)
            Y.append((chain[k + 1] - xi_star) / scales)
            groups.append(g)
        dev = [float(np.linalg.norm((x - xi_star) / scales)) for x in chain]
        log(f"  start {g + 1}/{starts}: deviation {np.round(dev, 3).tolist()}"
            + (f"; fell ({why})" if why else ""))
    if len(X) < n + 2:
        raise WalkerFell(f"the real-loop regression walked {len(X)} pairs ({fell} of "
                         f"{starts} starts fell), fewer than the {n + 2} it needs")
    fit = fit_affine(np.array(X), np.array(Y), np.array(groups), scales, rng)
    fixed = xi_star + fit["fixed_point_offset_scaled"] * scales
    pct = (np.percentile(fit["bootstrap"], [5, 50, 95]).tolist() if len(fit["bootstrap"])
           else [math.nan] * 3)
    return {"fit": fit, "affine_fixed_point": fixed, "bootstrap_5_50_95": pct,
            "starts": starts, "strides": strides, "radius_scaled": radius,
            "starts_fell": fell, "runs": runs, "cpu_s": time.process_time() - cpu0}


def carried_walk(P: ReturnMap, carried: CarriedState, keep: str = "controller"):
    """``real_loop_jacobian``'s walk on the closed loop: ``walk_carried`` from x0."""
    def walk(x0, strides):
        crossings, _, why = walk_carried(P, x0, carried, strides, keep=keep)
        return [c.xi for c in crossings], why
    return walk


def check_restart_args(strides: int, warmup: int) -> None:
    if strides < 1 or warmup < 0:
        raise UserError(f"--restart-check needs strides >= 1 and warm-up >= 0, not "
                        f"{strides}, {warmup}")


def validate_carried(P: ReturnMap, reference: np.ndarray, carried: CarriedState,
                     eigenvalues: np.ndarray, eigenvectors: np.ndarray, size: float,
                     strides: int) -> dict:
    """The prediction check on the real loop (``stability.validate``'s, nothing
    restarted after the start): from the reference crossing with its own carried
    state (the run itself, continued) and from reference + δ v_max with the same
    carried state, ``strides`` strides each; the deviation along the dominant left
    eigenvector per stride against |λ_max|."""
    scales = P.coords.scales()
    k = int(np.argmax(np.abs(eigenvalues)))
    v = eigenvectors[:, k]
    direction = np.real(v) if np.linalg.norm(np.real(v)) > 1e-9 else np.imag(v)
    direction = direction / np.linalg.norm(direction / scales)
    w = np.linalg.inv(eigenvectors)[k]
    runs = {}
    for name, x0 in (("base", reference), ("perturbed", reference + size * direction)):
        crossings, _, fell = walk_carried(P, x0, carried, strides, keep="controller")
        runs[name] = ([np.asarray(x0, float)] + [c.xi for c in crossings], fell)
    (base, base_fell), (pert, pert_fell) = runs["base"], runs["perturbed"]
    common = min(len(base), len(pert))
    deltas = [pert[i] - base[i] for i in range(common)]
    modal = np.array([abs(w @ d) for d in deltas])
    predicted = float(np.abs(eigenvalues).max())
    out = {"strides": strides, "size_scaled": size, "predicted_ratio": predicted,
           "base_strides_walked": len(base) - 1, "perturbed_strides_walked": len(pert) - 1,
           "base_fell": base_fell, "perturbed_fell": pert_fell,
           "modal_deviation": modal.tolist(),
           "deviation_norm_scaled": [float(np.linalg.norm(d / scales)) for d in deltas],
           "base_drift_scaled": [float(np.linalg.norm((x - reference) / scales))
                                 for x in base]}
    if base_fell or pert_fell:
        out["fell"] = pert_fell or base_fell
    m = common - 1
    if m < 1 or modal[0] == 0:
        return out
    measured = float((modal[-1] / modal[0]) ** (1.0 / m))
    slope = (float(np.exp(np.polyfit(np.arange(m + 1), np.log(modal), 1)[0])) if m >= 2
             else measured)
    out.update(measured_strides=m, measured_ratio=measured, measured_ratio_fit=slope,
               per_stride_ratios=(modal[1:] / modal[:-1]).tolist(),
               relative_error=abs(measured - predicted) / predicted,
               within_20_percent=bool(abs(measured - predicted) <= 0.2 * predicted))
    return out


def certify_real_loop(config, options, log=print) -> dict:
    """The real loop's certificate (module doc): the run from the gait's orbit,
    ``options.steps_to_converge`` steps, gives the reference crossing ξ_ref and its
    carried state; ``real_loop_jacobian`` at radius ``options.step`` over
    ``options.samples`` starts of ``options.real_loop_strides`` strides; its
    eigenvalues, the bootstrap's 95 % bound, and ``validate_carried``. A JSON-able
    dict in the shape of ``Certificate.as_dict`` (the table reads it), plus
    ``real_loop``."""
    from drake_prosthesis.experiments.stability import converged_crossing

    if options.steps_to_converge < 2:
        raise UserError("--jacobian real-loop needs --steps-to-converge >= 2 (the run "
                        "whose last crossing is the reference)")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    P = ReturnMap(config, "held")
    start, strides = converged_crossing(P, options.steps_to_converge)
    carried = carried_state(P, start)
    xi_ref = start.xi.copy()
    log(f"  reference: the crossing after {options.steps_to_converge} steps, strides "
        f"{np.round(strides, 4).tolist()} s, tick phase "
        f"{1e3 * carried.phase(config.prosthesis.period_s):.3f} ms")
    starts = options.samples or 3 * P.coords.size
    result = real_loop_jacobian(carried_walk(P, carried), xi_ref, P.coords.scales(),
                                options.step, starts, options.real_loop_strides,
                                options.seed, log)
    fit = result["fit"]
    lam, V = np.linalg.eig(fit["J"])
    order = np.argsort(-np.abs(lam))
    lam, V = lam[order], V[:, order]
    lo, mid, hi = result["bootstrap_5_50_95"]
    log(f"  real-loop regression: {fit['pairs']} pairs from {starts} starts "
        f"({result['starts_fell']} fell); residual {fit['residual_rms_scaled']:.3g} against "
        f"a linear signal {fit['signal_rms_scaled']:.3g} (scaled); |lambda| "
        f"{np.round(np.abs(lam[:3]), 3).tolist()}; bootstrap 5-50-95 % "
        f"{lo:.3f}, {mid:.3f}, {hi:.3f}")
    validation = None
    if options.validate_strides:
        validation = validate_carried(P, xi_ref, carried, lam, V, options.validate_size,
                                      options.validate_strides)
    stride = strides[-1] if strides else math.nan
    lam_max = float(np.abs(lam).max())
    halve = math.log(0.5) / math.log(lam_max) if 0 < lam_max < 1 else math.inf
    real = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in fit.items()
            if k not in ("J",)}
    real["eigenvalues"] = None
    real.update(bootstrap_5_50_95=result["bootstrap_5_50_95"],
                certified_95=bool(hi < 1.0), starts=starts,
                strides_per_start=options.real_loop_strides,
                radius_scaled=options.step, starts_fell=result["starts_fell"],
                affine_fixed_point=result["affine_fixed_point"].tolist(),
                runs=result["runs"], reference_phase_ms=1e3 * carried.phase(
                    config.prosthesis.period_s), cpu_s=result["cpu_s"])
    return {"labels": P.coords.labels(), "scales": P.coords.scales().tolist(),
            "section": "start of prosthesis stance (post-impact), the real loop's crossings "
                       "(tick phase and held state carried)",
            "xi0": xi_ref.tolist(), "xi_star": result["affine_fixed_point"].tolist(),
            "residual0_scaled": float(np.linalg.norm(fit["a_scaled"])),
            "residual_scaled": float(np.linalg.norm(fit["fixed_point_offset_scaled"])),
            "newton_iterations": 0, "jacobian_at": "xi0 (real loop)",
            "jacobian": fit["J"].tolist(),
            "eigenvalues_re": lam.real.tolist(), "eigenvalues_im": lam.imag.tolist(),
            "lambda_max": lam_max, "strides_to_halve": halve, "steps_to_halve": 2 * halve,
            "stride_s": stride, "step_s": [start.t_mid - (start.t - stride),
                                           start.t - start.t_mid],
            "converge_strides_s": strides, "map_evaluations": P.evaluations,
            "wall_s": time.perf_counter() - wall0, "cpu_s": time.process_time() - cpu0,
            "validation": validation,
            "newton": {"jacobian_method": "real-loop",
                       "jacobian_step_noise": [fit["residual_rms_scaled"]]},
            "held_prior": None, "real_loop": real}
