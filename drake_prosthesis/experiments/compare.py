"""``drake-prosthesis compare``: the controller variants side by side (paper §IV).

Runs each stance law of a scenario, then writes a table of their summaries,
the paper's claims as measured numbers with pass/fail, and the figures. With
``workers`` > 1 the variants run in parallel, one per process of a Dask
``LocalCluster`` (as ``sweep`` runs its studies); each run is deterministic, so the
files are the same as one after another (only the wall-clock fields differ).

the paper's claims as measured numbers with pass/fail, and the figures.

The estimated-force claims are made for each estimated-force variant: the
paper's id-clf-qp-fest, the beyond-paper id-clf-qp-fest-ri (the human's
inertia reflected at the socket) and, with ``rate_hz``, id-clf-qp-fest run
at that rate ("the paper's condition": a high enough frequency, §III-B;
``rate-analysis`` says which).

The torque-similarity claim (C3, "very similar inputs", Fig. 5) is measured
against two exact-force references: id-clf-qp-ff, as the paper defines it
(F_f of eq. 3 under the full-order feedback-linearizing torque), and
id-clf-qp-ffx (the exact F_f consistent with the QP's own torque).

paper-hardware also runs id-clf-qp-fest-ri at each estimator length N of
``N_TABLE`` (eq. 12's average; the scenario's own N is its main run) and
writes the N table.
"""

from __future__ import annotations

import dataclasses as dc
import math
import sys
from pathlib import Path

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_json, write_npz, write_text
from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.sim.metrics import stance_slices
from drake_prosthesis.sim.scenarios import ScenarioConfig, load_scenario
from drake_prosthesis.sim.simulation import SimulationResult, simulate

#: Beyond the paper: the other force sources (issue 16), the generalized-momentum
#: observer (light and reflected model) and the socket load cell (as read, and made
#: consistent with the QP's torque through the human's reflected inertia: -lc-x).
FORCE_SOURCE_VARIANTS = ("id-clf-qp-mo", "id-clf-qp-mo-ri", "id-clf-qp-lc", "id-clf-qp-lc-x")
#: Beyond the paper: the clinic's finite-state impedance controller (issue 16), the
#: baseline every model-based result stands beside.
CLINICAL_VARIANTS = ("impedance",)
VARIANTS = {"paper-sim": ("pd", "id-clf-qp", "id-clf-qp-ff", "id-clf-qp-fest",
                          "id-clf-qp-fest-ri", "id-clf-qp-ffx", *FORCE_SOURCE_VARIANTS,
                          *CLINICAL_VARIANTS),
            "paper-hardware": ("pd", "id-clf-qp", "id-clf-qp-fest", "id-clf-qp-fest-ri",
                               *FORCE_SOURCE_VARIANTS, *CLINICAL_VARIANTS)}
#: The estimated-force variants the claims are made for.
ESTIMATED = ("id-clf-qp-fest", "id-clf-qp-fest-ri", *FORCE_SOURCE_VARIANTS)
#: The name of id-clf-qp-fest run at ``rate_hz`` (the paper's condition).
PAPER_CONDITION = "id-clf-qp-fest@{rate:g}Hz"
#: The exact-force references of the torque-similarity claim (C3): F_f under the
#: feedback-linearizing torque (the paper's -ff), and consistent with the QP's own.
TORQUE_REFERENCES = ("id-clf-qp-ff", "id-clf-qp-ffx")
#: The mid-stance phases of C3's second set of numbers: without the first ticks of a
#: stance (the estimated-force laws' PD tick and first estimates) and its last ones.
MID_STANCE = (0.02, 0.98)
#: The estimator lengths N (eq. 12) of the N table, the variant they are run for, and
#: the name of each run (the scenario's own N is its main run of that variant).
N_TABLE = {"paper-hardware": (1, 5, 10, 20)}
N_TABLE_VARIANT = "id-clf-qp-fest-ri"
N_VARIANT = N_TABLE_VARIANT + "@N={n}"
N_TABLE_KEYS = ("steps_completed", "fell", "rms_stance_knee_deg", "force_estimate_nrmse",
                "force_estimate_nrmse_same_tick", "clf_condition_met_fraction",
                "clf_closed_loop_met_fraction", "torque_limit_violations", "qp_failures")
