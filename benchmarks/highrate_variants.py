"""The high-rate -fest run with its options, for their cost and their accuracy.

``python -m benchmarks.highrate_variants STEPS RATE_HZ [tick-mean-on] [rk2]``: paper-sim
id-clf-qp-fest for STEPS steps at RATE_HZ; prints one JSON line: process CPU and wall
seconds of the ``simulate`` call, the integrator's steps and derivative evaluations, and the
summary's tracking and force-estimate metrics. ``tick-mean-on``: ``tick_mean_truth: on``
(the mid-tick true-force sample; "auto" drops it above 5 kHz). ``rk2``: Drake's fixed-step
``runge_kutta2`` with one step per tick instead of the error-controlled RK3 (not a
configuration option: measured, not adopted; benchmarks/README.md).
"""

from __future__ import annotations

import json
import sys
import time

import drake_prosthesis.sim.simulation as simulation
from drake_prosthesis.sim.scenarios import load_scenario


def main(argv: list[str]) -> None:
    steps, rate, opts = int(argv[0]), float(argv[1]), argv[2:]
    config = load_scenario("paper-sim", controller="id-clf-qp-fest", steps=steps)
    config.prosthesis.rate_hz = rate
    if "tick-mean-on" in opts:
        config.tick_mean_truth = "on"
    made = {}
    make = simulation._simulator

    def simulator(built, cfg):
        sim = make(built, cfg)
        if "rk2" in opts:
            from pydrake.systems.analysis import ResetIntegratorFromFlags
            ResetIntegratorFromFlags(sim, "runge_kutta2", 1.0 / rate)
        made["sim"] = sim
        return sim

    simulation._simulator = simulator
    c0, w0 = time.process_time(), time.perf_counter()
    summary = simulation.simulate(config).summary
    integrator = made["sim"].get_integrator()
    keys = [k for k in summary if any(w in k for w in ("rms_stance", "nrmse", "steps_completed",
                                                       "fell", "qp_fail"))]
    print(json.dumps({"options": opts, "cpu_s": round(time.process_time() - c0, 1),
                      "wall_s": round(time.perf_counter() - w0, 1),
                      "integrator_steps": integrator.get_num_steps_taken(),
                      "derivative_evaluations": integrator.get_num_derivative_evaluations(),
                      **{k: summary[k] for k in keys}}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
