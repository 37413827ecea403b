"""Single runs behind docs/force_sources.md's session-4 tables (issue 16).

    python -m tools.force_source_probe lc-x --form lumped --steps 20 --cell low [--noise]
        [--velocity difference] [--drive-cutoff 150]
    python -m tools.force_source_probe source --kind mo --setting 20 --velocity difference
        --steps 6 [--noise]

``lc-x``: one ``id-clf-qp-lc-x`` run on paper-hardware; ``--cell`` is a level of
``force_sources.LOAD_CELL_LEVELS``, ``nonoise`` (the class cell without noise or drift),
``ideal`` (20 kHz behind a 20 kHz low-pass, no noise), ``vlow`` (0.1 N, 0.004 Nm) or
``rated150`` (the low level with the old ±2.5 kN / ±150 Nm range); ``--noise`` adds the
robustness table's encoder and IMU noise. ``source``: eq. 10-12 (``--kind eq12``, N) or the
momentum observer (``mo``, f_c) with -fest-ri's / -mo-ri's model, printing NRMSE@QP, @t, the
split between each stance's first ticks (the ≤ 8th stance tick) and the rest, and the
``stale_floor``: the NRMSE@QP of the exact force at the sample's instant (row k − 1 against
row k of the true force).
"""

import argparse
import dataclasses as dc
import json

import numpy as np

from drake_prosthesis.control.prosthesis_controller import diagnostic
from drake_prosthesis.experiments.force_sources import (
    LOAD_CELL_LEVELS,
    Case,
    case_config,
    force_lag_ms,
)
from drake_prosthesis.sim.simulation import simulate

QUIET = {"noise_force_n": 0.0, "noise_moment_nm": 0.0, "bias_walk_force_n": 0.0,
         "bias_walk_moment_nm": 0.0}
CELLS = {**LOAD_CELL_LEVELS, "nonoise": QUIET,
         "ideal": {**QUIET, "rate_hz": 20000.0, "bandwidth_hz": 20000.0},
         "vlow": {"noise_force_n": 0.1, "noise_moment_nm": 0.004, "bias_walk_force_n": 0.02,
                  "bias_walk_moment_nm": 0.001},
         "rated150": {**LOAD_CELL_LEVELS["low"], "range_force_n": 2500.0,
                      "range_moment_nm": 150.0}}
KEYS = ("steps_completed", "fell", "fall_message", "rms_stance_knee_deg",
        "force_estimate_nrmse", "force_estimate_nrmse_same_tick", "torque_limit_violations",
        "qp_failures")


def _hardware(cfg, args) -> None:
    fields = {}
    if args.velocity:
        fields["velocity"] = args.velocity
    if args.drive_cutoff:
        fields["drive_cutoff_hz"] = args.drive_cutoff
    if fields:
        cfg.prosthesis.hardware = dc.replace(cfg.prosthesis.hardware, **fields)


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a ** 2)))


def _split(logs: dict) -> dict:
    """NRMSE@QP of each stance's first ticks and of the rest; the stale floor."""
    d = logs["diagnostics"]
    stance = np.round(diagnostic(d, "domain")) == 0
    used = stance & (diagnostic(d, "estimate_available") > 0)
    est = logs["Jh_T_lambda"] + logs.get("F_socket", logs["F_used"])
    true = logs["force_truth.joint_space_force"]
    tick_in_stance = np.zeros(len(stance), int)
    for i in range(1, len(stance)):
        tick_in_stance[i] = tick_in_stance[i - 1] + 1 if stance[i] else 0
    tick_in_stance[0] = int(stance[0])
    den = _rms(true[used])
    out = {}
    for name, m in (("first", used & (tick_in_stance <= 8)), ("rest", used & (tick_in_stance > 8))):
        out[name] = {"ticks": int(m.sum()),
                     "part": _rms(est[m] - true[m]) * np.sqrt(m.sum() / used.sum()) / den}
    k = np.flatnonzero(used)
    k = k[k >= 1]
    out["stale_floor"] = _rms(true[k - 1] - true[k]) / _rms(true[k])
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=("lc-x", "source"))
    p.add_argument("--form", default="lumped")
    p.add_argument("--cell", default="low", choices=sorted(CELLS))
    p.add_argument("--kind", default="mo", choices=("eq12", "mo"))
    p.add_argument("--setting", type=float, default=20.0)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--noise", action="store_true")
    p.add_argument("--velocity", default="")
    p.add_argument("--drive-cutoff", type=float, default=0.0)
    args = p.parse_args()
    if args.what == "lc-x":
        case = Case("load cell + Ĝ", args.cell, "id-clf-qp-lc-x", {"load_cell": CELLS[args.cell]})
    elif args.kind == "eq12":
        case = Case("eq. 10-12", f"N = {int(args.setting)}", "id-clf-qp-fest-ri",
                    {"estimator_n": int(args.setting)})
    else:
        case = Case("momentum observer", f"f_c = {args.setting:g} Hz", "id-clf-qp-mo-ri",
                    {"momentum_observer": {"cutoff_hz": args.setting}})
    cfg = case_config("paper-hardware", case, args.steps, noise=args.noise)
    if args.what == "lc-x":
        cfg.prosthesis.reflected_inertia = dc.replace(cfg.prosthesis.reflected_inertia,
                                                      form=args.form)
    _hardware(cfg, args)
    result = simulate(cfg)
    row = {"args": vars(args), **{k: result.summary.get(k) for k in KEYS},
           "lag_ms": force_lag_ms(result.logs)}
    if args.what == "source":
        row.update(_split(result.logs))
    print(json.dumps(row))


if __name__ == "__main__":
    main()