TABLE_KEYS = ("human_timing", "steps_completed", "fell", "rms_stance_knee_deg", "torque_effort",
              "clf_condition_met_fraction", "relaxation_max", "qp_failures",
              "qp_solve_us_median", "torque_limit_violations", "force_estimate_nrmse",
              "force_estimate_nrmse_same_tick",
              "clf_closed_loop_met_fraction", "stance_recovery_fraction_max", "real_time_factor")


@dc.dataclass
class Claim:
    text: str
    value: float | None
    #: None: the run gave the claim nothing to test (printed N/A, not counted).
    passed: bool | None
    #: Further measured numbers, printed after the value.
    detail: str = ""


@dc.dataclass(frozen=True)
class TorqueSimilarity:
    """One run's stance knee torque against a reference run's at the same phase τ."""

    rms_nm: float          # RMS of the difference
    relative: float        # rms_nm / RMS of the reference's torque
    correlation: float     # Pearson's r of the two torque series
    samples: int           # the reference's stance ticks compared
    stances: int           # the stances compared (the j-th of each run)


def _stance_torques(result: SimulationResult) -> list[tuple[np.ndarray, np.ndarray]]:
    """(τ, u_knee) of each stance of a run, τ strictly increasing (the duplicate
    first tick of a run dropped)."""
    diag, u = result.logs["diagnostics"], result.logs["u_s"][:, 0]
    tau = diagnostic(diag, "tau")
    stances = []
    for s in stance_slices(diag):
        t, x = tau[s], u[s]
        keep = np.concatenate([[True], np.diff(t) > 0])
        stances.append((t[keep], x[keep]))
    return stances


def stance_torque_similarity(a: SimulationResult, b: SimulationResult,
                             tau_window: tuple[float, float] = (-math.inf, math.inf)
                             ) -> TorqueSimilarity:
    """``b``'s stance torque against ``a``'s (the reference) at the same phase τ:
    the j-th stance of each run, ``b``'s torque interpolated at ``a``'s ticks' τ
    (inside both stances' range and ``tau_window``), pooled over the stances both
    walked ("very similar inputs", C3; the paper's Fig. 4a plots u against τ).
    Phase, not time: two walks that track equally well drift apart in time (their
    stances last a little differently), and tick by tick they soon compare
    different parts of the gait."""
    ref, other = [], []
    pairs = list(zip(_stance_torques(a), _stance_torques(b), strict=False))
    for (ta, ua), (tb, ub) in pairs:
        inside = ((ta >= max(tb[0], tau_window[0])) & (ta <= min(tb[-1], tau_window[1])))
        ref.append(ua[inside])
        other.append(np.interp(ta[inside], tb, ub))
    x = np.concatenate(ref) if ref else np.zeros(0)
    y = np.concatenate(other) if other else np.zeros(0)
    if len(x) < 2:
        return TorqueSimilarity(math.nan, math.nan, math.nan, len(x), len(pairs))
    rms = float(np.sqrt(np.mean((x - y) ** 2)))
    correlation = (float(np.corrcoef(x, y)[0, 1]) if x.std() > 0 and y.std() > 0
                   else math.nan)
    return TorqueSimilarity(rms, rms / float(np.sqrt(np.mean(x**2))), correlation, len(x),
                            len(pairs))


def estimated_variants(results: dict) -> list[str]:
    """The estimated-force variants among ``results``, in run order."""
    return [k for k in results if k in ESTIMATED or k.startswith("id-clf-qp-fest@")]


def _walked(x: dict, steps: int) -> bool:
    return x["steps_completed"] >= steps and not x["fell"]


