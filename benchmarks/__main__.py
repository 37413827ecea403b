"""``python -m benchmarks [--quick] [--only NAME[,NAME]]``: issue 7's benchmark table.

Benchmarks (``--only`` names): ``tick`` (one id-clf-qp-fest tick, QP updated in place,
against the same QP rebuilt every tick), ``sim`` (real-time factor of 10 s of paper-sim
walking), ``gait`` (the gait solve, ``bench_gait``), ``memory`` (peak RSS of a 20-step
``drake-prosthesis simulate`` in a child process), ``scaling`` (wall time against the
number of steps: a + b·steps, R²); issue 15's ``plant`` (the plant's derivative,
Drake's stance-pinned path against the eq. 1-3 KKT reference, paired), ``highrate``
(a 20-step id-clf-qp-fest run at 20 kHz) and ``compare`` (compare's runs on 1 and
2 workers), ``floor`` (the real-time factor the architecture allows at all:
benchmarks/floor.py), issue 19's ``reproduce`` (``drake-prosthesis reproduce --quick
--workers 2`` as a child process, wall and its CPU). Every row is median / min / max
over the repeats of this run; ratios are taken within this run. ``--quick`` is a smoke
test: fewer repeats and shorter runs (its numbers are not the targets' conditions; the
``reproduce`` row is the same run either way).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

BENCHMARKS = ("tick", "sim", "gait", "memory", "scaling", "plant", "highrate", "compare",
              "floor", "reproduce")

#: Issue 7's targets.
TICK_TARGET_US = 150.0
REBUILD_RATIO_TARGET = 2.5
RTF_TARGET = 3.0
GAIT_TARGET_S = 60.0
MEMORY_TARGET_B = 1024 ** 3
TORQUE_TOL = 1e-6
#: Issue 15's targets.
TICK_CPU_TARGET_US = 100.0
RTF_CPU_TARGET = 3.0
HIGH_RATE_HZ = 20_000.0
HIGH_RATE_TARGET_S = 90.0
COMPARE_SPEEDUP_TARGET = 1.7
#: Issue 19's target: ``reproduce --quick`` finishes in under 3 minutes.
REPRODUCE_QUICK_TARGET_S = 180.0


class Table:
    def __init__(self):
        self.rows: list[tuple] = []

    def add(self, name: str, unit: str, values: list[float], target: str = "—",
            ok: bool | None = None, fmt: str = "{:.1f}") -> None:
        values = [float(v) for v in values]
        med = statistics.median(values)
        result = "—" if ok is None else ("PASS" if ok else "FAIL")
        self.rows.append((name, unit, fmt.format(med), fmt.format(min(values)),
                          fmt.format(max(values)), str(len(values)), target, result))

    def print(self) -> None:
        header = ("benchmark", "unit", "median", "min", "max", "n", "target", "result")
        widths = [max(len(r[i]) for r in (header, *self.rows)) for i in range(len(header))]
        line = "  ".join(h.ljust(w) if i < 2 else h.rjust(w)
                         for i, (h, w) in enumerate(zip(header, widths, strict=True)))
        print(line)
        print("-" * len(line))
        for r in self.rows:
            print("  ".join(c.ljust(w) if i < 2 else c.rjust(w)
                            for i, (c, w) in enumerate(zip(r, widths, strict=True))), flush=True)


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def bench_tick(table: Table, quick: bool) -> None:
    from benchmarks import tick

    n_states, repeats = (40, 1) if quick else (200, 5)
    s = tick.setup(steps=1, max_states=n_states)
    log(f"tick: {len(s.inputs)} stance states, {repeats} passes")
    r = tick.run_ticks(s, repeats)
    med_up, med_re = statistics.median(r["update"]), statistics.median(r["rebuild"])
    table.add("tick: id-clf-qp-fest, QP updated in place (workspace)", "µs", r["update"],
              f"≤ {TICK_TARGET_US:.0f}", med_up <= TICK_TARGET_US)
    table.add("tick: same QP rebuilt every tick", "µs", r["rebuild"])
    table.add("tick: ratio rebuild/update (paired)", "×", r["ratio"],
              f"≥ {REBUILD_RATIO_TARGET}", statistics.median(r["ratio"]) >= REBUILD_RATIO_TARGET,
              fmt="{:.2f}")
    table.add("tick: ratio of the medians", "×", [med_re / med_up], fmt="{:.2f}")
    cpu_ok = statistics.median(r["update_cpu"]) <= TICK_CPU_TARGET_US
    table.add("tick: same, this thread's CPU time", "µs", r["update_cpu"],
              f"≤ {TICK_CPU_TARGET_US:.0f}", cpu_ok)
    table.add("tick: QP by Drake's OsqpSolver (drake-osqp), CPU", "µs", r["drake_cpu"])
    table.add("tick: ratio drake-osqp/workspace CPU (medians)", "×",
              [statistics.median(r["drake_cpu"]) / statistics.median(r["update_cpu"])],
              fmt="{:.2f}")
    table.add("tick: as in the loop, estimator sharing the QP's model, CPU", "µs",
              r["shared_cpu"], f"≤ {TICK_CPU_TARGET_US:.0f}",
              statistics.median(r["shared_cpu"]) <= TICK_CPU_TARGET_US)
    table.add("tick: ratio separate/shared model CPU (paired)", "×", r["ratio_shared"],
              fmt="{:.2f}")
    table.add("tick: |u_shared - u_workspace|", "Nm", r["max_du_shared"], fmt="{:.1e}")
    table.add("tick: of which residual_dynamics", "µs", r["residual"])
    table.add("tick: of which OSQP Solve (update)", "µs", r["osqp"])
    table.add("tick: of which OSQP Solve (rebuilt)", "µs", r["osqp_rebuild"])
    table.add("tick: of which OSQP Solve (drake-osqp)", "µs", r["osqp_drake"])
    table.add("tick: |u_drake-osqp - u_rebuilt|", "Nm", r["max_du"], f"≤ {TORQUE_TOL:g}",
              max(r["max_du"]) <= TORQUE_TOL, fmt="{:.1e}")
    table.add("tick: |u_workspace - u_drake-osqp|", "Nm", r["max_du_drake"], fmt="{:.1e}")


#: Issue 15's real-time-factor target holds for these two paper-sim controllers at 1 kHz.
SIM_CONTROLLERS = {"id-clf-qp-ff": "ff", "id-clf-qp-fest-ri": "fest-ri"}


def bench_sim(table: Table, quick: bool) -> None:
    from benchmarks.sim import walk

    sim_time, repeats = (1.0, 1) if quick else (10.0, 3)
    for controller, short in SIM_CONTROLLERS.items():
        rtf, rtf_cpu, wall, steps = [], [], [], []
        for i in range(repeats):
            s = walk(sim_time, controller=controller)
            log(f"sim {short} {i + 1}/{repeats}: {s['sim_time_s']:.2f} s simulated in "
                f"{s['wall_time_s']:.1f} s, {s['steps_completed']} steps, fell {s['fell']}")
            rtf.append(s["sim_time_s"] / s["wall_time_s"])
            rtf_cpu.append(s["sim_time_s"] / s["total_cpu_s"])
            wall.append(s["wall_time_s"])
            steps.append(s["steps_completed"])
        table.add(f"sim: wall time of {sim_time:g} s paper-sim ({short})", "s", wall,
                  fmt="{:.2f}")
        table.add(f"sim: real-time factor (sim s / wall s, {short})", "×", rtf,
                  f"≥ {RTF_TARGET:g}", statistics.median(rtf) >= RTF_TARGET, fmt="{:.3f}")
        table.add(f"sim: same, by this process's CPU time (whole call, {short})", "×", rtf_cpu,
                  f"≥ {RTF_CPU_TARGET:g}", statistics.median(rtf_cpu) >= RTF_CPU_TARGET,
                  fmt="{:.3f}")
        table.add(f"sim: steps walked ({short})", "steps", steps, fmt="{:.0f}")


def bench_gait(table: Table, quick: bool) -> None:
    from benchmarks.bench_gait import run_gait_benchmark

    repeats = 1 if quick else 3
    rows, gaits, reports, _ = run_gait_benchmark(repeats)
    solve = rows["solve (s)"]
    table.add("gait: build the program", "s", rows["build (s)"], fmt="{:.2f}")
    table.add("gait: solve from the data-based guess", "s", solve, f"≤ {GAIT_TARGET_S:g}",
              statistics.median(solve) <= GAIT_TARGET_S and reports[0].status.endswith("Found")
              and all(g == gaits[0] for g in gaits), fmt="{:.2f}")
    table.add("gait: solver evaluations", "", rows["evaluations"], fmt="{:.0f}")


def bench_memory(table: Table, quick: bool) -> None:
    from benchmarks.sim import peak_rss_bytes

    steps, repeats = (2, 1) if quick else (20, 2)
    peaks = []
    for i in range(repeats):
        peak, wall, code = peak_rss_bytes(steps)
        log(f"memory {i + 1}/{repeats}: {steps} steps, peak {peak / 2**20:.0f} MiB, "
            f"{wall:.1f} s, exit {code}")
        if code != 0:
            raise RuntimeError(f"drake-prosthesis simulate exited with {code}")
        peaks.append(peak / 2**20)
    table.add(f"memory: peak RSS, {steps}-step simulate (CLI)", "MiB", peaks,
              f"≤ {MEMORY_TARGET_B / 2**20:.0f}",
              statistics.median(peaks) * 2**20 <= MEMORY_TARGET_B, fmt="{:.0f}")


def bench_scaling(table: Table, quick: bool) -> None:
    from benchmarks.sim import linear_fit, walk

    counts, repeats = ((1, 2), 1) if quick else ((10, 20, 40), 2)
    walls: dict[int, list[float]] = {n: [] for n in counts}
    slopes, intercepts, r2s = [], [], []
    for i in range(repeats):
        row = []
        for n in counts:
            s = walk(60.0, steps=n)
            if s["steps_completed"] != n:
                raise RuntimeError(f"scaling: walked {s['steps_completed']} of {n} steps")
            walls[n].append(s["total_wall_s"])
            row.append(s["total_wall_s"])
            log(f"scaling {i + 1}/{repeats}: {n} steps in {s['total_wall_s']:.1f} s "
                f"({s['sim_time_s']:.2f} s simulated)")
        a, b, r2 = linear_fit(list(counts), row)
        intercepts.append(a)
        slopes.append(b)
        r2s.append(r2)
    for n in counts:
        table.add(f"scaling: {n}-step simulate() call", "s", walls[n], fmt="{:.2f}")
    table.add("scaling: slope b (wall = a + b·steps)", "s/step", slopes, fmt="{:.3f}")
    table.add("scaling: intercept a", "s", intercepts, fmt="{:.3f}")
    table.add("scaling: linearity R²", "", r2s, fmt="{:.4f}")


def bench_plant(table: Table, quick: bool) -> None:
    from benchmarks.perf import derivative_times, walk_states

    n_states, repeats = (40, 1) if quick else (200, 5)
    urdf, states = walk_states(1, n_states)
    log(f"plant: {len(states)} states of a walk, {repeats} passes")
    r = derivative_times(states, urdf, repeats)
    table.add("plant: derivative, eq. 3 KKT reference (CPU)", "µs", r["reference"])
    table.add("plant: derivative, Drake stance-pinned (CPU)", "µs", r["drake"])
    table.add("plant: ratio reference/drake (paired)", "×", r["ratio"], fmt="{:.2f}")
    table.add("plant: |q̈_drake − q̈_reference| on the walk", "1/s²", r["max_dvdot"],
              fmt="{:.1e}")


def bench_highrate(table: Table, quick: bool) -> None:
    from benchmarks.perf import high_rate_run

    steps = 1 if quick else 20
    s = high_rate_run(HIGH_RATE_HZ, steps)
    log(f"highrate: {s['steps_completed']} steps at {HIGH_RATE_HZ:g} Hz in "
        f"{s['total_wall_s']:.1f} s wall, {s['total_cpu_s']:.1f} s CPU")
    name = f"highrate: {steps}-step -fest at {HIGH_RATE_HZ / 1e3:g} kHz"
    table.add(f"{name}, wall", "s", [s["total_wall_s"]], f"≤ {HIGH_RATE_TARGET_S:g}",
              s["total_wall_s"] <= HIGH_RATE_TARGET_S and s["steps_completed"] >= steps,
              fmt="{:.1f}")
    table.add(f"{name}, process CPU", "s", [s["total_cpu_s"]], fmt="{:.1f}")
    table.add(f"{name}, steps walked", "steps", [s["steps_completed"]], fmt="{:.0f}")


def bench_compare(table: Table, quick: bool) -> None:
    from benchmarks.perf import compare_wall

    steps = 1 if quick else 4
    one, two = compare_wall(steps, 1), compare_wall(steps, 2)
    log(f"compare: {steps}-step paper-sim variants in {one:.1f} s (1 worker), "
        f"{two:.1f} s (2 workers)")
    table.add(f"compare: {steps}-step paper-sim, 1 worker", "s", [one], fmt="{:.1f}")
    table.add(f"compare: {steps}-step paper-sim, 2 workers", "s", [two], fmt="{:.1f}")
    table.add("compare: speed-up 1 → 2 workers", "×", [one / two],
              f"≥ {COMPARE_SPEEDUP_TARGET:g}", one / two >= COMPARE_SPEEDUP_TARGET,
              fmt="{:.2f}")


def bench_floor(table: Table, quick: bool) -> None:
    from benchmarks import floor
    from drake_prosthesis.models.generation import model_path
    from drake_prosthesis.models.params import load_model_params

    sim_s, walk_s, n_calls = (0.5, 1.0, 200) if quick else (5.0, 10.0, 3000)
    rates = {f"{r / 1e3:g} kHz": floor.structure_floor(r, sim_s * 1e3 / r)
             for r in (1e3, HIGH_RATE_HZ)}
    for name, r in rates.items():
        table.add(f"floor: empty-physics diagram at {name}, CPU per sim s", "s",
                  [r["cpu_per_sim_s"]], fmt="{:.3f}")
        table.add(f"floor: its derivative evaluations per sim ms ({name})", "",
                  [r["evals_per_ms"]], fmt="{:.2f}")
    urdf = str(model_path(load_model_params(None), "human_prosthesis", "sim"))
    calls = floor.drake_call_times(urdf, n_calls)
    table.add("floor: Drake calls one derivative evaluation needs (CPU)", "µs", calls)
    walk = floor.real_walk_evaluations(walk_s)
    log(f"floor: paper-sim -ff walk, {walk['evals_per_ms']:.2f} evaluations per sim ms")
    table.add("floor: paper-sim -ff walk, derivative evaluations per sim ms", "",
              [walk["evals_per_ms"]], fmt="{:.2f}")
    table.add("floor: paper-sim -ff walk, CPU per sim s (whole call)", "s",
              [walk["cpu_per_sim_s"]], fmt="{:.2f}")
    kkt = floor.kkt_solve_times(n_calls)
    table.add("floor: eq. 3's KKT, assembled and solved (CPU)", "µs", kkt)
    one = rates["1 kHz"]["cpu_per_sim_s"]
    drake_us, kkt_us = statistics.median(calls), statistics.median(kkt)
    bounds = (("free controller, the human sharing the plant's calls, KKT free", 0.0, drake_us),
              (f"tick at {TICK_CPU_TARGET_US:g} µs, the human's own model (as built)",
               TICK_CPU_TARGET_US, 2 * (drake_us + kkt_us)))
    for what, tick_us, per_eval_us in bounds:
        bound = floor.rtf_bound(one, walk["evals_per_ms"], per_eval_us, tick_us)
        table.add(f"floor: RTF bound (CPU): {what}", "×", [bound], f"≥ {RTF_CPU_TARGET:g}",
                  bound >= RTF_CPU_TARGET, fmt="{:.2f}")
    high = rates[f"{HIGH_RATE_HZ / 1e3:g} kHz"]
    high_us_per_ms = (1e3 * high["cpu_per_sim_s"] + high["evals_per_ms"] * 2 * (drake_us + kkt_us)
                      + HIGH_RATE_HZ / 1e3 * TICK_CPU_TARGET_US)
    high_bound_s = 20 * walk["sim_s_per_step"] * high_us_per_ms / 1e3
    table.add(f"floor: 20-step -fest at {HIGH_RATE_HZ / 1e3:g} kHz, CPU bound (as built, tick "
              f"{TICK_CPU_TARGET_US:g} µs)", "s", [high_bound_s], f"≤ {HIGH_RATE_TARGET_S:g}",
              high_bound_s <= HIGH_RATE_TARGET_S, fmt="{:.0f}")


def bench_reproduce(table: Table, quick: bool) -> None:
    """Issue 19: the whole ``reproduce --quick`` in a child process (a fresh folder), its
    wall time against the target and its user + system CPU (``os.wait4``)."""
    import os
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        child = subprocess.Popen([sys.executable, "-m", "drake_prosthesis", "reproduce",
                                  "--quick", "--workers", "2", "--out", out, "--no-progress"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - t0
    code = os.waitstatus_to_exitcode(status)
    log(f"reproduce --quick: exit {code} in {wall:.1f} s wall")
    table.add("reproduce --quick --workers 2, wall", "s", [wall],
              f"≤ {REPRODUCE_QUICK_TARGET_S:g}",
              wall <= REPRODUCE_QUICK_TARGET_S and code in (0, 1))
    table.add("reproduce --quick, CPU (user + system, of it and the children it waited for)", "s",
              [usage.ru_utime + usage.ru_stime])


RUNNERS = {"tick": bench_tick, "sim": bench_sim, "gait": bench_gait, "memory": bench_memory,
           "scaling": bench_scaling, "plant": bench_plant, "highrate": bench_highrate,
           "compare": bench_compare, "floor": bench_floor, "reproduce": bench_reproduce}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks",
                                description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="smoke test: fewer repeats and shorter runs")
    p.add_argument("--only", default=None,
                   help=f"comma-separated subset of: {', '.join(BENCHMARKS)}")
    args = p.parse_args(argv)
    names = BENCHMARKS if args.only is None else tuple(args.only.split(","))
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        p.error(f"unknown benchmark {', '.join(unknown)} (valid: {', '.join(BENCHMARKS)})")
    table = Table()
    t0 = time.perf_counter()
    for name in names:
        log(f"== {name}")
        RUNNERS[name](table, args.quick)
    mode = "quick" if args.quick else "full"
    print(f"benchmarks ({mode}; {', '.join(names)}; {time.perf_counter() - t0:.0f} s)")
    table.print()
    failed = [r[0] for r in table.rows if r[-1] == "FAIL"]
    print(f"targets failed: {len(failed)}" + (f" ({'; '.join(failed)})" if failed else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
