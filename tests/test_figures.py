"""``drake-prosthesis figures`` (issue 6): the paper's Figs. 3, 4a, 4b, 5 and 6.

The runs are the session's ``compare --scenario paper-sim --steps 2``
(``conftest.compare_paper_sim``: every controller; id-clf-qp and -fest fall in the
first step, and their figures are still drawn from what they logged): ``figures``
without ``--log-dir`` asks ``simulate_variants`` for exactly those runs (checked
here; that call, and every variant in it, is compare's test's), saves them in
compare's layout and draws them, with a 4-iteration gait optimization for Fig. 3;
then ``figures --log-dir`` draws the same figures from the logs compare saved.
"""

from __future__ import annotations

import argparse
import re

import numpy as np
import pytest

from conftest import COMPARE_STEPS
from drake_prosthesis.cli import main
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.experiments.compare import VARIANTS
from drake_prosthesis.experiments.figures_command import load_results, paper_figures, run_variants

#: Stem → axes: Fig. 3's four outputs, Fig. 4b's four force components, Fig. 5
#: against time: one panel per controller but -ff and -ffx, Fig. 6: V̇ and the torque.
#: compare's paper-sim variants: the paper's, -fest-ri, -ffx, issue 16's force sources and
#: its impedance baseline (a panel of Fig. 5 hardware each but the two exact-force ones).
CONTROLLERS = VARIANTS["paper-sim"]
EXACT_FORCE = ("id-clf-qp-ff", "id-clf-qp-ffx")
EXPECTED_AXES = {"fig3_gait_fit": 4, "fig4a_stance_knee_torque": 1, "fig4b_force_estimate": 4,
                 "fig5_knee_tracking": 1,
                 "fig5_hardware_knee_tracking": len([c for c in CONTROLLERS
                                                     if c not in EXACT_FORCE]),
                 "fig6_clf_condition": 2}


@pytest.fixture(scope="module")
def quick_gait(tmp_path_factory):
    path = tmp_path_factory.mktemp("gait") / "quick.yaml"
    path.write_text("max_iterations: 4\n")
    return path


@pytest.fixture(scope="module")
def made(tmp_path_factory, quick_gait, compare_paper_sim):
    """``figures``' own runs (``run_variants``) with ``simulate_variants`` answered by the
    session's compare runs, for the same call: paper-sim, 2 steps, one worker."""
    import drake_prosthesis.experiments.figures_command as figures_command

    out = tmp_path_factory.mktemp("figures")
    asked = []

    def compare_runs(scenario, steps, workers, progress, command):
        asked.append((scenario, steps, workers, progress, command))
        return dict(compare_paper_sim.results)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures_command, "simulate_variants", compare_runs)
        results = run_variants("paper-sim", COMPARE_STEPS["paper-sim"], out, progress=False)
    assert asked == [("paper-sim", 2, 1, False, "figures")]
    return out, results, paper_figures(results, out, quick_gait, progress=False)


def _check(written, out):
    assert {w.stem: w.axes for w in written} == EXPECTED_AXES
    for w in written:
        assert [p.name for p in w.paths] == [f"{w.stem}.png", f"{w.stem}.pdf"]
        png, pdf = (p.read_bytes() for p in w.paths)
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000, w.stem
        assert pdf[:5] == b"%PDF-" and len(pdf) > 5_000, w.stem
        assert all(p.parent == out for p in w.paths)


def test_figures_from_new_runs(made):
    out, results, written = made
    assert list(results) == list(CONTROLLERS)
    assert results["id-clf-qp-ff"].summary["steps_completed"] == 2
    _check(written, out)
    for name in CONTROLLERS:   # the logs, in compare's layout
        assert (out / f"{name}.npz").stat().st_size > 0 and (out / f"{name}.json").exists()


def test_figures_from_saved_logs_match_the_runs(made, compare_paper_sim, tmp_path, quick_gait,
                                               capsys):
    out, results, _ = made
    for folder in (out, compare_paper_sim.folder):   # figures' layout is compare's
        loaded = load_results(folder, "paper-sim")
        assert list(loaded) == list(CONTROLLERS)
        for name, r in results.items():
            for key in ("steps_completed", "fell", "rms_stance_knee_deg"):
                assert loaded[name].summary[key] == r.summary[key], (name, key)
            assert loaded[name].logs.keys() == r.logs.keys()
            for key, log in r.logs.items():
                assert np.array_equal(loaded[name].logs[key], log), (name, key)
    again = tmp_path / "again"
    # compare's --out (its runs in paper-sim/), as a user passes it
    assert main(["figures", "--log-dir", str(compare_paper_sim.folder.parent), "--out",
                 str(again), "--gait-config", str(quick_gait), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    for stem in EXPECTED_AXES:
        assert (again / f"{stem}.png").stat().st_size > 0 and (again / f"{stem}.pdf").exists()
        assert stem in printed
        assert re.search(rf"{stem} +.*\({EXPECTED_AXES[stem]} axes\)", printed), stem
    assert re.search(r"id-clf-qp-ff +2 steps", printed)


def test_figures_without_logs_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for log_dir in (tmp_path / "empty", tmp_path / "missing"):
        assert main(["figures", "--log-dir", str(log_dir), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: figures:") and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()
    with pytest.raises(UserError, match="knows scenarios"):
        run_variants("passive", 1, None, progress=False)
    args = argparse.Namespace(log_dir=tmp_path, steps=2, scenario="paper-sim")
    from drake_prosthesis.experiments.figures_command import run
    with pytest.raises(UserError, match="--steps"):
        run(args)
