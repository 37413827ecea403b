"""The paper's simulation claims (§IV "Simulation Results") as measured numbers.

One run per controller variant over 20 consecutive steps, shared by the
tests (module fixture). The claims that hold in this reproduction are tests;
the ID-CLF-QP+F_est claims do not hold at 1 kHz (see
``test_fixed_force_model_overestimates_torque_authority``) and are reported
as FAIL rows of the compare table instead. ID-CLF-QP+F_est with the human's
inertia reflected at the socket (id-clf-qp-fest-ri, beyond the paper, the
scenario's default) walks at 1 kHz.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import COMPARE_STEPS
from drake_prosthesis.cli import main
from drake_prosthesis.experiments.compare import MID_STANCE, VARIANTS, stance_torque_similarity
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import simulate

STEPS = 20
#: The variants that walk at 1 kHz, run for 20 steps here: the exact-force oracle and
#: paper-sim's default -fest-ri (C1-C4 at the README's scenario). No test here reads a
#: PD walk (PD's rows are compare's and the figures' tests'); the other force sources
#: (issue 16) have their own tests and compare's 2-step test.
WALKS = ("id-clf-qp-ff", "id-clf-qp-fest-ri")
#: The paper's variants that fall in their first step at 1 kHz (the force-blind QP and
#: -fest): a run that falls before its step limit is the same run whatever the limit
#: (the limit only ends a run: ``simulation._stop_monitor``), so their runs are those of
#: the session's ``compare --steps 2`` (``conftest.compare_paper_sim``), which each test
#: reading one checks fell before its 2nd step.
FALL = ("id-clf-qp", "id-clf-qp-fest")


@pytest.fixture(scope="module")
def runs(compare_paper_sim):
    walks = {name: simulate(load_scenario("paper-sim", controller=name, steps=STEPS))
             for name in WALKS}
    return {**walks, **{name: compare_paper_sim.results[name] for name in FALL}}


def _fell_early(run) -> bool:
    """Fell before the shared 2-step runs' limit: the run a 20-step one would be."""
    return run.fell and run.summary["steps_completed"] < COMPARE_STEPS["paper-sim"]


def test_exact_force_controller_walks_20_steps(runs):
    s = runs["id-clf-qp-ff"].summary
    assert not s["fell"], s["fall_message"]
    assert s["steps_completed"] >= STEPS


def test_exact_force_tracks_practically_exactly(runs):
    assert runs["id-clf-qp-ff"].summary["rms_stance_knee_deg"] <= 0.5


def test_force_blind_qp_tracks_terribly(runs):
    assert _fell_early(runs["id-clf-qp"])
    blind, ff = runs["id-clf-qp"].summary, runs["id-clf-qp-ff"].summary
    assert blind["fell"] or blind["rms_stance_knee_deg"] >= 5 * ff["rms_stance_knee_deg"]


def test_exact_force_clf_condition_no_qp_failures_no_torque_violations(runs):
    s = runs["id-clf-qp-ff"].summary
    assert s["clf_condition_met_fraction"] >= 0.95
    assert s["qp_failures"] == 0
    assert s["torque_limit_violations"] == 0


def test_fixed_force_model_overestimates_torque_authority(runs):
    """Why ID-CLF-QP+F_est lags at 1 kHz: with 𝓕 held fixed (eq. 9), the subsystem
    model's ∂ÿ/∂u_s is that of the light prosthesis alone; in the closed loop the
    human's reaction through F_f makes it hundreds of times smaller, so each tick
    corrects only a small fraction of the acceleration error."""
    from drake_prosthesis.experiments.analysis import torque_authority
    ratio = torque_authority(load_scenario("paper-sim"), t=0.05)
    assert ratio.model / ratio.closed_loop > 100


def test_failed_qp_falls_back_to_pd_with_finite_limited_torque(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("prosthesis: {qp_max_iter: 1, qp_fallback_solver: false}\nsteps: 1\n")
    s = simulate(load_scenario("paper-sim", cfg, controller="id-clf-qp-ff"))
    assert s.summary["qp_failures"] > 0
    u = s.logs["u_s"][:, 0]
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 120.0 + 1e-9)
    # Each failure is listed with its tick's time (up to the summary's cap).
    timed = [e["t"] for e in s.summary["fault_events"] if e["event"] == "qp_failed"]
    assert len(timed) == min(s.summary["qp_failures"], len(s.summary["fault_events"]))
    assert timed == sorted(timed) and 0.0 <= timed[0] <= s.summary["sim_time_s"]


