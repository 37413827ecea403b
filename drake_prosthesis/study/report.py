"""``sweep-report``: a study's plots and headline numbers, from its results table.

* ``steps_and_tracking.png``: steps walked and ``rms_stance_knee_deg``
  against height and against weight, one colour per controller (failed runs
  left out; a subject that walked all its steps sits on the dashed line);
* ``walking_fraction.png``: per controller, the fraction of subjects that
  walked every step of the study (``steps_target``, 20 by default);
* ``headline.txt`` / ``headline.json``: per controller, subjects walking all
  steps, the median ``rms_stance_knee_deg`` over its completed runs (fallen
  ones too: the RMS over the stances they walked) and the failed runs.

A subject "walks" for a controller when every run of it with that controller
(all seeds and model-error factors) finished, did not fall and completed
``steps_target`` steps.
"""

import dataclasses as dc
import io
import math
from pathlib import Path

import numpy as np

from drake_prosthesis.common.files import atomic_write_bytes, write_json, write_text
from drake_prosthesis.study.table import read_results


@dc.dataclass
class Headline:
    controller: str
    subjects: int
    subjects_walking: int
    median_rms_stance_knee_deg: float
    runs: int
    failed_runs: int

    @property
    def walking_fraction(self) -> float:
        return self.subjects_walking / self.subjects if self.subjects else 0.0


def _float(value: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def walked(row: dict) -> bool:
    return (row["status"] == "ok" and row["fell"] == "False"
            and _float(row["steps_completed"]) >= _float(row["steps_target"]))


def controllers(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(r["controller"] for r in rows))


def headlines(rows: list[dict]) -> list[Headline]:
    out = []
    for c in controllers(rows):
        mine = [r for r in rows if r["controller"] == c]
        subjects: dict[tuple[str, str], bool] = {}
        for r in mine:
            key = (r["height_m"], r["mass_kg"])
            subjects[key] = subjects.get(key, True) and walked(r)
        rms = [_float(r["rms_stance_knee_deg"]) for r in mine if r["status"] == "ok"]
        rms = [x for x in rms if math.isfinite(x)]
        out.append(Headline(c, len(subjects), sum(subjects.values()),
                            float(np.median(rms)) if rms else math.nan, len(mine),
                            sum(r["status"] != "ok" for r in mine)))
    return out


def format_headlines(items: list[Headline], steps: str) -> str:
    lines = [f"{'controller':<16} {'subjects walking ' + steps + ' steps':>26} "
             f"{'median rms_stance_knee_deg':>27} {'failed runs':>12}"]
    for h in items:
        walking = f"{h.subjects_walking} / {h.subjects} ({100 * h.walking_fraction:.0f} %)"
        lines.append(f"{h.controller:<16} {walking:>26} "
                     f"{h.median_rms_stance_knee_deg:>27.3g} {h.failed_runs:>5} / {h.runs}")
    return "\n".join(lines)


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()


def scatter_figure(rows: list[dict], steps: float) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    fig, axes = plt.subplots(2, 2, figsize=(10.0, 7.0), sharey="row")
    names = controllers(rows)
    for i, c in enumerate(names):
        mine = [r for r in ok if r["controller"] == c]
        shift = (i - (len(names) - 1) / 2) * 0.004
        for col, (axis, spread) in enumerate((("height_m", 1.0), ("mass_kg", 100.0))):
            x = np.array([_float(r[axis]) for r in mine]) + shift * spread
            for row, metric in enumerate(("steps_completed", "rms_stance_knee_deg")):
                y = [_float(r[metric]) for r in mine]
                axes[row, col].plot(x, y, "o", ms=5, alpha=0.7, color=f"C{i}",
                                    label=c if row == col == 0 else None)
    for col, label in enumerate(("height (m)", "weight (kg)")):
        axes[0, col].axhline(steps, color="0.4", ls="--", lw=1)
        axes[1, col].set_xlabel(label)
    axes[0, 0].set_ylabel("steps walked")
    axes[1, 0].set_ylabel("rms_stance_knee_deg")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Virtual subjects: steps walked and stance-knee tracking", fontsize=11)
    fig.tight_layout()
    return _png(fig)


def fraction_figure(items: list[Headline], steps: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    x = np.arange(len(items))
    ax.bar(x, [h.walking_fraction for h in items], color=[f"C{i}" for i in x])
    for i, h in enumerate(items):
        ax.text(i, h.walking_fraction + 0.02, f"{h.subjects_walking}/{h.subjects}",
                ha="center", fontsize=9)
    ax.set_xticks(x, [h.controller for h in items])
    ax.set_ylim(0.0, 1.1)
    ax.set_ylabel(f"fraction of subjects walking {steps} steps")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def write_report(results: Path, out: Path) -> tuple[str, list[Path]]:
    """Writes the plots and the headline table; returns the table's text and the paths."""
    rows = read_results(results)
    targets = sorted({r["steps_target"] for r in rows})
    steps = "/".join(targets)
    items = headlines(rows)
    text = format_headlines(items, steps)
    paths = [
        atomic_write_bytes(out / "steps_and_tracking.png",
                           scatter_figure(rows, _float(targets[-1]))),
        atomic_write_bytes(out / "walking_fraction.png", fraction_figure(items, steps)),
        write_text(out / "headline.txt", text + "\n"),
        write_json(out / "headline.json", {"steps": steps, "controllers": [
            {**dc.asdict(h), "walking_fraction": h.walking_fraction} for h in items]}),
    ]
    return text, paths
