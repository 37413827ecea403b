"""Paper Fig. 3: the optimized outputs of a gait solve against the human data."""

from __future__ import annotations

import io

import numpy as np

from drake_prosthesis.gait_design.optimization import OUTPUTS, GaitSolution, human_targets
from drake_prosthesis.gait_design.verification import dense_outputs


def fit_figure_png(sol: GaitSolution) -> bytes:
    """Paper Fig. 3: optimized outputs (blue) against the human data (black)."""
    import matplotlib  # optional and heavy: only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    titles = {"left_hip": "human left hip", "left_knee": "human left knee",
              "right_hip": "human right hip (prosthesis side)",
              "prosthesis_knee": "prosthesis knee"}
    fig, axes = plt.subplots(2, 2, figsize=(9.0, 6.0), sharex=True)
    for ds in sol.domains:
        s, ya, yd = dense_outputs(sol, ds)
        percent = ds.spec.start_percent + 50.0 * s
        data = human_targets(sol.human, ds.spec, s)
        knots = ds.spec.start_percent + 50.0 * ds.times / ds.duration
        for i, name in enumerate(OUTPUTS):
            ax = axes.flat[i]
            ax.plot(percent, np.degrees(data[:, i]), color="black", lw=1.5,
                    label="human data" if ds.name == "ps" else None)
            ax.plot(percent, np.degrees(yd[:, i]), color="tab:blue", lw=1.5,
                    label="optimized (Bezier)" if ds.name == "ps" else None)
            ax.plot(knots, np.degrees(ds.q[:, ds.model.q_index(name)]), ".", color="tab:blue",
                    ms=4)
    for i, name in enumerate(OUTPUTS):
        ax = axes.flat[i]
        ax.axvspan(50.0, 100.0, color="0.92", zorder=0)
        ax.set_title(titles[name], fontsize=10)
        ax.set_xlim(0.0, 100.0)
        ax.grid(alpha=0.3)
        if i % 2 == 0:
            ax.set_ylabel("angle (deg)")
        if i >= 2:
            ax.set_xlabel("gait cycle (%)   ps | pns (shaded)")
    axes.flat[0].legend(fontsize=8, loc="best")
    fig.suptitle(f"Optimized outputs vs human data ({sol.human.source})", fontsize=11)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()
