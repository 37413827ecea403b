"""``drake-prosthesis stability`` and ``stability-report``: the Poincaré certificate
of a scenario's closed-loop gait (``stability``), its table and eigenvalue plot."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_json, write_text


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper-sim")
    p.add_argument("--controller", default=None)
    p.add_argument("--config", type=Path, default=None, help="YAML overriding scenario fields")
    p.add_argument("--steps-to-converge", type=int, default=10,
                   help="steps of the run whose last section crossing starts Newton (even)")
    p.add_argument("--subject-height", type=float, default=None, help="a study subject (m)")
    p.add_argument("--subject-mass", type=float, default=None, help="a study subject (kg)")
    p.add_argument("--step", type=float, default=1e-2,
                   help="central-difference step (rad; x10 in rad/s, x1000 in N)")
    p.add_argument("--newton-iterations", type=int, default=4)
    p.add_argument("--chord", action="store_true",
                   help="Newton on the Jacobian at xi0 (no Broyden update)")
    p.add_argument("--polish", type=int, default=2,
                   help="Newton steps with the Jacobian taken again at the best iterate")
    p.add_argument("--start-from", type=Path, default=None,
                   help="a previous result (JSON): Newton starts from its xi* (cached)")
    p.add_argument("--jacobian-from-start", action="store_true",
                   help="with --start-from: Newton's first Jacobian is the result's (cached; "
                        "the certificate's is estimated again where Newton ends)")
    p.add_argument("--max-newton-step", type=float, default=float("inf"),
                   help="Newton's trust radius (scaled): longer steps are shortened to it")
    p.add_argument("--jacobian", choices=("central", "forward", "regression", "real-loop"),
                   default="central",
                   help="central (or forward) differences at step, or a least-squares fit "
                        "over a cloud of --samples points at radius --step; real-loop: the "
                        "fit over real-loop strides (tick phase and held state carried, "
                        "--samples starts at radius --step, --real-loop-strides each)")
    p.add_argument("--real-loop-strides", type=int, default=4,
                   help="with --jacobian real-loop: strides each start is followed")
    p.add_argument("--restart-check", type=int, default=0, metavar="N",
                   help="only measure the restart's error: from the run's crossings after "
                        "--steps-to-converge steps, N strides, the map's restart and the "
                        "real-loop restart (carried state) against the run's next crossing")
    p.add_argument("--samples", type=int, default=0,
                   help="the regression's samples (0: 3 per coordinate)")
    p.add_argument("--seed", type=int, default=0, help="the regression cloud's seed")
    p.add_argument("--check-only", action="store_true",
                   help="with --jacobian-from-start and --newton-iterations 0: the cached "
                        "Jacobian kept, only the prediction check run")
    p.add_argument("--prior", choices=("state", "held"), default="state",
                   help="a last-stance prior: a section coordinate, or held at the run's value")
    p.add_argument("--validate-strides", type=int, default=6,
                   help="strides of the prediction check (0: none)")
    p.add_argument("--validate-size", type=float, default=5e-2,
                   help="the check's perturbation along the dominant eigenvector (scaled)")
    p.add_argument("--out", type=Path, default=Path("out/stability"))


def add_continuation_arguments(p: argparse.ArgumentParser) -> None:
    add_arguments(p)
    p.add_argument("--parameter", required=True,
                   help="a dotted config field, e.g. human.kd or prosthesis.epsilon")
    p.add_argument("--values", required=True,
                   help="comma-separated values, followed in order (each fixed point starts "
                        "the next Newton)")
    p.add_argument("--beyond", type=int, default=1,
                   help="values followed past the first |lambda_max| > 1 (the check runs "
                        "at the first)")


def run_continuation(args) -> int:
    from drake_prosthesis.experiments.continuation import follow
    from drake_prosthesis.experiments.continuation import format_table as family_table

    config = load_config(args)
    options = _options(args)
    start_from, initial_jacobian = _cached(args)
    try:
        values = [float(v) for v in args.values.split(",") if v.strip()]
    except ValueError:
        raise UserError(f"--values must be comma-separated numbers, not '{args.values}'") \
            from None
    if args.beyond < 1:
        raise UserError("--beyond must be >= 1")
    name = f"{config.name}_{config.controller}_{args.parameter}"
    print(f"continuation of {name} over {values}")
    result = follow(config, args.parameter, values, options, start_from=start_from,
                    initial_jacobian=initial_jacobian, beyond=args.beyond)
    result.update(case=name, command=" ".join(["drake-prosthesis", *sys.argv[1:]]),
                  options=vars(options))
    write_json(args.out / f"{name}.json", result)
    text = family_table(result)
    write_text(args.out / f"{name}.md", text)
    print(text, end="")
    print(f"wrote {args.out / name}.json, .md")
    return 0


def _options(args):
    from drake_prosthesis.experiments.stability import StabilityOptions

    options = StabilityOptions(steps_to_converge=args.steps_to_converge, step=args.step,
                               newton_iterations=args.newton_iterations, prior=args.prior,
                               validate_strides=args.validate_strides,
                               validate_size=args.validate_size, broyden=not args.chord,
                               polish=args.polish, max_newton_step=args.max_newton_step,
                               jacobian=args.jacobian, samples=args.samples, seed=args.seed,
                               keep_cached_jacobian=args.check_only,
                               real_loop_strides=args.real_loop_strides)
    if args.check_only and not (args.jacobian_from_start and args.newton_iterations == 0):
        raise UserError("--check-only needs --jacobian-from-start and --newton-iterations 0")
    options.validate()
    if options.polish < 0:
        raise UserError("--polish must be >= 0")
    return options


def _cached(args):
    """(ξ* of --start-from, its Jacobian with --jacobian-from-start), or Nones."""
    start_from = initial_jacobian = None
    if args.jacobian_from_start and args.start_from is None:
        raise UserError("--jacobian-from-start needs --start-from")
    if args.start_from is not None:
        if not args.start_from.is_file():
            raise UserError(f"--start-from: no such file {args.start_from}")
        try:
            cached = json.loads(args.start_from.read_text())
            start_from = np.array(cached["xi_star"], float)
            if args.jacobian_from_start:
                if cached["xi_star"] != cached["xi0"] and cached["jacobian_at"] == "xi0":
                    raise UserError(f"--jacobian-from-start: {args.start_from}'s Jacobian is "
                                    "at its xi0, not at its xi*")
                initial_jacobian = np.array(cached["jacobian"], float)
        except (ValueError, KeyError, TypeError) as e:
            raise UserError(f"--start-from {args.start_from}: not a stability result "
                            f"({e})") from None
    return start_from, initial_jacobian


def add_report_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", type=Path, help="the directory 'stability' wrote into")


def case_name(scenario: str, controller: str, height: float | None, mass: float | None) -> str:
    subject = f"_{height:g}m_{mass:g}kg" if height is not None else ""
    return f"{scenario}_{controller}{subject}"


def load_config(args):
    from drake_prosthesis.sim.scenarios import load_scenario

    config = load_scenario(args.scenario, args.config, args.controller)
    if (args.subject_height is None) != (args.subject_mass is None):
        raise UserError("--subject-height and --subject-mass go together")
    if args.subject_height is not None:
        from drake_prosthesis.study.gaits import local_gait_file, subject_gait_file
        from drake_prosthesis.study.runner import params_file

        if not (args.subject_height > 0 and args.subject_mass > 0):
            raise UserError("--subject-height and --subject-mass must be > 0")
        config.params_file = params_file(args.subject_height, args.subject_mass)
        config.gait_file = local_gait_file(*subject_gait_file(args.subject_height,
                                                              args.subject_mass))
    return config


def run(args) -> int:
    from drake_prosthesis.experiments.return_map import WalkerFell
    from drake_prosthesis.experiments.stability import certify

    config = load_config(args)
    options = _options(args)
    name = case_name(config.name, config.controller, args.subject_height, args.subject_mass)
    if args.config is not None:
        name += f"_{args.config.stem}"
    if args.jacobian != "central":
        name += f"_{args.jacobian}"
    start_from, initial_jacobian = _cached(args)
    if args.prior == "held" and config.prosthesis.reflected_inertia.prior == "last-stance":
        name += "_prior-held"
    print(f"stability of {name}: stride map on the start of ps, step {args.step:g}")
    if args.restart_check:
        return _run_restart_check(args, config, name)
    if args.jacobian == "real-loop":
        return _run_real_loop(args, config, options, name, start_from)
    try:
        cert = certify(config, options, start_from=start_from,
                       initial_jacobian=initial_jacobian)
    except WalkerFell as e:  # no orbit to certify: the run or a stride of the map fell
        print(f"no certificate for {name}: {e}", file=sys.stderr)
        return 1
    _write_result(args, config, options, name, cert.as_dict())
    print(f"wrote {args.out / name}.json, .png")
    return 0


def _write_result(args, config, options, name: str, cert: dict) -> None:
    """``DIR/<case>.json`` (the case, its subject, options and command, the certificate)
    and ``<case>.png``; prints the table row."""
    result = {"case": name, "scenario": config.name, "controller": config.controller,
              "subject": ([args.subject_height, args.subject_mass]
                          if args.subject_height is not None else None),
              "options": vars(options), "command": " ".join(["drake-prosthesis", *sys.argv[1:]]),
              **cert}
    write_json(args.out / f"{name}.json", result)
    plot_eigenvalues([result], args.out / f"{name}.png")
    print(format_table([result]), end="")


def _run_restart_check(args, config, name) -> int:
    """``--restart-check N`` (``experiments.real_loop.restart_error``)."""
    from drake_prosthesis.experiments.real_loop import check_restart_args, restart_error
    from drake_prosthesis.experiments.return_map import ReturnMap, WalkerFell

    check_restart_args(args.restart_check, args.steps_to_converge // 2)
    P = ReturnMap(config, args.prior)
    try:
        result = restart_error(P, args.restart_check, args.steps_to_converge // 2)
    except WalkerFell as e:
        print(f"no restart check for {name}: {e}", file=sys.stderr)
        return 1
    result.update(case=name, command=" ".join(["drake-prosthesis", *sys.argv[1:]]))
    path = args.out / "restart_check" / f"{name}.json"
    write_json(path, result)
    print(f"wrote {path}")
    return 0


def _run_real_loop(args, config, options, name, start_from) -> int:
    """``--jacobian real-loop`` (``experiments.real_loop.certify_real_loop``)."""
    from drake_prosthesis.experiments.real_loop import certify_real_loop
    from drake_prosthesis.experiments.return_map import WalkerFell

    if start_from is not None or args.newton_iterations not in (0, 4):
        raise UserError("--jacobian real-loop takes no --start-from and makes no Newton "
                        "iterations (the fixed point is the fit's)")
    try:
        cert = certify_real_loop(config, options)
    except WalkerFell as e:
        print(f"no certificate for {name}: {e}", file=sys.stderr)
        return 1
    _write_result(args, config, options, name, cert)
    lo, mid, hi = cert["real_loop"]["bootstrap_5_50_95"]
    print(f"|lambda_max| {cert['lambda_max']:.3f}, bootstrap 5/50/95 % {lo:.3f} / {mid:.3f} / "
          f"{hi:.3f}: {'certified' if hi < 1 else 'not certified'} (95 % bound "
          f"{'<' if hi < 1 else '>='} 1)")
    print(f"wrote {args.out / name}.json, .png")
    return 0


def run_report(args) -> int:
    files = sorted(args.results.glob("*.json"))
    if not files:
        raise UserError(f"no stability results (*.json) in {args.results}")
    results = [json.loads(f.read_text()) for f in files]
    text = format_table(results)
    write_text(args.results / "stability.md", text)
    plot_eigenvalues(results, args.results / "eigenvalues.png")
    print(text, end="")
    print(f"wrote {args.results}/stability.md, eigenvalues.png")
    return 0


def _eig(result: dict) -> np.ndarray:
    return np.array(result["eigenvalues_re"]) + 1j * np.array(result["eigenvalues_im"])


def format_table(results: list[dict]) -> str:
    head = ("| case | stride s (ps + pns) | residual ξ₀ → ξ* (step noise) | Newton | "
            "\\|λ\\| largest three | \\|λ_max\\| | strides to halve (double) | "
            "measured ratio | within 20 % |\n"
            "|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for r in results:
        lam = _eig(r)
        top = ", ".join(f"{abs(x):.3f}" for x in lam[:3])
        v = r.get("validation") or {}
        if "measured_ratio" in v:
            measured = (f"{v['measured_ratio']:.3f} (fit {v['measured_ratio_fit']:.3f}, "
                        f"{v.get('measured_strides', v.get('strides'))} strides)")
            if v.get("fell"):
                measured += (f"; base walked {v.get('base_strides_walked')}, perturbed "
                             f"{v.get('perturbed_strides_walked')} strides, then fell")
        else:
            measured = f"fell: {v['fell']}" if v else "—"
        ok = ("yes" if v.get("within_20_percent") else "no") if "within_20_percent" in v else "—"
        if "within_20_percent" in v:
            ok += f" ({100 * v['relative_error']:.1f} %)"
        noise = (r.get("newton") or {}).get("jacobian_step_noise") or []
        noise_s = f" ({noise[-1]:.2g})" if noise else ""
        rows.append(
            f"| {r['case']} | {r['stride_s']:.4f} ({r['step_s'][0]:.3f} + {r['step_s'][1]:.3f})"
            f" | {r['residual0_scaled']:.2g} → {r['residual_scaled']:.2g}{noise_s} "
            f"| {r['newton_iterations']} | {top} | {r['lambda_max']:.3f} "
            f"| {_halve(r['lambda_max'])} | {measured} | {ok} |")
    commands = [f"- {r['case']}: `{r['command']}`" for r in results if r.get("command")]
    tail = ("\nCommands:\n\n" + "\n".join(commands) + "\n") if commands else ""
    return head + "\n".join(rows) + "\n" + tail


def _halve(lam: float) -> str:
    """Strides to halve a perturbation (|λ| < 1), or to double it (|λ| > 1, in brackets)."""
    if 0 < lam < 1:
        return f"{math.log(0.5) / math.log(lam):.2f}"
    if lam > 1:
        return f"({math.log(2) / math.log(lam):.2f})"
    return "∞"


def plot_eigenvalues(results: list[dict], path: Path) -> None:
    """The eigenvalues of each case's stride-map Jacobian in the unit circle (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 6.0))
    theta = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(theta), np.sin(theta), color="0.3", lw=1)
    markers = "osD^vP*Xh"
    lim = 1.1
    for i, r in enumerate(results):
        lam = _eig(r)
        lim = max(lim, 1.05 * float(np.abs(lam).max()))
        ax.scatter(lam.real, lam.imag, marker=markers[i % len(markers)], s=36, alpha=0.8,
                   label=f"{r['case']} (|λ|max {r['lambda_max']:.3f})")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.set_title("stride-map eigenvalues (start of prosthesis stance)")
    ax.legend(fontsize=7, loc="lower left")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
