"""Times the gait optimization (issue 3; target: solve ≤ 60 s on 2 cores from the
data-based initial guess) and checks that repeats give the same gait.

    python benchmarks/bench_gait.py [--repeats 3] [--data FILE] [--solver snopt|ipopt]

Prints a table of median / min / max over the repeats: building the program
(models, DirectCollocation, constraints, initial guess), the solve, the
solver's function evaluations, and the checks of the gait
(``verification.check_gait``); then whether every repeat wrote the same gait
file (byte for byte).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from drake_prosthesis.common.config_io import dump_typed
from drake_prosthesis.gait_design.mocap import load_human_gait
from drake_prosthesis.gait_design.optimization import GaitOptions, GaitProblem
from drake_prosthesis.gait_design.verification import check_gait

TARGET_SOLVE_S = 60.0


def run_gait_benchmark(repeats: int = 3, data: Path | None = None, solver: str = "snopt"
                       ) -> tuple[dict[str, list[float]], list[str], list, object]:
    """Builds and solves the gait problem ``repeats`` times from the data-based guess.

    Returns the per-repeat timings (``build (s)``, ``solve (s)``, ``evaluations``,
    ``check (s)``), the dumped gait of each repeat, the checks of each repeat and the
    human data. ``python -m benchmarks`` reuses it for its gait row.
    """
    human = load_human_gait(data)
    rows: dict[str, list[float]] = {"build (s)": [], "solve (s)": [], "evaluations": [],
                                    "check (s)": []}
    gaits, reports = [], []
    for i in range(repeats):
        t0 = time.perf_counter()
        problem = GaitProblem(human, GaitOptions(solver=solver))
        t1 = time.perf_counter()
        sol = problem.solve()
        t2 = time.perf_counter()
        report = check_gait(sol)
        t3 = time.perf_counter()
        rows["build (s)"].append(t1 - t0)
        rows["solve (s)"].append(t2 - t1)
        rows["evaluations"].append(sol.evaluations)
        rows["check (s)"].append(t3 - t2)
        gaits.append(dump_typed(sol.gait))
        reports.append(report)
        print(f"repeat {i + 1}/{repeats}: {sol.status}, {t2 - t1:.1f} s", file=sys.stderr)
    return rows, gaits, reports, human


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--data", type=Path, default=None)
    p.add_argument("--solver", choices=("snopt", "ipopt"), default="snopt")
    args = p.parse_args(argv)

    rows, gaits, reports, human = run_gait_benchmark(args.repeats, args.data, args.solver)
    print(f"gait optimization, {args.solver}, {args.repeats} repeats, data {human.source}")
    print(f"{'':<14}{'median':>10}{'min':>10}{'max':>10}")
    for name, values in rows.items():
        print(f"{name:<14}{statistics.median(values):>10.3f}{min(values):>10.3f}"
              f"{max(values):>10.3f}")
    r = reports[0]
    print(f"status {r.status}; RMS vs data (deg): "
          + ", ".join(f"{k} {v:.2f}" for k, v in r.rms_deg.items()))
    print(f"defects {r.defect_max:.1e}, constraint violation {r.constraint_violation_max:.1e}, "
          f"impact invariance {max(r.impact_output_max, r.impact_rate_max):.1e}")
    same = all(g == gaits[0] for g in gaits)
    print(f"identical gait in every repeat: {same}")
    median_solve = statistics.median(rows["solve (s)"])
    print(f"solve target <= {TARGET_SOLVE_S:.0f} s: "
          f"{'met' if median_solve <= TARGET_SOLVE_S else 'MISSED'} ({median_solve:.1f} s)")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
