"""The ``drake-prosthesis`` command line.

    drake-prosthesis simulate [--scenario passive] [--summary F.json] [--log F.npz] [--html F.html]
    drake-prosthesis models [--params FILE] [--out DIR]
    drake-prosthesis diagram [--scenario NAME | --all] [--detail loop|full] [--out DIR]
    drake-prosthesis gait [--data FILE] [--out FILE] [--plot FILE]
    drake-prosthesis figures [--scenario NAME] [--log-dir DIR] [--out DIR] [--steps N]
    drake-prosthesis robustness [--scenario paper-hardware] [--steps 20] [--out DIR]
    drake-prosthesis force-sources [--scenario paper-hardware] [--steps 20] [--out DIR]
    drake-prosthesis rate-analysis [--scenario paper-sim] [--measure] [--steps 4] [--out FILE]
    drake-prosthesis stability [--scenario S] [--controller C] [--steps-to-converge K] [--out DIR]
    drake-prosthesis stability-report DIR
    drake-prosthesis stability-continuation --parameter P --values A,B,.. [stability options]
    drake-prosthesis sweep SPEC.yaml [--workers N | --scheduler ADDRESS] [--resume] [--out DIR]
    drake-prosthesis sweep-report RESULTS [--out DIR]
    drake-prosthesis reproduce [--out DIR] [--workers N] [--quick]
    drake-prosthesis report DIR

User errors (unknown scenario or controller, bad config or parameter file)
print one line and exit with code 2; a run whose walker fell exits with 1
when the scenario counts a fall as a failure.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from drake_prosthesis.common.errors import UserError

REPO = Path(__file__).resolve().parent.parent


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drake-prosthesis", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="run a scenario and write its summary, log and replay")
    s.add_argument("--scenario", default="passive")
    s.add_argument("--controller", default=None)
    s.add_argument("--steps", type=int, default=None,
                   help="stop after this many steps (0: no step limit, run to the time limit)")
    s.add_argument("--config", type=Path, default=None, help="YAML overriding scenario fields")
    s.add_argument("--summary", type=Path, default=None, help="summary JSON to write")
    s.add_argument("--log", type=Path, default=None, help="log .npz to write")
    s.add_argument("--html", type=Path, default=None, help="standalone Meshcat replay to write")
    s.add_argument("--report", type=Path, default=None, metavar="DIR",
                   help="also write the run (summary, log, replay, block diagram) and its "
                        "report page DIR/index.html")
    s.add_argument("--no-progress", action="store_true")

    m = sub.add_parser("models", help="regenerate the URDF models from a parameter file")
    m.add_argument("--params", type=Path, default=None,
                   help="parameter YAML (default: models/params/default.yaml)")
    m.add_argument("--out", type=Path, default=REPO / "models")

    c = sub.add_parser("compare", help="run the controller variants side by side")
    c.add_argument("--scenario", default="paper-sim")
    c.add_argument("--steps", type=int, default=None)
    c.add_argument("--out", type=Path, default=Path("out/compare"))
    c.add_argument("--workers", type=int, default=1,
                   help="run the variants in parallel on this many processes (Dask "
                        "LocalCluster); 1 (default): one after another")
    c.add_argument("--rate-hz", type=float, default=None,
                   help="also run id-clf-qp-fest at this rate (the paper's condition)")
    c.add_argument("--no-progress", action="store_true")

    d = sub.add_parser("diagram", help="write the scenario's block diagram (DOT, SVG)")
    d.add_argument("--scenario", default=None, help="scenario (default: passive)")
    d.add_argument("--all", action="store_true",
                   help="regenerate the diagrams of every named scenario (the committed ones)")
    d.add_argument("--detail", choices=("loop", "full"), default="loop",
                   help="loop: Fig. 2's loop, the Prosthesis one block (its own file); "
                        "full: also every tap and logger, written as NAME-full (default: loop)")
    d.add_argument("--out", type=Path, default=REPO / "diagrams")

    from drake_prosthesis.experiments.figures_command import add_arguments as add_figures_arguments
    add_figures_arguments(sub.add_parser(
        "figures", help="the paper's Figs. 3, 4a, 4b, 5 and 6 from new runs or saved logs"))

    from drake_prosthesis.experiments.robustness import add_arguments as add_robustness_arguments
    add_robustness_arguments(sub.add_parser(
        "robustness", help="stance controllers under model error, a push and sensor noise"))

    from drake_prosthesis.experiments.force_sources import add_arguments as add_force_arguments
    add_force_arguments(sub.add_parser(
        "force-sources", help="eq. 10-12, the momentum observer and the load cell: force "
                              "NRMSE, lag, steps and tracking on paper-hardware"))

    from drake_prosthesis.experiments.rate_command import add_arguments as add_rate_arguments
    add_rate_arguments(sub.add_parser(
        "rate-analysis", help="the estimated-force QP's contraction factor per rate and "
                              "human timing, predicted (and measured)"))

    from drake_prosthesis.experiments.stability_command import (
        add_arguments as add_stability_arguments,
    )
    from drake_prosthesis.experiments.stability_command import (
        add_report_arguments as add_stability_report_arguments,
    )
    add_stability_arguments(sub.add_parser(
        "stability", help="the stride (Poincare) map's fixed point, Jacobian and eigenvalues, "
                          "and the prediction check"))
    add_stability_report_arguments(sub.add_parser(
        "stability-report", help="the stability results' table and eigenvalue plot"))
    from drake_prosthesis.experiments.stability_command import (
        add_continuation_arguments as add_stability_continuation_arguments,
    )
    add_stability_continuation_arguments(sub.add_parser(
        "stability-continuation", help="a stride-map fixed point followed in one parameter: "
                                       "|lambda_max| per value, the check past |lambda| = 1"))

    from drake_prosthesis.gait_design.command import add_arguments as add_gait_arguments
    add_gait_arguments(sub.add_parser(
        "gait", help="optimize the human-like gait from motion capture and write the gait file"))

    from drake_prosthesis.study.command import add_arguments as add_sweep_arguments
    from drake_prosthesis.study.command import add_report_arguments
    add_sweep_arguments(sub.add_parser(
        "sweep", help="a virtual-subject study (subjects x controllers x seeds) on Dask"))
    add_report_arguments(sub.add_parser(
        "sweep-report", help="a study's plots and headline numbers from its results table"))

    from drake_prosthesis.experiments.reproduce import add_arguments as add_reproduce_arguments
    add_reproduce_arguments(sub.add_parser(
        "reproduce", help="every claim and figure of the paper, in resumable parts, and "
                          "the report page"))
    from drake_prosthesis.viz.report import add_arguments as add_page_arguments
    add_page_arguments(sub.add_parser(
        "report", help="one self-contained index.html from a results folder"))
    return p


def _simulate(args) -> int:
    from drake_prosthesis.common.files import failed_path, write_json, write_npz, write_text
    from drake_prosthesis.common.report import format_summary
    from drake_prosthesis.sim.scenarios import load_scenario
    from drake_prosthesis.sim.simulation import simulate

    config = load_scenario(args.scenario, args.config, args.controller, args.steps)
    html = args.html is not None or args.report is not None
    result = simulate(config, html=html, progress=not args.no_progress)
    # A run that failed keeps what it had, beside (not over) earlier outputs.
    where = failed_path if result.failed else Path
    written = []
    if args.summary:
        written.append(write_json(where(args.summary), result.summary))
    if args.log:
        written.append(write_npz(where(args.log), result.logs))
    if args.html and result.html:
        written.append(write_text(where(args.html), result.html))
    if args.report:
        written.append(_simulate_report(args.report, config, result))
    print(format_summary(result.summary))
    if result.failed:
        kept = f"; the run so far is in {', '.join(map(str, written))}" if written else ""
        print(f"error: {result.summary['error']}{kept}", file=sys.stderr)
        return 1
    if result.summary["interrupted"]:
        print("interrupted: the outputs hold the run up to the interruption", file=sys.stderr)
        return 130
    if result.fell:
        print(result.summary["fall_message"], file=sys.stderr)
        return 1 if config.fall_is_failure else 0
    return 0


def _simulate_report(out: Path, config, result) -> Path:
    """simulate --report DIR: the run as compare lays it out (CONTROLLER.json, .npz,
    .html), its config and versions, the block diagram, and DIR/index.html."""
    from drake_prosthesis.common.config_io import dump_typed
    from drake_prosthesis.common.files import failed_path, write_json, write_npz, write_text
    from drake_prosthesis.common.provenance import provenance
    from drake_prosthesis.viz.report import write_report, write_scenario_diagram

    where = failed_path if result.failed else Path
    stem = out / config.controller
    write_npz(where(stem.with_suffix(".npz")), result.logs)
    if result.html:
        write_text(where(stem.with_suffix(".html")), result.html)
    write_json(where(stem.with_suffix(".json")), result.summary)
    write_json(out / "provenance.json", provenance(configs={config.controller:
                                                            dump_typed(config)}))
    write_scenario_diagram(config.name, out / "diagram")
    return write_report(out, f"drake_prosthesis: {config.name}, {config.controller}")


def _models(args) -> int:
    from drake_prosthesis.models.generation import write_models
    from drake_prosthesis.models.params import load_model_params

    params = load_model_params(args.params)
    for path in write_models(params, args.out):
        print(path)
    return 0


def _diagram(args) -> int:
    from drake_prosthesis.sim.diagram import build_diagram
    from drake_prosthesis.sim.scenarios import load_scenario, scenario_names
    from drake_prosthesis.viz.block_diagram import write_block_diagram

    if args.all and args.scenario is not None:
        raise UserError("diagram: give --scenario NAME or --all, not both")
    for name in scenario_names() if args.all else [args.scenario or "passive"]:
        config = load_scenario(name)
        built = build_diagram(config, detail=args.detail)
        stem = config.name if args.detail == "loop" else f"{config.name}-full"
        for path in write_block_diagram(built.diagram, args.out, stem):
            print(path)
    return 0


def _compare(args) -> int:
    from drake_prosthesis.common.provenance import versions
    from drake_prosthesis.experiments.compare import compare_text, run_compare

    started = versions()  # the runs' versions: a commit made while they run is not theirs
    results, claims = run_compare(args.scenario, args.out / args.scenario, args.steps,
                                  progress=not args.no_progress, workers=args.workers,
                                  rate_hz=args.rate_hz)
    _compare_report(args, started)
    print(compare_text(args.scenario, results, claims, args.steps), end="")
    print(f"\nwrote {args.out / args.scenario}/ (compare.txt, compare.json, figures, logs)")
    return 0 if all(c.passed is not False for c in claims) else 1


def _compare_report(args, started: dict) -> None:
    """compare's provenance (every variant's config, the versions ``started`` with)
    and report page."""
    from drake_prosthesis.common.config_io import dump_typed
    from drake_prosthesis.common.files import write_json
    from drake_prosthesis.common.provenance import provenance
    from drake_prosthesis.experiments.compare import N_TABLE, variant_configs
    from drake_prosthesis.viz.report import write_report

    out = args.out / args.scenario
    configs = variant_configs(args.scenario, args.steps, args.rate_hz,
                              estimator_ns=N_TABLE.get(args.scenario, ()))
    record = provenance(configs={k: dump_typed(c) for k, c in configs.items()})
    record["versions"] = started
    write_json(out / "provenance.json", record)
    write_report(out, f"drake_prosthesis compare: {args.scenario}")


def _figures(args) -> int:
    from drake_prosthesis.experiments.figures_command import run

    return run(args)


def _gait(args) -> int:
    from drake_prosthesis.gait_design.command import run

    return run(args)


def _robustness(args) -> int:
    from drake_prosthesis.experiments.robustness import run

    return run(args)


def _force_sources(args) -> int:
    from drake_prosthesis.experiments.force_sources import run

    return run(args)


def _rate_analysis(args) -> int:
    from drake_prosthesis.experiments.rate_command import run
    return run(args)


def _stability(args) -> int:
    from drake_prosthesis.experiments.stability_command import run

    return run(args)


def _stability_report(args) -> int:
    from drake_prosthesis.experiments.stability_command import run_report

    return run_report(args)


def _stability_continuation(args) -> int:
    from drake_prosthesis.experiments.stability_command import run_continuation

    return run_continuation(args)


def _reproduce(args) -> int:
    from drake_prosthesis.experiments.reproduce import run

    return run(args)


def _report(args) -> int:
    from drake_prosthesis.viz.report import run

    return run(args)


def _sweep(args) -> int:
    from drake_prosthesis.study.command import run

    return run(args)


def _sweep_report(args) -> int:
    from drake_prosthesis.study.command import run_report

    return run_report(args)


COMMANDS = {"simulate": _simulate, "compare": _compare, "models": _models, "diagram": _diagram,
            "gait": _gait, "figures": _figures, "robustness": _robustness,
            "rate-analysis": _rate_analysis, "force-sources": _force_sources,
            "stability": _stability, "stability-report": _stability_report,
            "stability-continuation": _stability_continuation, "sweep": _sweep,
            "sweep-report": _sweep_report, "reproduce": _reproduce, "report": _report}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
