"""The paper's figures from run logs (matplotlib, PNG and PDF).

* Fig. 4a — prosthesis stance knee torque of the controller variants;
* Fig. 4b — true against estimated joint-space force, J̄_hᵀλ̄_h + 𝓕, of every force source;
* Fig. 5 (top left) — knee tracking against the phase variable τ.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_prosthesis.control.prosthesis_controller import diagnostic  # noqa: E402

LABELS = {"pd": "PD", "id-clf-qp": "ID-CLF-QP", "id-clf-qp-ff": "ID-CLF-QP+$F_f$",
          "id-clf-qp-ffx": "ID-CLF-QP+$F_f(u_s)$",
          "id-clf-qp-fest": r"ID-CLF-QP+$\mathcal{F}^{est}$",
          "id-clf-qp-fest-ri": r"ID-CLF-QP+$\mathcal{F}^{est}$ (reflected inertia)",
          "id-clf-qp-mo": "ID-CLF-QP+momentum observer",
          "id-clf-qp-mo-ri": "ID-CLF-QP+momentum observer (reflected inertia)",
          "id-clf-qp-lc": "ID-CLF-QP+load cell",
          "id-clf-qp-lc-x": "ID-CLF-QP+load cell ($F_f(u_s)$, reflected inertia)",
          "impedance": "impedance FSM (clinical)"}
#: The runs whose force Fig. 4b draws: every law with a force source of its own.
FORCE_SOURCE_LAWS = ("id-clf-qp-fest", "id-clf-qp-fest-ri", "id-clf-qp-mo", "id-clf-qp-mo-ri",
                     "id-clf-qp-lc", "id-clf-qp-lc-x")
COMPONENTS = ("$x_B$", "$z_B$", r"$\theta_B$", r"$\theta_{pk}$")


def _field(logs, name: str) -> np.ndarray:
    return diagnostic(logs["diagnostics"], name)


def stance_segments(logs) -> list[slice]:
    """Contiguous runs of controller ticks in prosthesis stance."""
    ps = np.round(_field(logs, "domain")) == 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ps.astype(int), [0]])))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a > 5]


def _pick_stance(logs, index: int = 2) -> slice | None:
    segments = stance_segments(logs)
    if not segments:
        return None
    return segments[min(index, len(segments) - 1)]


def _save(fig, out_dir: Path, stem: str) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def fig4a_stance_torque(results: dict, out_dir: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for name, r in results.items():
        seg = _pick_stance(r.logs)
        if seg is None or name == "pd":
            continue
        ax.plot(_field(r.logs, "tau")[seg], r.logs["u_s"][seg, 0], label=LABELS.get(name, name))
    ax.set_xlabel(r"phase variable $\tau$ (-)")
    ax.set_ylabel("stance knee torque $u_s$ (Nm)")
    ax.set_title("Fig. 4a: prosthesis stance knee torque")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, "fig4a_stance_knee_torque")


def fig4b_force_estimate(results, out_dir: Path) -> list[Path]:
    """Each force source's J̄_hᵀλ̄_h + 𝓕 (dashed) against its own run's true
    force (solid, in the same colour) over one stance, against the phase τ.

    ``results``: one run, or {law: run}. The sample a source completes at a
    tick meets the true force of the tick before (``metrics.same_tick_nrmse``)."""
    runs = results if isinstance(results, dict) else {"id-clf-qp-fest": results}
    fig, axes = plt.subplots(len(COMPONENTS), 1, figsize=(5.5, 6.5), sharex=True)
    for j, (name, result) in enumerate(runs.items()):
        logs = result.logs
        seg = _pick_stance(logs)
        if seg is None or seg.start < 1:
            continue
        color = f"C{j}"
        tau = _field(logs, "tau")[seg]
        true = logs["force_truth.joint_space_force"][seg.start - 1:seg.stop - 1]
        est = logs["Jh_T_lambda"][seg] + logs.get("F_socket", logs["F_used"])[seg]
        used = _field(logs, "estimate_available")[seg] > 0
        for i, ax in enumerate(axes):
            ax.plot(tau, true[:, i], "-", color=color, lw=1.0, alpha=0.6,
                    label="true" if i == 0 and j == 0 else None)
            ax.plot(tau[used], est[used, i], "--", color=color, label=(
                LABELS.get(name, name) if i == 0 else None))
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"{COMPONENTS[i]}\n(N or Nm)")
        ax.grid(alpha=0.3)
    axes[0].set_title(r"Fig. 4b: $\bar J_h^T\bar\lambda_h + \mathcal{F}$: true (solid) "
                      "vs each source (dashed)", fontsize=9)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=6)
    axes[-1].set_xlabel(r"phase variable $\tau$ (-)")
    return _save(fig, out_dir, "fig4b_force_estimate")


def force_source_runs(results: dict) -> dict:
    """The runs of ``results`` with a force source of their own (Fig. 4b)."""
    return {n: r for n, r in results.items() if n in FORCE_SOURCE_LAWS}


def fig5_knee_tracking(results: dict, out_dir: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(5, 3.2))
    desired_drawn = False
    for name, r in results.items():
        seg = _pick_stance(r.logs)
        if seg is None:
            continue
        tau = _field(r.logs, "tau")[seg]
        yd = _field(r.logs, "y_desired")[seg]
        actual = yd + _field(r.logs, "y")[seg]
        if not desired_drawn:
            ax.plot(tau, np.degrees(yd), "k", lw=2, label="desired")
            desired_drawn = True
        ax.plot(tau, np.degrees(actual), label=LABELS.get(name, name))
    ax.set_xlabel(r"phase variable $\tau$ (-)")
    ax.set_ylabel("prosthesis knee angle (deg)")
    ax.set_title("Fig. 5 (top left): stance knee tracking")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, "fig5_knee_tracking")


def _shade_swing(ax, t: np.ndarray, domain: np.ndarray) -> None:
    swing = (np.round(domain) == 1).astype(int)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], swing, [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color="0.9", lw=0)


def fig5_hardware_tracking(results: dict, out_dir: Path, window_s: float = 3.0) -> list[Path]:
    """Knee tracking against time per stance controller but the simulation-only exact-force
    ones; pns shaded (Fig. 5, hardware)."""
    names = [n for n in results if n not in ("id-clf-qp-ff", "id-clf-qp-ffx")]
    fig, axes = plt.subplots(len(names), 1, figsize=(6, 2.2 * len(names)), sharex=True,
                             squeeze=False)
    for ax, name in zip(axes[:, 0], names, strict=True):
        logs = results[name].logs
        t = logs["t_ticks"]
        keep = t <= t[0] + window_s
        yd = _field(logs, "y_desired")
        _shade_swing(ax, t[keep], _field(logs, "domain")[keep])
        ax.plot(t[keep], np.degrees(yd[keep]), "k", lw=1.5, label="desired")
        ax.plot(t[keep], np.degrees((yd + _field(logs, "y"))[keep]), color="tab:blue",
                label="actual")
        ax.set_ylabel("knee (deg)")
        ax.set_title(f"{LABELS.get(name, name)} in stance", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)   (pns shaded)")
    return _save(fig, out_dir, "fig5_hardware_knee_tracking")


def fig6_clf(result, out_dir: Path, phases: int = 4) -> list[Path]:
    """V̇ against its bound −(γ/ε)V over stance phases, knee torque below (Fig. 6)."""
    logs = result.logs
    # After the first stance (the start-up), or the first ones when a run fell early.
    segments = stance_segments(logs)[1:1 + phases] or stance_segments(logs)[:phases]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6, 4.5), sharex=True)
    t = logs["t_ticks"]
    for i, seg in enumerate(segments):
        solved = _field(logs, "qp_solved")[seg] > 0
        ts = t[seg][solved]
        top.plot(ts, _field(logs, "Vdot")[seg][solved], color="tab:blue",
                 label=r"$\dot V$" if i == 0 else None)
        top.plot(ts, _field(logs, "bound")[seg][solved], color="tab:red",
                 label=r"$-\frac{\gamma}{\varepsilon}V$" if i == 0 else None)
        bottom.plot(t[seg], logs["u_s"][seg, 0], color="tab:blue")
    top.set_ylabel(r"$\dot V$ (1/s)")
    top.set_title("Fig. 6: RES-CLF condition over stance phases")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    bottom.set_ylabel("knee torque $u_s$ (Nm)")
    bottom.set_xlabel("time (s)")
    bottom.grid(alpha=0.3)
    return _save(fig, out_dir, "fig6_clf_condition")


def comparison_figures(results: dict, out_dir: Path) -> list[Path]:
    paths = fig4a_stance_torque(results, out_dir)
    if force_source_runs(results):
        paths += fig4b_force_estimate(force_source_runs(results), out_dir)
    paths += fig5_knee_tracking(results, out_dir)
    paths += fig5_hardware_tracking(results, out_dir)
    if "id-clf-qp-fest" in results:
        paths += fig6_clf(results["id-clf-qp-fest"], out_dir)
    return paths

