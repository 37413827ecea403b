"""``drake-prosthesis compare``: the controller variants side by side (paper §IV).

Runs each stance law of a scenario, then writes a table of their summaries,
the paper's claims as measured numbers with pass/fail, and the figures.
"""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_json, write_npz, write_text
from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import SimulationResult, simulate

VARIANTS = {"paper-sim": ("pd", "id-clf-qp", "id-clf-qp-ff", "id-clf-qp-fest"),
            "paper-hardware": ("pd", "id-clf-qp", "id-clf-qp-fest")}
TABLE_KEYS = ("steps_completed", "fell", "rms_stance_knee_deg", "torque_effort",
              "clf_condition_met_fraction", "relaxation_max", "qp_failures",
              "qp_solve_us_median", "torque_limit_violations", "force_estimate_nrmse",
              "clf_closed_loop_met_fraction", "stance_recovery_fraction_max", "real_time_factor")


@dc.dataclass
class Claim:
    text: str
    value: float | None
    passed: bool


def stance_torque_difference(a: SimulationResult, b: SimulationResult) -> float:
    """RMS of the stance-torque difference of two runs over their common stance
    ticks, relative to the RMS of ``a``'s stance torque ("very similar inputs")."""
    ua, ub = a.logs["u_s"][:, 0], b.logs["u_s"][:, 0]
    da, db = (np.round(diagnostic(r.logs["diagnostics"], "domain")) for r in (a, b))
    n = min(len(ua), len(ub))
    both = (da[:n] == 0) & (db[:n] == 0)
    if not both.any():
        return math.nan
    diff = ua[:n][both] - ub[:n][both]
    return float(np.sqrt(np.mean(diff**2)) / np.sqrt(np.mean(ua[:n][both] ** 2)))


def paper_sim_claims(results: dict[str, SimulationResult], steps: int) -> list[Claim]:
    """The paper's simulation claims (§IV), as in the issue's "Must hold"."""
    s = {k: r.summary for k, r in results.items()}
    ff, fest, blind = s["id-clf-qp-ff"], s["id-clf-qp-fest"], s["id-clf-qp"]

    def walked(x):
        return x["steps_completed"] >= steps and not x["fell"]

    ratio = (blind["rms_stance_knee_deg"] / fest["rms_stance_knee_deg"]
             if fest["rms_stance_knee_deg"] > 0 else math.inf)
    diff = stance_torque_difference(results["id-clf-qp-ff"], results["id-clf-qp-fest"])
    claims = [
        Claim(f"id-clf-qp-ff walks {steps} steps", ff["steps_completed"], walked(ff)),
        Claim(f"id-clf-qp-fest walks {steps} steps", fest["steps_completed"], walked(fest)),
        Claim("id-clf-qp-ff rms_stance_knee_deg <= 0.5", ff["rms_stance_knee_deg"],
              ff["rms_stance_knee_deg"] <= 0.5),
        Claim("id-clf-qp-fest rms_stance_knee_deg <= 1.0", fest["rms_stance_knee_deg"],
              fest["rms_stance_knee_deg"] <= 1.0),
        Claim("id-clf-qp tracks >= 5x worse than -fest, or falls", ratio,
              blind["fell"] or ratio >= 5.0),
        Claim("stance torques of -ff and -fest differ <= 5% RMS", diff, diff <= 0.05),
        Claim("force_estimate_nrmse <= 0.05", fest.get("force_estimate_nrmse"),
              (fest.get("force_estimate_nrmse") or math.inf) <= 0.05),
    ]
    for name in ("id-clf-qp-ff", "id-clf-qp-fest"):
        x = s[name]
        claims += [
            Claim(f"{name} clf_condition_met_fraction >= 0.95",
                  x["clf_condition_met_fraction"], (x["clf_condition_met_fraction"] or 0) >= 0.95),
            Claim(f"{name} qp_failures == 0", x["qp_failures"], x["qp_failures"] == 0),
            Claim(f"{name} torque_limit_violations == 0", x["torque_limit_violations"],
                  x["torque_limit_violations"] == 0),
        ]
    return claims


def paper_hardware_claims(results: dict[str, SimulationResult], steps: int) -> list[Claim]:
    """The paper's experimental claims (§V), as in issue 5's "Must hold"."""
    s = {k: r.summary for k, r in results.items()}
    fest = s["id-clf-qp-fest"]
    rms = fest["rms_stance_knee_deg"]
    claims = [Claim(f"id-clf-qp-fest walks {steps} steps", fest["steps_completed"],
                    fest["steps_completed"] >= steps and not fest["fell"])]
    for other in ("pd", "id-clf-qp"):
        ratio = s[other]["rms_stance_knee_deg"] / rms if rms > 0 else math.inf
        claims.append(Claim(f"id-clf-qp-fest tracks better than {other} (rms ratio)", ratio,
                            ratio > 1.0))
    recovery = fest.get("stance_recovery_fraction_max")
    claims += [
        Claim("id-clf-qp-fest knee error < 1 deg within this fraction of every stance "
              "that starts off the trajectory", recovery,
              recovery is not None and recovery < 1.0 and fest["steps_completed"] >= steps),
        Claim("id-clf-qp-fest clf_condition_met_fraction >= 0.9",
              fest["clf_condition_met_fraction"], (fest["clf_condition_met_fraction"] or 0) >= 0.9),
        Claim("id-clf-qp-fest torque_limit_violations == 0", fest["torque_limit_violations"],
              fest["torque_limit_violations"] == 0),
        Claim("id-clf-qp-fest qp_failures == 0", fest["qp_failures"], fest["qp_failures"] == 0),
    ]
    return claims


CLAIMS = {"paper-sim": paper_sim_claims, "paper-hardware": paper_hardware_claims}


def format_table(summaries: dict[str, dict]) -> str:
    names = list(summaries)
    width = max(len(k) for k in TABLE_KEYS)
    lines = [f"{'':<{width}}  " + "  ".join(f"{n:>15}" for n in names)]
    for key in TABLE_KEYS:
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
        lines.append(f"[{'PASS' if c.passed else 'FAIL'}] {c.text}: {value}")
    return "\n".join(lines)


def run_compare(scenario: str, out_dir: Path, steps: int | None = None,
                progress: bool = True) -> tuple[dict[str, SimulationResult], list[Claim]]:
    """Runs every variant of ``scenario``; writes table, claims, logs and figures."""
    from tqdm import tqdm

    # matplotlib (heavy) is loaded only when figures are drawn, not by the CLI parser.
    from drake_prosthesis.viz.figures import comparison_figures

    if scenario not in VARIANTS:
        raise UserError(f"compare knows scenarios {', '.join(VARIANTS)}, not '{scenario}'")
    results = {}
    for name in tqdm(VARIANTS[scenario], desc=f"compare {scenario}", disable=not progress):
        config = load_scenario(scenario, controller=name, steps=steps)
        results[name] = simulate(config)
        write_npz(out_dir / f"{name}.npz", results[name].logs)
        write_json(out_dir / f"{name}.json", results[name].summary)
    n_steps = steps if steps is not None else load_scenario(scenario).steps
    claims = CLAIMS[scenario](results, n_steps)
    summaries = {k: r.summary for k, r in results.items()}
    text = format_table(summaries) + "\n\n" + format_claims(claims) + "\n"
    write_text(out_dir / "compare.txt", text)
    write_json(out_dir / "compare.json", {
        "scenario": scenario, "summaries": summaries,
        "claims": [dc.asdict(c) for c in claims]})
    comparison_figures(results, out_dir)
    return results, claims
