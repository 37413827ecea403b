"""``drake-prosthesis reproduce``: every claim and figure of the paper, in resumable parts.

    drake-prosthesis reproduce [--out DIR] [--workers N] [--quick] [--rate-hz R]

The parts (each writes its own files under DIR):

* ``run SCENARIO/NAME`` — one simulation: every ``compare`` variant of paper-sim
  (with id-clf-qp-fest at ``--rate-hz`` too, the paper's condition) and of
  paper-hardware (with the N table's runs); ``NAME.json`` (summary), ``NAME.npz``
  (log), ``NAME.html`` (the Meshcat replay);
* ``claims SCENARIO`` — the claims, the variants' table and the N table from the
  saved runs (``compare.txt``, ``compare.json``: what ``compare`` writes for the
  same runs);
* ``figures SCENARIO`` — Figs. 4a, 4b, 5 and 6 from the saved runs;
* ``fig3`` — Fig. 3 from a gait optimization solved here;
* ``diagram`` — the paper-level block diagram (``diagram/paper-sim.svg``).

A part is complete when its record ``DIR/.parts/PART.json`` exists, names every
file the part wrote with its size, those files are there with those sizes, and
the record's key (the run's config, or the options the part depends on)
matches; a complete part is not redone, unless a part it reads was redone in
this invocation. Every file is written atomically and the record last, so an
interruption (Ctrl-C, a killed process) leaves finished parts complete and the
rest to do. The simulations and Fig. 3 run on a Dask ``LocalCluster`` of
``--workers`` processes (1: in this process, one after another); a tqdm bar
counts the parts. ``DIR/reproduce.log`` says, per invocation, which parts ran
and which were kept.

At the end: the PASS/FAIL table of every claim (C1-C7) with the measured
number and the paper's words (printed, ``claims.txt``, ``claims.json``),
``provenance.json`` (the command, versions, every run's config) and the report
``index.html`` (``viz.report``).

``--quick`` exercises every part in little time (for the tests): one step,
each run stopped at ``QUICK_SIM_TIME_S`` of simulated time (the paper's-
condition run at ``QUICK_PAPER_CONDITION_SIM_TIME_S``) and Fig. 3's optimization
stopped at ``QUICK_GAIT_ITERATIONS`` iterations. Its claims fail, as they should
on runs that short.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import hashlib
import json
import logging
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from drake_prosthesis.common.config_io import dump_typed
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_json, write_npz, write_text
from drake_prosthesis.common.provenance import provenance, versions
from drake_prosthesis.experiments.compare import (
    N_TABLE,
    PAPER_CONDITION,
    is_n_variant,
    variant_configs,
    write_claims,
)
from drake_prosthesis.experiments.paper_claims import ClaimRow, claim_rows, format_claim_rows
from drake_prosthesis.sim.scenarios import ScenarioConfig
from drake_prosthesis.sim.simulation import SimulationResult, simulate

#: The scenarios reproduced: the paper's simulation (§IV) and its experiment (§V).
SCENARIOS = ("paper-sim", "paper-hardware")
#: The rate of the paper's-condition run (``rate-analysis``: -fest walks from about 20 kHz).
PAPER_CONDITION_RATE_HZ = 20000.0
#: --quick: steps, simulated seconds per run (the paper's-condition run's) and Fig. 3's
#: optimizer iterations.
QUICK_STEPS = 1
QUICK_SIM_TIME_S = 0.15
QUICK_PAPER_CONDITION_SIM_TIME_S = 0.01
QUICK_GAIT_ITERATIONS = 3
RECORDS = ".parts"
LOG = "reproduce.log"
DIAGRAM_SCENARIO = "paper-sim"


@dc.dataclass(frozen=True)
class Part:
    """One resumable part: its name, kind, what it depends on and its key."""

    name: str
    kind: str                       # run, claims, figures, fig3, diagram
    scenario: str = ""
    run: str = ""                   # the run's name (kind "run")
    config: ScenarioConfig | None = dc.field(default=None, compare=False)
    deps: tuple[str, ...] = ()
    key: str = ""

    @property
    def record(self) -> str:
        return self.name.replace(" ", "__").replace("/", "__") + ".json"


@dc.dataclass
class Outcome:
    ran: list[str]
    kept: list[str]
    rows: list[ClaimRow]
    report: Path
    wall_s: float


def _key(text: str) -> str:
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def run_configs(scenario: str, steps: int | None, quick: bool, rate_hz: float
                ) -> dict[str, ScenarioConfig]:
    """The runs of ``scenario`` (``compare``'s, in its order; --quick: shortened)."""
    rate = rate_hz if scenario == "paper-sim" else None
    configs = variant_configs(scenario, QUICK_STEPS if quick else steps, rate, "reproduce",
                              N_TABLE.get(scenario, ()))
    if quick:
        condition = PAPER_CONDITION.format(rate=rate_hz)
        for name, config in configs.items():
            config.max_sim_time_s = (QUICK_PAPER_CONDITION_SIM_TIME_S if name == condition
                                     else QUICK_SIM_TIME_S)
    return configs


def plan(steps: int | None, quick: bool, rate_hz: float) -> list[Part]:
    """Every part, in the order they are shown and (where they can) run."""
    options = _key(json.dumps({"steps": steps, "quick": quick, "rate_hz": rate_hz}))
    parts: list[Part] = []
    for scenario in SCENARIOS:
        runs = []
        for name, config in run_configs(scenario, steps, quick, rate_hz).items():
            part = Part(f"run {scenario}/{name}", "run", scenario, name, config,
                        key=_key(dump_typed(config)))
            parts.append(part)
            runs.append(part.name)
        parts.append(Part(f"claims {scenario}", "claims", scenario, deps=tuple(runs),
                          key=options))
        parts.append(Part(f"figures {scenario}", "figures", scenario,
                          deps=tuple(r for r in runs if not is_n_variant(r.split("/")[-1])),
                          key=options))
    parts.append(Part("fig3", "fig3", key=_key(json.dumps({"quick": quick}))))
    parts.append(Part("diagram", "diagram", DIAGRAM_SCENARIO, key="loop"))
    return parts


# --- records ---------------------------------------------------------------------
def _sizes(out: Path, paths) -> dict[str, int]:
    return {Path(p).resolve().relative_to(out.resolve()).as_posix(): Path(p).stat().st_size
            for p in paths}


def is_complete(out: Path, part: Part) -> bool:
    """The part's record is there, its key matches, and every file it names is
    there with the size it had."""
    try:
        record = json.loads((out / RECORDS / part.record).read_text())
    except (OSError, ValueError):
        return False
    if record.get("key") != part.key or not record.get("outputs"):
        return False
    return all((out / rel).is_file() and (out / rel).stat().st_size == size
               for rel, size in record["outputs"].items())


def _finish(out: Path, part: Part, paths, wall_s: float, log, since: str,
            commit: str | None) -> None:
    write_json(out / RECORDS / part.record, {
        "part": part.name, "key": part.key, "outputs": _sizes(out, paths),
        "wall_s": round(wall_s, 3), "git_commit": commit,
        "finished_utc": datetime.now(timezone.utc).isoformat(timespec="milliseconds")})
    log(f"ran {part.name} ({wall_s:.1f} s {since})")


# --- the parts' work -------------------------------------------------------------
def simulate_run(config: ScenarioConfig) -> SimulationResult:
    """One run with its replay (a task on a Dask worker, or in this process)."""
    logging.getLogger("drake").setLevel(logging.WARNING)
    return simulate(config, html=True)


def write_run(out: Path, part: Part, result: SimulationResult) -> list[Path]:
    folder = out / part.scenario
    paths = [write_npz(folder / f"{part.run}.npz", result.logs)]
    if result.html:
        paths.append(write_text(folder / f"{part.run}.html", result.html))
    # The summary last: a run's folder holds its .json only once it is whole.
    paths.append(write_json(folder / f"{part.run}.json", result.summary))
    return paths


def fig3(out: str, gait_config: str | None) -> list[str]:
    """Fig. 3 from a gait optimization (a task on a Dask worker, or in this process)."""
    from drake_prosthesis.experiments.figures_command import fig3_gait_fit

    written = fig3_gait_fit(Path(out), Path(gait_config) if gait_config else None,
                            progress=False)
    return [str(p) for p in written.paths]


def _quick_gait_config(out: Path) -> Path:
    return write_text(out / RECORDS / "quick_gait.yaml",
                      f"max_iterations: {QUICK_GAIT_ITERATIONS}\n")


def _saved_runs(out: Path, scenario: str, names: list[str]) -> dict[str, SimulationResult]:
    """The saved runs ``names`` of ``scenario``, in that order."""
    from drake_prosthesis.experiments.figures_command import load_results

    loaded = load_results(out / scenario, scenario)
    missing = [n for n in names if n not in loaded]
    if missing:
        raise UserError(f"reproduce: runs missing in {out / scenario}: {', '.join(missing)}")
    return {n: loaded[n] for n in names}


def _local_part(out: Path, part: Part, parts: dict[str, Part], steps: int | None,
                quick: bool) -> list[Path]:
    """Runs a part that is not a task of the cluster; returns the files it wrote."""
    if part.kind == "claims":
        names = [parts[d].run for d in part.deps]
        results = _saved_runs(out, part.scenario, names)
        write_claims(part.scenario, results, out / part.scenario,
                     QUICK_STEPS if quick else steps)
        return [out / part.scenario / "compare.txt", out / part.scenario / "compare.json"]
    if part.kind == "figures":
        from drake_prosthesis.viz.figures import comparison_figures

        results = _saved_runs(out, part.scenario, [parts[d].run for d in part.deps])
        return comparison_figures(results, out / part.scenario)
    if part.kind == "diagram":
        from drake_prosthesis.viz.report import write_scenario_diagram

        return [p for p in write_scenario_diagram(part.scenario, out / "diagram")]
    raise AssertionError(part.kind)


# --- the whole -------------------------------------------------------------------
def reproduce(out: Path, workers: int = 1, quick: bool = False, steps: int | None = None,
              rate_hz: float = PAPER_CONDITION_RATE_HZ, progress: bool = True) -> Outcome:
    """Runs every part not yet complete (see the module docstring); writes the claims
    table, the provenance and the report."""
    from tqdm import tqdm

    from drake_prosthesis.viz.report import write_report

    if workers < 1:
        raise UserError(f"reproduce: --workers must be at least 1, got {workers}")
    if steps is not None and steps < 1:
        raise UserError(f"reproduce: --steps must be at least 1, got {steps}")
    if not rate_hz > 0:
        raise UserError(f"reproduce: --rate-hz must be positive, got {rate_hz}")
    t0 = time.perf_counter()
    # The versions the runs are made with: a commit made while they run is not theirs.
    started = versions()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    all_parts = plan(steps, quick, rate_hz)
    parts = {p.name: p for p in all_parts}
    log_file = (out / LOG).open("a")
    ran: list[str] = []
    kept: list[str] = []
    bar = tqdm(total=len(all_parts), desc="reproduce", unit="part", disable=not progress,
               file=sys.stderr)

    def log(line: str) -> None:
        log_file.write(f"{datetime.now(timezone.utc).isoformat(timespec='seconds')} {line}\n")
        log_file.flush()

    def todo(part: Part) -> bool:
        return not is_complete(out, part) or any(d in ran for d in part.deps)

    def done(part: Part, paths, wall: float, since: str = "its own") -> None:
        _finish(out, part, paths, wall, log, since, started["git_commit"])
        ran.append(part.name)
        bar.update()

    log(f"reproduce --out {out} --workers {workers}{' --quick' if quick else ''} "
        f"--rate-hz {rate_hz:g}" + (f" --steps {steps}" if steps else ""))
    try:
        tasks = [p for p in all_parts if p.kind in ("run", "fig3")]
        pending = [p for p in tasks if todo(p)]
        for p in tasks:
            if p not in pending:
                kept.append(p.name)
                log(f"kept {p.name} (complete)")
                bar.update()
        gait_config = str(_quick_gait_config(out)) if quick else None
        # The longest first: the paper's-condition run (many ticks), then Fig. 3.
        pending.sort(key=lambda p: (p.run != PAPER_CONDITION.format(rate=rate_hz),
                                    p.kind != "fig3"))
        _run_tasks(out, pending, workers, gait_config, done)
        for part in all_parts:
            if part.kind in ("run", "fig3"):
                continue
            if todo(part):
                start = time.perf_counter()
                paths = _local_part(out, part, parts, steps, quick)
                done(part, paths, time.perf_counter() - start)
            else:
                kept.append(part.name)
                log(f"kept {part.name} (complete)")
                bar.update()
    finally:
        bar.close()
        log_file.close()
    rows = _claims_table(out, parts)
    record = provenance(configs={
        p.name.removeprefix("run "): dump_typed(p.config) for p in all_parts if p.kind == "run"})
    record["versions"] = started
    record["part_commits"] = _part_commits(out, all_parts)
    write_json(out / "provenance.json", record)
    report = write_report(out, "drake_prosthesis: the paper reproduced"
                          + (" (--quick: short runs)" if quick else ""))
    return Outcome(ran, kept, rows, report, time.perf_counter() - t0)


def _run_tasks(out: Path, pending: list[Part], workers: int, gait_config: str | None,
               done) -> None:
    """The simulations and Fig. 3: in this process, or on a LocalCluster."""
    def call(part: Part):
        return (simulate_run(part.config) if part.kind == "run"
                else fig3(str(out), gait_config))

    def finish(part: Part, value, wall: float, since: str = "its own") -> None:
        paths = write_run(out, part, value) if part.kind == "run" else value
        done(part, paths, wall, since)

    if not pending:
        return
    if workers == 1:
        for part in pending:
            start = time.perf_counter()
            finish(part, call(part), time.perf_counter() - start)
        return
    from distributed import Client, LocalCluster, as_completed

    with LocalCluster(n_workers=min(workers, len(pending)), threads_per_worker=1,
                      processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        start = time.perf_counter()
        futures = {}
        for part in pending:
            future = (client.submit(simulate_run, part.config, pure=False) if part.kind == "run"
                      else client.submit(fig3, str(out), gait_config, pure=False))
            futures[future] = part
        for future in as_completed(futures):
            # The wall time from submission: the task's own plus its wait for a worker.
            finish(futures[future], future.result(), time.perf_counter() - start,
                   "after the cluster started")
            future.release()


def _part_commits(out: Path, parts: list[Part]) -> dict[str, str | None]:
    """Each part's commit, from its record (a resumed reproduction keeps the parts an
    earlier invocation made, at the commit that made them)."""
    commits = {}
    for part in parts:
        try:
            commits[part.name] = json.loads((out / RECORDS / part.record).read_text()
                                            ).get("git_commit")
        except (OSError, ValueError):
            commits[part.name] = None
    return commits


def _claims_table(out: Path, parts: dict[str, Part]) -> list[ClaimRow]:
    """Every claim of both scenarios, from their compare.json; written as claims.json
    and claims.txt."""
    rows: list[ClaimRow] = []
    for scenario in SCENARIOS:
        data = json.loads((out / scenario / "compare.json").read_text())
        rows += claim_rows(scenario, data["claims"])
    write_json(out / "claims.json", {"claims": [dc.asdict(r) for r in rows]})
    write_text(out / "claims.txt", format_claim_rows(rows) + "\n")
    return rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out/reproduce"))
    p.add_argument("--workers", type=int, default=1,
                   help="run the simulations and Fig. 3 on this many processes (Dask "
                        "LocalCluster); 1 (default): one after another in this process")
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_STEPS} step, runs cut at {QUICK_SIM_TIME_S:g} s: every part "
                        "exercised in little time (the claims fail)")
    p.add_argument("--steps", type=int, default=None, help="steps per run (default: 20)")
    p.add_argument("--rate-hz", type=float, default=PAPER_CONDITION_RATE_HZ,
                   help="the rate of id-clf-qp-fest's paper's-condition run on paper-sim "
                        f"(default {PAPER_CONDITION_RATE_HZ:g})")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    outcome = reproduce(args.out, args.workers, args.quick, args.steps, args.rate_hz,
                        progress=not args.no_progress)
    print(format_claim_rows(outcome.rows))
    print(f"\n{len(outcome.ran)} parts ran, {len(outcome.kept)} kept (complete); "
          f"{outcome.wall_s:.0f} s")
    print(f"wrote {outcome.report}")
    return 0 if all(r.passed is not False for r in outcome.rows) else 1
