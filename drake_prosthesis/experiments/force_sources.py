"""The force-source table: eq. 10-12, the momentum observer and the load cell (issue 16).

    drake-prosthesis force-sources [--scenario paper-hardware] [--steps 20] [--out DIR]

On paper-hardware (200 Hz, encoders, the human held at 1 kHz) with the
robustness table's encoder and IMU noise (``robustness.NOISE``, seed 1),
each force source drives its stance law:

* eq. 10-12 (``id-clf-qp-fest-ri``, the scenario's default) for N = 1, 5, 10, 20;
* the generalized-momentum observer (``id-clf-qp-mo-ri``, the same reflected
  model) for f_c = 5, 10, 20, 40 Hz;
* the socket load cell (``id-clf-qp-lc``) at three noise levels (``LOAD_CELL_LEVELS``);
* the same cell with its reading made consistent with the QP's torque through the
  human's reflected inertia (``id-clf-qp-lc-x``) at the same levels.

Per run: the force NRMSE of the physical joint-space force the source
reports (J̄_hᵀλ_h + J̄_fᵀF_f on the prosthesis, Fig. 4b) against the true one,
at the QP's tick (``force_estimate_nrmse``: the force the QP used against
the force while its torque acts) and at the instant the sample was taken
(``force_estimate_nrmse_same_tick``); the lag (``force_lag_ms``: the delay
that best aligns the estimate with the true force, beyond the sample's own
instant, to a fraction of a tick by a parabola through the best three);
steps walked; rms_stance_knee_deg.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import math
import sys
from pathlib import Path

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_json, write_text
from drake_prosthesis.control.prosthesis_controller import diagnostic

#: eq. 10-12's N, the observer's f_c (Hz).
ESTIMATOR_N = (1, 5, 10, 20)
OBSERVER_HZ = (5.0, 10.0, 20.0, 40.0)
#: Load-cell noise levels (``LoadCellConfig`` fields): the low and the high end of
#: the class modelled (``hardware.load_cell``), and a degraded cell five times the high end.
LOAD_CELL_LEVELS = {
    "low": {"noise_force_n": 0.5, "noise_moment_nm": 0.02, "bias_walk_force_n": 0.1,
            "bias_walk_moment_nm": 0.005},
    "high": {"noise_force_n": 2.0, "noise_moment_nm": 0.1, "bias_walk_force_n": 0.5,
             "bias_walk_moment_nm": 0.02},
    "degraded": {"noise_force_n": 10.0, "noise_moment_nm": 0.5, "bias_walk_force_n": 2.5,
                 "bias_walk_moment_nm": 0.1},
}
#: The lags tried (ticks).
MAX_LAG_TICKS = 12


@dc.dataclass
class Case:
    source: str
    setting: str
    controller: str
    overrides: dict


def cases() -> list[Case]:
    """Every row of the table, in order."""
    rows = [Case("eq. 10-12", f"N = {n}", "id-clf-qp-fest-ri", {"estimator_n": n})
            for n in ESTIMATOR_N]
    rows += [Case("momentum observer", f"f_c = {f:g} Hz", "id-clf-qp-mo-ri",
                  {"momentum_observer": {"cutoff_hz": f}}) for f in OBSERVER_HZ]
    rows += [Case("load cell", level, "id-clf-qp-lc", {"load_cell": fields})
             for level, fields in LOAD_CELL_LEVELS.items()]
    rows += [Case("load cell + Ĝ", level, "id-clf-qp-lc-x", {"load_cell": fields})
             for level, fields in LOAD_CELL_LEVELS.items()]
    return rows


def case_config(scenario: str, case: Case, steps: int, noise: bool = True):
    """The scenario for ``case``, with the robustness table's sensor noise."""
    from drake_prosthesis.common.config_io import validate_tree
    from drake_prosthesis.experiments.robustness import NOISE
    from drake_prosthesis.sim.scenarios import load_scenario

    config = load_scenario(scenario, controller=case.controller, steps=steps)
    p = config.prosthesis
    if noise and p.sensors == "hardware":
        p.hardware = dc.replace(p.hardware, seed=1, **NOISE)
    for key, value in case.overrides.items():
        if isinstance(value, dict):
            setattr(p, key, dc.replace(getattr(p, key), **value))
        else:
            setattr(p, key, value)
    validate_tree(config)
    return config