def _qp_claims(name: str, x: dict, clf_fraction: float) -> list[Claim]:
    return [
        Claim(f"{name} clf_condition_met_fraction >= {clf_fraction:g}",
              x["clf_condition_met_fraction"],
              (x["clf_condition_met_fraction"] or 0) >= clf_fraction),
        Claim(f"{name} qp_failures == 0", x["qp_failures"], x["qp_failures"] == 0),
        Claim(f"{name} torque_limit_violations == 0", x["torque_limit_violations"],
              x["torque_limit_violations"] == 0),
    ]


def paper_sim_claims(results: dict[str, SimulationResult], steps: int) -> list[Claim]:
    """The paper's simulation claims (§IV), for -ff and each estimated-force variant."""
    s = {k: r.summary for k, r in results.items()}
    ff, blind = s["id-clf-qp-ff"], s["id-clf-qp"]
    claims = [Claim(f"id-clf-qp-ff walks {steps} steps", ff["steps_completed"],
                    _walked(ff, steps)),
              Claim("id-clf-qp-ff rms_stance_knee_deg <= 0.5", ff["rms_stance_knee_deg"],
                    ff["rms_stance_knee_deg"] <= 0.5),
              *_qp_claims("id-clf-qp-ff", ff, 0.95)]
    for name in estimated_variants(s):
        x = s[name]
        ratio = (blind["rms_stance_knee_deg"] / x["rms_stance_knee_deg"]
                 if x["rms_stance_knee_deg"] > 0 else math.inf)
        nrmse = x.get("force_estimate_nrmse")
        claims += [
            Claim(f"{name} walks {steps} steps", x["steps_completed"], _walked(x, steps)),
            Claim(f"{name} rms_stance_knee_deg <= 1.0", x["rms_stance_knee_deg"],
                  x["rms_stance_knee_deg"] <= 1.0),
            Claim(f"id-clf-qp tracks >= 5x worse than {name}, or falls", ratio,
                  blind["fell"] or ratio >= 5.0),
            *_torque_claims(results, name),
            Claim(f"{name} force_estimate_nrmse <= 0.05", nrmse, (nrmse or math.inf) <= 0.05),
            *_qp_claims(name, x, 0.95)]
    return claims


def _torque_claims(results: dict[str, SimulationResult], name: str) -> list[Claim]:
    """C3 against each exact-force reference run: relative RMS difference at equal τ
    <= 5 % (the value), with the RMS in Nm, the correlation and the same numbers
    mid-stance (``MID_STANCE``) in the detail."""
    claims = []
    for ref in TORQUE_REFERENCES:
        if ref not in results:
            continue
        c = stance_torque_similarity(results[ref], results[name])
        mid = stance_torque_similarity(results[ref], results[name], MID_STANCE)
        claims.append(Claim(
            f"stance torques of {ref.removeprefix('id-clf-qp')} and {name} differ <= 5% RMS",
            c.relative, c.relative <= 0.05,
            f"at equal τ over {c.stances} stances: rms {c.rms_nm:.3g} Nm, correlation "
            f"{c.correlation:.4f}; {MID_STANCE[0]:g} < τ < {MID_STANCE[1]:g}: "
            f"{mid.relative:.3g}, rms {mid.rms_nm:.3g} Nm, correlation {mid.correlation:.4f}"))
    return claims


def paper_hardware_claims(results: dict[str, SimulationResult], steps: int) -> list[Claim]:
    """The paper's experimental claims (§V), as in issue 5's "Must hold", for each
    estimated-force variant."""
    s = {k: r.summary for k, r in results.items()}
    claims = []
    for name in estimated_variants(s):
        x = s[name]
        rms = x["rms_stance_knee_deg"]
        claims.append(Claim(f"{name} walks {steps} steps", x["steps_completed"],
                            _walked(x, steps)))
        for other in ("pd", "id-clf-qp"):
            ratio = s[other]["rms_stance_knee_deg"] / rms if rms > 0 else math.inf
            claims.append(Claim(f"{name} tracks better than {other} (rms ratio)", ratio,
                                ratio > 1.0 and _walked(x, steps)))
        recovery = x.get("stance_recovery_fraction_max")
        off = x.get("stances_starting_off_trajectory", 0)
        claims += [
            Claim(f"{name} knee error < 1 deg within this fraction of every stance "
                  "that starts off the trajectory", recovery,
                  (None if recovery is None and not off and _walked(x, steps) else
                   recovery is not None and recovery < 1.0 and _walked(x, steps)),
                  "no stance started off the trajectory: nothing to recover"
                  if recovery is None and not off else ""),
            *_qp_claims(name, x, 0.9)]
    return claims


