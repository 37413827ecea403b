"""Runs a study on Dask: gaits first (one task per subject), then the runs that need them.

``execute_run(run, gait)`` is a pure function of its arguments (plain,
picklable values, the gait's YAML text among them; the model and gait files
it reads are caches keyed by their contents), so it can run on any worker of
any ``dask.distributed`` cluster, with or without a shared file system.
``run_study`` submits one gait task per subject and one run task per run,
each run when its subject's gait is done and a worker thread is free; as
runs finish, their rows are appended to the results table
(``table.ResultsTable``), a failed run (an exception, a dead worker, a gait
that did not converge) as a row with its error. A resumed study skips the
runs the table already holds.
"""

import dataclasses as dc
import os
import socket
import sys
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path

from drake_prosthesis.common.config_io import dump_typed
from drake_prosthesis.common.files import write_text
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import simulate
from drake_prosthesis.study.gaits import (
    gait_cache_dir,
    local_gait_file,
    subject_gait_file,
    subject_params,
)
from drake_prosthesis.study.spec import MODEL_ERROR_FIELDS, RunConfig, StudySpec, expand
from drake_prosthesis.study.table import ResultsTable

#: Exit code of a worker killed by the ``exit`` fault.
FAULT_EXIT_CODE = 17


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def params_file(height_m: float, mass_kg: float) -> str:
    """A parameter file for the subject (cached by its contents, written atomically)."""
    import hashlib


    text = dump_typed(subject_params(height_m, mass_kg))
    key = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = gait_cache_dir().parent / "params" / f"{key}.yaml"
    if not path.exists():
        write_text(path, text)
    return str(path)


def scenario_for(run: RunConfig, gait_file: str):
    """The run's ScenarioConfig: the named scenario with the run's subject, seed and errors."""

    config = load_scenario(run.scenario, run.scenario_config or None, run.controller, run.steps)
    config.params_file = params_file(run.height_m, run.mass_kg)
    config.gait_file = gait_file
    config.prosthesis.hardware.seed = run.seed
    if run.max_sim_time_s > 0:
        config.max_sim_time_s = run.max_sim_time_s
    if run.model_error != (1.0, 1.0, 1.0):
        factors = dict(zip(MODEL_ERROR_FIELDS, run.model_error, strict=True))
        config.model_error = dc.replace(config.model_error, **factors)
    return config


def inject_fault(run: RunConfig) -> None:
    """The fault-injection knob of the tests: an exception, or the worker process dying."""
    if run.fault == "raise":
        raise RuntimeError(f"injected fault in run {run.run_id}")
    if run.fault == "exit":
        print(f"injected fault: run {run.run_id} kills its worker", file=sys.stderr, flush=True)
        os._exit(FAULT_EXIT_CODE)


def execute_run(run: RunConfig, gait: tuple[str, str]) -> dict:
    """Simulates one run with its subject's gait (path, YAML text: the gait task's
    result); returns its row (the kept metrics and where and when it ran)."""

    started, t0 = _now(), time.perf_counter()
    inject_fault(run)
    gait_file = local_gait_file(*gait)
    result = simulate(scenario_for(run, gait_file), progress=False)
    row = base_row(run)
    row.update({m: result.summary.get(m) for m in run.metrics})
    row.update(status="ok", error="", gait_file=gait_file, started_utc=started,
               finished_utc=_now(), run_wall_s=round(time.perf_counter() - t0, 3),
               worker=f"{socket.gethostname()}:{os.getpid()}")
    return row


def base_row(run: RunConfig) -> dict:
    row = {"run_id": run.run_id, "status": "", "error": "", "scenario": run.scenario,
           "controller": run.controller, "height_m": run.height_m, "mass_kg": run.mass_kg,
           "seed": run.seed, "steps_target": run.steps}
    row.update(dict(zip(MODEL_ERROR_FIELDS, run.model_error, strict=True)))
    return row


def error_row(run: RunConfig, error: BaseException) -> dict:
    row = base_row(run)
    message = " ".join(f"{type(error).__name__}: {error}".split())
    row.update(status="error", error=message, finished_utc=_now())
    return row


