"""``drake-prosthesis figures``: the paper's Figs. 3, 4a, 4b, 5 and 6 as PNG and PDF.

    drake-prosthesis figures [--scenario paper-sim|paper-hardware] [--log-dir DIR]
                             [--out DIR] [--steps N] [--gait-config FILE.yaml]

The run figures (4a, 4b, 5, 6) come either from runs made here (every
controller variant of ``compare``, with a progress bar; their logs are written
to ``--out`` as ``<controller>.npz`` and ``<controller>.json``, the layout
``compare`` writes) or, with ``--log-dir``, from such saved logs. Fig. 3, the
optimized outputs against the human data, is drawn by the plotting function the
gait command uses (``gait_design.fit_figure.fit_figure_png``) from a gait optimization
solved here (``--gait-config`` takes ``GaitOptions`` fields, e.g.
``max_iterations: 4`` for a quick, unconverged look).

A controller that falls still gives the figures whatever it logged.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses as dc
import json
import sys
from pathlib import Path

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import atomic_write_bytes, write_json, write_npz
from drake_prosthesis.common.report import format_summary
from drake_prosthesis.experiments.compare import VARIANTS, simulate_variants
from drake_prosthesis.gait_design.fit_figure import fit_figure_png
from drake_prosthesis.gait_design.mocap import load_human_gait
from drake_prosthesis.gait_design.optimization import GaitProblem
from drake_prosthesis.gait_design.options import load_options
from drake_prosthesis.sim.simulation import SimulationResult


@dc.dataclass
class FigureFile:
    """One figure written: its stem, files and the number of axes it was drawn with."""

    stem: str
    paths: list[Path]
    axes: int


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper-sim", help="paper-sim or paper-hardware")
    p.add_argument("--log-dir", type=Path, default=None,
                   help="draw from the <controller>.npz/.json logs `compare --out` wrote here")
    p.add_argument("--out", type=Path, default=Path("out/figures"))
    p.add_argument("--steps", type=int, default=None, help="steps per run (without --log-dir)")
    p.add_argument("--gait-config", type=Path, default=None,
                   help="YAML of GaitOptions fields for the Fig. 3 gait optimization")
    p.add_argument("--workers", type=int, default=1,
                   help="run the variants in parallel on this many processes (without "
                        "--log-dir); 1 (default): one after another")
    p.add_argument("--no-progress", action="store_true")


def load_results(log_dir: Path, scenario: str | None = None) -> dict[str, SimulationResult]:
    """The runs saved in ``log_dir`` (or ``log_dir/scenario``), keyed by controller,
    in the order of ``compare.VARIANTS`` first."""

    log_dir = Path(log_dir)
    if not log_dir.is_dir():
        raise UserError(f"figures: log directory {log_dir} does not exist")
    if scenario and not list(log_dir.glob("*.npz")) and (log_dir / scenario).is_dir():
        log_dir = log_dir / scenario
    names = sorted(p.stem for p in log_dir.glob("*.npz") if p.with_suffix(".json").exists())
    if not names:
        raise UserError(f"figures: no <controller>.npz with its .json in {log_dir} "
                        "(write them with `drake-prosthesis compare --out DIR`)")
    order = list(VARIANTS.get(scenario or "", ()))
    names.sort(key=lambda n: (order.index(n) if n in order else len(order), n))
    results = {}
    for name in names:
        path = log_dir / f"{name}.npz"
        try:
            with np.load(path, allow_pickle=False) as data:
                logs = {k: data[k] for k in data.files}
            summary = json.loads(path.with_suffix(".json").read_text())
        except (OSError, ValueError) as e:
            raise UserError(f"figures: cannot read the log {path}: {e}") from None
        missing = [k for k in ("t_ticks", "diagnostics", "u_s") if k not in logs]
        if missing:
            raise UserError(f"figures: {path} has no {', '.join(missing)} "
                            "(a controller's log is needed)")
        results[name] = SimulationResult(summary, logs)
    return results


def run_variants(scenario: str, steps: int | None, out_dir: Path | None = None,
                 progress: bool = True, workers: int = 1) -> dict:
    """Every controller variant of ``scenario`` (on ``workers`` processes); logs saved to
    ``out_dir`` as compare does."""
    if steps is not None and steps < 1:
        raise UserError(f"figures: --steps must be at least 1, got {steps}")
    results = simulate_variants(scenario, steps, workers, progress, command="figures")
    if out_dir is not None:
        for name, result in results.items():
            write_npz(out_dir / f"{name}.npz", result.logs)
            write_json(out_dir / f"{name}.json", result.summary)
    return results


@contextlib.contextmanager
def _captured_figures():
    """Keeps the figures that ``plt.close`` is asked to close, to count their axes
    (and save them again); closes them on exit."""
    import matplotlib.pyplot as plt

    kept: list = []
    close = plt.close
    plt.close = lambda fig=None: kept.append(fig if fig is not None else plt.gcf())
    try:
        yield kept
    finally:
        plt.close = close
        for fig in kept:
            close(fig)


def _drawn(draw, *args) -> FigureFile:
    """Runs one of ``viz.figures``' functions; its files and its figure's axes."""
    with _captured_figures() as kept:
        paths = draw(*args)
    return FigureFile(paths[0].stem, list(paths), len(kept[-1].axes))


def fig3_gait_fit(out_dir: Path, gait_config: Path | None = None,
                  progress: bool = True) -> FigureFile:
    """Fig. 3 from a gait optimization solved now, drawn by ``fit_figure_png``."""
    from tqdm import tqdm


    options = load_options(gait_config, None)
    problem = GaitProblem(load_human_gait(None), options)
    bar = tqdm(desc=f"Fig. 3 gait optimization ({options.solver})", unit=" evals",
               disable=not progress, file=sys.stderr)
    try:
        sol = problem.solve(lambda count, _cost: bar.update(count - bar.n))
    finally:
        bar.close()
    if not sol.success:
        print(f"warning: Fig. 3's gait optimization did not converge ({sol.status}); "
              "the figure shows where it stopped", file=sys.stderr)
    stem = "fig3_gait_fit"
    out_dir.mkdir(parents=True, exist_ok=True)
    with _captured_figures() as kept:
        png = fit_figure_png(sol)
        fig = kept[-1]
        pdf = out_dir / f"{stem}.pdf"
        fig.savefig(pdf, metadata={"Creator": None, "Producer": None, "CreationDate": None})
        axes = len(fig.axes)
    return FigureFile(stem, [atomic_write_bytes(out_dir / f"{stem}.png", png), pdf], axes)


def paper_figures(results: dict, out_dir: Path, gait_config: Path | None = None,
                  fig3: bool = True, progress: bool = True) -> list[FigureFile]:
    """Figs. 3, 4a, 4b, 5 (knee tracking against τ and against time) and 6."""
    # matplotlib (heavy) is loaded only when figures are drawn, not by the CLI parser.
    from drake_prosthesis.viz import figures as f

    written = [fig3_gait_fit(out_dir, gait_config, progress)] if fig3 else []
    written.append(_drawn(f.fig4a_stance_torque, results, out_dir))
    estimated = results.get("id-clf-qp-fest")
    if f.force_source_runs(results):
        written.append(_drawn(f.fig4b_force_estimate, f.force_source_runs(results), out_dir))
    written.append(_drawn(f.fig5_knee_tracking, results, out_dir))
    if any(n != "id-clf-qp-ff" for n in results):
        written.append(_drawn(f.fig5_hardware_tracking, results, out_dir))
    if estimated is not None:
        written.append(_drawn(f.fig6_clf, estimated, out_dir))
    return written


def format_written(written: list[FigureFile], results: dict) -> str:

    runs = {name: (f"{r.summary.get('steps_completed')} steps"
                   + (", fell" if r.summary.get("fell") else ""))
            for name, r in results.items()}
    files = {w.stem: ", ".join(str(p) for p in w.paths) + f"  ({w.axes} axes)" for w in written}
    return format_summary(runs) + "\n\n" + format_summary(files)


def run(args) -> int:
    if args.log_dir is not None:
        if args.steps is not None:
            raise UserError("figures: --steps is for new runs, not with --log-dir")
        results = load_results(args.log_dir, args.scenario)
    else:
        results = run_variants(args.scenario, args.steps, args.out, not args.no_progress,
                               args.workers)
    written = paper_figures(results, args.out, args.gait_config, progress=not args.no_progress)
    print(format_written(written, results))
    print(f"\nwrote {sum(len(w.paths) for w in written)} files to {args.out}/")
    return 0