def _pair(logs: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The reported force, the true force, the stance ticks with an estimate, T."""
    diag = logs["diagnostics"]
    stance = np.round(diagnostic(diag, "domain")) == 0
    used = stance & (diagnostic(diag, "estimate_available") > 0)
    est = logs["Jh_T_lambda"] + logs.get("F_socket", logs["F_used"])
    t = logs["t_ticks"]
    period = float(np.median(np.diff(t))) if len(t) > 1 else math.nan
    return est, logs["force_truth.joint_space_force"], used, period


def force_lag_ms(logs: dict) -> float | None:
    """The delay (ms) that best aligns the reported force with the true force.

    Row k of a tick log holds the update made at t_k − T, so the row-k
    estimate and the row-(k − 1) true force are of one instant: lag 0. The
    lag is argmin_s NRMSE(est_k, true_{k−1−s}) over s ≥ 0 ticks (stance ticks
    with an estimate), refined by a parabola through the best and its neighbours.
    """
    est, true, used, period = _pair(logs)
    k = np.flatnonzero(used)
    errors = []
    for s in range(MAX_LAG_TICKS + 1):
        kk = k[k - 1 - s >= 0]
        if not len(kk):
            break
        errors.append(float(np.sqrt(np.mean((est[kk] - true[kk - 1 - s]) ** 2))))
    if not errors:
        return None
    i = int(np.argmin(errors))
    shift = float(i)
    if 0 < i < len(errors) - 1:
        a, b, c = errors[i - 1], errors[i], errors[i + 1]
        denom = a - 2 * b + c
        if denom > 0:
            shift += 0.5 * (a - c) / denom
    return shift * period * 1e3


def run_case(scenario: str, case: Case, steps: int) -> dict:
    """One row: the run's summary keys the table shows, and the lag."""
    from drake_prosthesis.sim.simulation import simulate

    result = simulate(case_config(scenario, case, steps))
    s = result.summary
    return {"source": case.source, "setting": case.setting, "controller": case.controller,
            "steps_completed": s["steps_completed"], "fell": s["fell"],
            "rms_stance_knee_deg": s.get("rms_stance_knee_deg"),
            "force_estimate_nrmse": s.get("force_estimate_nrmse"),
            "force_estimate_nrmse_same_tick": s.get("force_estimate_nrmse_same_tick"),
            "force_lag_ms": force_lag_ms(result.logs),
            "torque_limit_violations": s.get("torque_limit_violations"),
            "qp_failures": s.get("qp_failures")}


def _num(value, spec: str) -> str:
    return "-" if value is None or not math.isfinite(value) else format(value, spec)


def format_table(rows: list[dict], steps: int) -> str:
    head = (f"{'source':18} {'setting':15} {'controller':17} {'NRMSE@QP':>9} "
            f"{'NRMSE@t':>8} {'lag ms':>7} {'steps':>7} {'rms deg':>8}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['source']:18} {r['setting']:15} {r['controller']:17} "
                     f"{_num(r['force_estimate_nrmse'], '.3f'):>9} "
                     f"{_num(r['force_estimate_nrmse_same_tick'], '.3f'):>8} "
                     f"{_num(r['force_lag_ms'], '.1f'):>7} "
                     f"{r['steps_completed']:>4d}/{steps:<2d} "
                     f"{_num(r['rms_stance_knee_deg'], '.2f'):>8}")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper-hardware")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--rows", default=None,
                   help="comma-separated row numbers (1-based) to run (default: all)")
    p.add_argument("--out", type=Path, default=Path("out/force_sources"))
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    from tqdm import tqdm

    if args.steps < 1:
        raise UserError(f"--steps must be >= 1, got {args.steps}")
    if args.scenario != "paper-hardware":
        raise UserError(f"force-sources runs on paper-hardware, not '{args.scenario}'")
    all_cases = cases()
    chosen = all_cases
    if args.rows:
        try:
            chosen = [all_cases[int(i) - 1] for i in args.rows.split(",")]
        except (ValueError, IndexError):
            raise UserError(f"--rows must be numbers 1-{len(all_cases)}, got '{args.rows}'"
                            ) from None
    rows = [run_case(args.scenario, c, args.steps)
            for c in tqdm(chosen, desc="force sources", unit="run",
                          disable=args.no_progress, file=sys.stderr)]
    header = (f"force sources on {args.scenario} (200 Hz, encoders, encoder + IMU noise of "
              f"the robustness table, seed 1), {args.steps} steps")
    table = format_table(rows, args.steps)
    print(header)
    print(table)
    write_text(args.out / "force_sources.txt", f"{header}\n{table}\n")
    write_json(args.out / "force_sources.json", {"scenario": args.scenario,
                                                  "steps": args.steps, "rows": rows,
                                                  "load_cell_levels": LOAD_CELL_LEVELS})
    print(f"\nwrote {args.out}/ (force_sources.txt, force_sources.json)")
    return 0
