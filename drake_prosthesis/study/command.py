"""``drake-prosthesis sweep`` and ``sweep-report``: a virtual-subject study on Dask.

    drake-prosthesis sweep SPEC.yaml [--out DIR] [--workers N] [--scheduler ADDRESS]
                           [--resume] [--retry-failed] [--allowed-failures N] [--no-progress]
    drake-prosthesis sweep-report RESULTS [--out DIR]

``sweep`` runs every run of the spec (``study.spec``) on a ``LocalCluster``
of ``--workers`` single-threaded worker processes, or on the cluster at
``--scheduler``; the rows stream into ``DIR/results.csv`` (default
``out/sweeps/<spec name>/``) beside a copy of the spec. ``--resume`` skips
the runs the table holds (``--retry-failed``: except the failed ones).
Exits 1 when a run failed, 2 on bad input, 130 on Ctrl-C (the table keeps
what it had). ``sweep-report`` writes the
study's plots and headline table (``study.report``).
"""

import argparse
import sys
from pathlib import Path

from drake_prosthesis.common.config_io import dump_typed
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_text
from drake_prosthesis.study.report import write_report
from drake_prosthesis.study.runner import columns, run_study
from drake_prosthesis.study.spec import load_spec
from drake_prosthesis.study.table import ResultsTable


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", type=Path, help="study spec YAML (see studies/default.yaml)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: out/sweeps/<spec name>)")
    p.add_argument("--workers", type=int, default=2,
                   help="LocalCluster worker processes, one thread each (default 2)")
    p.add_argument("--scheduler", default=None,
                   help="address of an existing Dask scheduler (instead of a LocalCluster)")
    p.add_argument("--resume", action="store_true", help="skip the runs already in the table")
    p.add_argument("--retry-failed", action="store_true",
                   help="with --resume, run the failed runs again")
    p.add_argument("--allowed-failures", type=int, default=1,
                   help="LocalCluster: times a task may kill its worker before it is "
                        "recorded as failed (Dask's allowed-failures; default 1)")
    p.add_argument("--no-progress", action="store_true")


def add_report_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", type=Path, help="results.csv of a study, or its folder")
    p.add_argument("--out", type=Path, default=None,
                   help="folder of the plots (default: the results' folder)")


def _spec_text(spec) -> str:
    """The spec as YAML, without the fault-injection knob (a resume may drop it)."""
    import dataclasses as dc


    return dump_typed(dc.replace(spec, faults=[]))


def prepare_out(spec, out: Path, resume: bool) -> Path:
    """Creates ``out`` with the spec's copy; a resume must be of the same spec."""

    saved, results = out / "spec.yaml", out / "results.csv"
    text = _spec_text(spec)
    if results.exists() and not resume:
        raise UserError(f"{results} exists: pass --resume to continue it, or another --out")
    if resume and saved.exists() and saved.read_text() != text:
        raise UserError(f"{saved} is another spec: a resumed study must keep its spec")
    write_text(saved, text)
    return results


def _client(args):
    import dask
    from distributed import Client, LocalCluster

    if args.scheduler:
        try:
            return Client(args.scheduler, timeout="10s"), None
        except OSError as e:
            raise UserError(f"cannot reach the Dask scheduler at {args.scheduler}: {e}") from None
    if args.workers < 1:
        raise UserError(f"--workers must be at least 1, got {args.workers}")
    dask.config.set({"distributed.scheduler.allowed-failures": args.allowed_failures})
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0")
    return Client(cluster), cluster


def run(args) -> int:

    if args.retry_failed and not args.resume:
        raise UserError("--retry-failed needs --resume")
    spec = load_spec(args.spec)
    out = args.out or Path("out") / "sweeps" / spec.name
    table = ResultsTable(prepare_out(spec, out, args.resume), columns(spec))
    client, cluster = _client(args)
    try:
        workers = len(client.scheduler_info()["workers"])
        outcome = run_study(spec, table, client, args.retry_failed, not args.no_progress)
    except KeyboardInterrupt:
        print(f"interrupted: {table.path} keeps the {len(table.rows())} rows it had; "
              "--resume continues the study", file=sys.stderr)
        return 130
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    print(f"{outcome.executed} runs on {workers} workers in {outcome.wall_time_s:.1f} s "
          f"({outcome.runs_per_minute:.2f} runs/min); {outcome.skipped} of {outcome.total} "
          f"skipped (already in the table); {outcome.failed} failed")
    print(outcome.results)
    return 1 if outcome.failed else 0


def run_report(args) -> int:

    results = args.results / "results.csv" if args.results.is_dir() else args.results
    text, paths = write_report(results, args.out or results.parent)
    print(text)
    for path in paths:
        print(path, file=sys.stderr)
    return 0