CLAIMS = {"paper-sim": paper_sim_claims, "paper-hardware": paper_hardware_claims}


def format_table(summaries: dict[str, dict], keys: tuple[str, ...] = TABLE_KEYS) -> str:
    names = list(summaries)
    width = max(len(k) for k in keys)
    lines = [f"{'':<{width}}  " + "  ".join(f"{n:>15}" for n in names)]
    for key in keys:
        cells = []
        for n in names:
            v = summaries[n].get(key)
            cells.append(f"{v:>15.4g}" if isinstance(v, float) else f"{v!s:>15}")
        lines.append(f"{key:<{width}}  " + "  ".join(cells))
    return "\n".join(lines)


def format_claims(claims: list[Claim]) -> str:
    lines = []
    for c in claims:
        value = f"{c.value:.4g}" if isinstance(c.value, float) else str(c.value)
        detail = f" ({c.detail})" if c.detail else ""
        mark = "N/A " if c.passed is None else "PASS" if c.passed else "FAIL"
        lines.append(f"[{mark}] {c.text}: {value}{detail}")
    return "\n".join(lines)


def is_n_variant(name: str) -> bool:
    """A run of the N table (not one of the compared variants)."""
    return name.startswith(N_VARIANT.split("{")[0])


def format_n_table(scenario: str, results: dict[str, SimulationResult], steps: int) -> str:
    """The N table: ``N_TABLE_VARIANT`` at each N of ``N_TABLE[scenario]`` (the
    scenario's own N read from its main run), a column per N."""
    own = load_scenario(scenario, controller=N_TABLE_VARIANT).prosthesis.estimator_n
    columns = {f"N = {n}": results[N_TABLE_VARIANT if n == own
                                   else N_VARIANT.format(n=n)].summary
               for n in N_TABLE[scenario]}
    return (f"estimator N table: {N_TABLE_VARIANT} on {scenario}, {steps} steps "
            f"(eq. 12: the average of N residuals)\n" + format_table(columns, N_TABLE_KEYS))


def compare_text(scenario: str, results: dict[str, SimulationResult],
                 claims: list[Claim], steps: int | None = None) -> str:
    """What ``compare`` prints and writes to compare.txt: the variants' table, the
    claims and (where the scenario has one) the N table of ``steps`` (None: the
    scenario's) steps."""
    summaries = {k: r.summary for k, r in results.items() if not is_n_variant(k)}
    text = format_table(summaries) + "\n\n" + format_claims(claims) + "\n"
    if scenario in N_TABLE:
        steps = steps if steps is not None else load_scenario(scenario).steps
        text += "\n" + format_n_table(scenario, results, steps) + "\n"
    return text


def variant_configs(scenario: str, steps: int | None, rate_hz: float | None = None,
                    command: str = "compare", estimator_ns: tuple[int, ...] = ()
                    ) -> dict[str, ScenarioConfig]:
    """The scenario's variants (``VARIANTS``), id-clf-qp-fest at ``rate_hz``, and
    ``N_TABLE_VARIANT`` at each estimator length of ``estimator_ns`` other than the
    scenario's own (``N_VARIANT``)."""
    if scenario not in VARIANTS:
        raise UserError(f"{command} knows scenarios {', '.join(VARIANTS)}, not '{scenario}'")
    runs = {name: load_scenario(scenario, controller=name, steps=steps)
            for name in VARIANTS[scenario]}
    if rate_hz is not None:
        config = load_scenario(scenario, controller="id-clf-qp-fest", steps=steps)
        config.prosthesis.rate_hz = rate_hz
        runs[PAPER_CONDITION.format(rate=rate_hz)] = config
    for n in estimator_ns:
        config = load_scenario(scenario, controller=N_TABLE_VARIANT, steps=steps)
        if n != config.prosthesis.estimator_n:
            config.prosthesis.estimator_n = n
            runs[N_VARIANT.format(n=n)] = config
    return runs