def columns(spec: StudySpec) -> list[str]:
    dummy = expand(spec)[0]
    return [*base_row(dummy), *spec.kept_metrics(), "gait_file", "started_utc",
            "finished_utc", "run_wall_s", "worker"]


@dc.dataclass
class StudyOutcome:
    total: int
    skipped: int
    executed: int
    failed: int
    wall_time_s: float
    results: Path

    @property
    def runs_per_minute(self) -> float:
        return 60.0 * self.executed / self.wall_time_s if self.wall_time_s > 0 else 0.0


def pending_runs(spec: StudySpec, table: ResultsTable, retry_failed: bool) -> list[RunConfig]:
    done = table.latest()
    keep = {"ok"} if retry_failed else {"ok", "error"}
    return [r for r in expand(spec) if done.get(r.run_id, {}).get("status") not in keep]


class _Feeder:
    """Keeps as many tasks in the cluster as it has threads; the rest wait on the client.

    Dask sends a task to a worker as soon as it is ready, so a worker holds
    queued tasks besides the one it runs; a run that kills its worker would
    take them with it (each marked KilledWorker). Submitting only when a thread
    is free keeps one task per thread, and the scheduler gives it to the idle one.
    A subject's runs are queued when its gait is done (ahead of other gaits).
    """

    def __init__(self, client, spec: StudySpec, runs: list[RunConfig]):
        from collections import deque

        from distributed import as_completed

        self.client, self.token = client, uuid.uuid4().hex[:8]
        self.gait_config = spec.gait_config or None
        self.by_subject: dict[tuple[float, float], list[RunConfig]] = {}
        for r in runs:
            self.by_subject.setdefault(r.subject, []).append(r)
        self.waiting = deque(("gait", s) for s in self.by_subject)
        self.live: dict = {}
        self.done = as_completed()

    def fill(self) -> None:
        threads = max(1, sum(self.client.nthreads().values()))
        while self.waiting and len(self.live) < threads:
            kind, item = self.waiting.popleft()
            if kind == "gait":
                future = self.client.submit(subject_gait_file, *item, self.gait_config,
                                            key=f"gait-{item[0]:.3f}-{item[1]:.1f}-{self.token}",
                                            pure=False)
            else:
                future = self.client.submit(execute_run, *item, pure=False,
                                            key=f"run-{item[0].run_id}-{self.token}")
            self.live[future] = (kind, item)
            self.done.add(future)

    def rows(self):
        """Yields the row of every run as it finishes (a failed gait: all its runs)."""
        self.fill()
        while self.live:
            future = next(self.done)
            kind, item = self.live.pop(future)
            if kind == "run":
                yield _row_of(future, item[0])
            elif future.status == "finished":
                gait = future.result()
                self.waiting.extendleft(("run", (r, gait))
                                        for r in reversed(self.by_subject[item]))
            else:
                error = future.exception()
                yield from (error_row(r, error) for r in self.by_subject[item])
            future.release()
            self.fill()

    def cancel(self) -> None:
        for future in self.live:
            future.cancel()


def run_study(spec: StudySpec, table: ResultsTable, client, retry_failed: bool = False,
              progress: bool = True) -> StudyOutcome:
    """Runs the pending runs on ``client``'s cluster, appending their rows as they finish.

    One gait task per subject goes first; its runs follow when it is done, with
    its gait file (see ``_Feeder``).
    """
    from tqdm import tqdm

    runs = pending_runs(spec, table, retry_failed)
    total = len(expand(spec))
    t0 = time.perf_counter()
    feeder = _Feeder(client, spec, runs)
    bar = tqdm(total=len(runs), unit="run", desc=spec.name, disable=not progress,
               file=sys.stderr)
    failed = 0
    try:
        for row in feeder.rows():
            failed += row["status"] != "ok"
            table.append(row)
            bar.update(1)
            bar.set_postfix(failed=failed)
    finally:
        bar.close()
        feeder.cancel()
    return StudyOutcome(total, total - len(runs), len(runs), failed,
                        time.perf_counter() - t0, table.path)


def _row_of(future, run: RunConfig) -> dict:
    if future.status == "finished":
        return future.result()
    return error_row(run, future.exception())