def test_unknown_controller_lists_the_valid_ones(capsys):
    assert main(["simulate", "--scenario", "paper-sim", "--controller", "lqr"]) == 2
    err = capsys.readouterr().err
    for name in VARIANTS["paper-sim"]:
        assert name in err


def test_summary_keys_are_stable(runs):
    assert _fell_early(runs["id-clf-qp-fest"])
    s = runs["id-clf-qp-fest"].summary
    for key in ("steps_completed", "fell", "real_time_factor", "rms_stance_knee_deg",
                "rms_tracking_deg", "torque_effort", "clf_condition_met_fraction",
                "relaxation_max", "qp_solves", "qp_failures", "qp_solve_us_median",
                "torque_limit_violations", "force_estimate_nrmse"):
        assert key in s
    assert not math.isnan(s["rms_tracking_deg"]["left_hip"])


def test_measured_clf_decrease_tells_walking_from_falling(runs):
    """The QP's own V̇ meets its CLF row by construction (the force-blind QP that
    falls scores 1.0 on it); the measured tick-to-tick decrease of V does not:
    ID-CLF-QP+F_f meets the rate on most QP ticks (0.69), the force-blind
    ID-CLF-QP almost never (0.008)."""
    assert _fell_early(runs["id-clf-qp"])
    ff, blind = runs["id-clf-qp-ff"].summary, runs["id-clf-qp"].summary
    assert ff["clf_closed_loop_met_fraction"] >= 0.5
    assert blind["clf_closed_loop_met_fraction"] <= 0.1


def test_paper_sim_defaults_to_the_estimated_force_controller_that_walks_with_a_continuous_human():
    config = load_scenario("paper-sim")
    assert config.controller == config.prosthesis.stance == "id-clf-qp-fest-ri"
    assert config.human.rate_hz == 0.0 and config.human.describe() == "continuous"
    hardware = load_scenario("paper-hardware")
    assert hardware.controller == "id-clf-qp-fest-ri"
    assert hardware.prosthesis.reflected_inertia.form == "lumped"
    assert hardware.prosthesis.reflected_inertia.prior == "last-stance"
    assert hardware.prosthesis.hardware.velocity == "drive"


def test_reflected_inertia_controller_walks_at_1khz(runs):
    """Issue 14's must-hold at 1 kHz, ideal sensors, N = 1, continuous human. The
    force NRMSE is the estimate against the true force averaged over the tick it
    measured (0.036 here; against the force a tick later, where the QP uses
    it, 0.22: the torque's own step between ticks dominates that one)."""
    s = runs["id-clf-qp-fest-ri"].summary
    assert s["human_timing"] == "continuous"
    assert not s["fell"] and s["steps_completed"] >= STEPS
    assert s["rms_stance_knee_deg"] <= 0.5
    assert s["clf_condition_met_fraction"] >= 0.95
    assert s["qp_failures"] == 0 and s["torque_limit_violations"] == 0
    assert s["force_estimate_nrmse_tick_mean"] <= 0.05
    assert s["force_estimate_nrmse_same_tick"] <= 0.1


def test_exact_force_consistent_with_the_qps_torque_gives_the_papers_torque(runs,
                                                                         compare_paper_sim):
    """-ffx (F_f(u_s) of the QP's own torque) walks as -ff does, with the same stance
    torque (the paper's F_f under the feedback-linearizing torque is already the one
    the QP's torque produces when the QP reaches ÿ = ν); so C3 of -fest-ri reads the
    same against either: mid-stance within 10 % and correlated >= 0.99.

    -ffx's run is the session's 2-step one (``conftest.compare_paper_sim``; its QP is
    the slowest for OSQP): its one whole stance pairs with the first of -ff's and
    -fest-ri's 20-step runs. The claim is a property of each tick (the two forces give
    one torque wherever the QP reaches ÿ = ν), and one stance has every phase
    0 ≤ τ ≤ 1 of it; -fest-ri's C3 over all 10 stances is against -ff."""
    ff, ffx = runs["id-clf-qp-ff"], compare_paper_sim.results["id-clf-qp-ffx"]
    steps = COMPARE_STEPS["paper-sim"]
    assert not ffx.fell and ffx.summary["steps_completed"] >= steps
    assert ffx.summary["rms_stance_knee_deg"] <= 0.5
    assert stance_torque_similarity(ff, ffx, MID_STANCE).relative <= 0.01
    for ref in (ff, ffx):
        c3 = stance_torque_similarity(ref, runs["id-clf-qp-fest-ri"], MID_STANCE)
        assert c3.relative <= 0.1 and c3.correlation >= 0.99
    assert stance_torque_similarity(ff, runs["id-clf-qp-fest-ri"]).stances == STEPS // 2