def run_variant(config: ScenarioConfig) -> SimulationResult:
    """One variant's run (a task on a Dask worker, or in this process)."""
    return simulate(config)


def simulate_variants(scenario: str, steps: int | None, workers: int = 1,
                      progress: bool = True, command: str = "compare",
                      rate_hz: float | None = None, estimator_ns: tuple[int, ...] = ()
                      ) -> dict[str, SimulationResult]:
    """Every variant of ``scenario`` (and the N-table runs of ``estimator_ns``), in
    ``variant_configs`` order: one after another (``workers`` = 1) or on a
    LocalCluster of ``workers`` processes."""
    from tqdm import tqdm

    if workers < 1:
        raise UserError(f"{command}: --workers must be at least 1, got {workers}")
    runs = variant_configs(scenario, steps, rate_hz, command, estimator_ns)
    bar = tqdm(total=len(runs), desc=f"{command} {scenario}", disable=not progress,
               file=sys.stderr)
    if workers == 1:
        results = {}
        for name, config in runs.items():
            results[name] = run_variant(config)
            bar.update()
        bar.close()
        return results
    from distributed import Client, LocalCluster, as_completed

    with LocalCluster(n_workers=min(workers, len(runs)), threads_per_worker=1,
                      processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        futures = {client.submit(run_variant, config, pure=False): name
                   for name, config in runs.items()}
        for _ in as_completed(futures):
            bar.update()
        bar.close()
        done = {futures[f]: f.result() for f in futures}
    return {name: done[name] for name in runs}


def run_compare(scenario: str, out_dir: Path, steps: int | None = None,
                progress: bool = True, workers: int = 1, rate_hz: float | None = None
                ) -> tuple[dict[str, SimulationResult], list[Claim]]:
    """Runs every variant of ``scenario`` (-fest at ``rate_hz``, the N table's runs
    where the scenario has one) on ``workers`` processes; writes table, claims, the
    N table, logs and figures."""
    # matplotlib (heavy) is loaded only when figures are drawn, not by the CLI parser.
    from drake_prosthesis.viz.figures import comparison_figures

    results = simulate_variants(scenario, steps, workers, progress, rate_hz=rate_hz,
                                estimator_ns=N_TABLE.get(scenario, ()))
    for name, result in results.items():
        write_npz(out_dir / f"{name}.npz", result.logs)
        write_json(out_dir / f"{name}.json", result.summary)
    claims = write_claims(scenario, results, out_dir, steps)
    comparison_figures({k: r for k, r in results.items() if not is_n_variant(k)}, out_dir)
    return results, claims


def write_claims(scenario: str, results: dict[str, SimulationResult], out_dir: Path,
                 steps: int | None = None) -> list[Claim]:
    """The claims of ``results`` (in ``variant_configs`` order), written with the
    table to compare.txt and compare.json (with each claim's C1-C7 row)."""
    from drake_prosthesis.experiments.paper_claims import claim_rows

    n_steps = steps if steps is not None else load_scenario(scenario).steps
    claims = CLAIMS[scenario](results, n_steps)
    summaries = {k: r.summary for k, r in results.items()}
    write_text(out_dir / "compare.txt", compare_text(scenario, results, claims, n_steps))
    write_json(out_dir / "compare.json", {
        "scenario": scenario, "summaries": summaries,
        "claims": [dc.asdict(c) for c in claims],
        "claim_rows": [dc.asdict(r) for r in claim_rows(scenario, claims)]})
    return claims
