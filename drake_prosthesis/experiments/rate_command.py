"""``drake-prosthesis rate-analysis``: the estimated-force QP's rate stability, predicted
and (``--measure``) measured.

Prints, for the grid of controller rate × the human's timing × variant
(``rate_analysis.GRID_*``), the contraction factor of the tick-to-tick
torque iteration (its worst value over a stance and its median), its time
constant and the predicted walk / fall; with ``--measure`` it also runs each
cell for ``--steps`` steps and reports the agreement. The scenario sets the
sensors, N and the -fest-ri model (``prosthesis.reflected_inertia``).
"""

import argparse
from pathlib import Path

from drake_prosthesis.common.files import write_text
from drake_prosthesis.experiments import rate_analysis as ra
from drake_prosthesis.sim.scenarios import load_scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper-sim")
    p.add_argument("--config", type=Path, default=None, help="YAML overriding scenario fields")
    p.add_argument("--rates", default=",".join(f"{r:g}" for r in ra.GRID_RATES_HZ),
                   help="comma-separated controller rates in Hz (default: %(default)s)")
    p.add_argument("--measure", action="store_true",
                   help="also run every cell (slow at 20 kHz) and report the agreement")
    p.add_argument("--steps", type=int, default=4, help="steps of a measured run")
    p.add_argument("--samples", type=int, default=12, help="stance states analysed")
    p.add_argument("--out", type=Path, default=None, help="write the table here too")


def run(args) -> int:
    config = load_scenario(args.scenario, args.config, controller="id-clf-qp-fest-ri")
    rates = tuple(float(r) for r in args.rates.split(","))
    samples = ra.authority_samples(config, args.samples)
    rows = ra.prediction_table(samples, config, rates_hz=rates)
    measured = ra.measure_grid(config, rows, args.steps) if args.measure else None
    text = (f"scenario {config.name}: sensors {config.prosthesis.sensors}, "
            f"N = {config.prosthesis.estimator_n}, -fest-ri model "
            f"{config.prosthesis.reflected_inertia.form} (s = "
            f"{config.prosthesis.reflected_inertia.scale:g}); walk = t_c < epsilon = "
            f"{config.prosthesis.epsilon:g} s; measured walk = {args.steps} steps with "
            f"rms_stance_knee_deg <= {ra.WALK_RMS_DEG:g}\n"
            + ra.format_table(rows, measured))
    print(text)
    if args.out:
        print(f"wrote {write_text(args.out, text + chr(10))}")
    return 0
