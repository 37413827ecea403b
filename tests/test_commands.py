"""``compare`` and ``robustness`` as a user runs them, on one step."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import COMPARE_STEPS
from drake_prosthesis.cli import main
from drake_prosthesis.control.prosthesis_controller import Diagnostics, diagnostics_fields
from drake_prosthesis.experiments.compare import (
    N_TABLE,
    N_TABLE_KEYS,
    VARIANTS,
    stance_torque_similarity,
    variant_configs,
    write_claims,
)
from drake_prosthesis.experiments.reproduce import _saved_runs
from drake_prosthesis.sim.simulation import SimulationResult


def test_compare_runs_every_variant_and_reports_the_claims(compare_paper_sim, tmp_path):
    """paper-sim on two steps (the session's run, ``conftest.compare_paper_sim``): a table,
    the claims with PASS/FAIL, a log and summary per variant and the figures; the exit
    code is 1 exactly when a claim fails."""
    code, out, folder = (compare_paper_sim.code, compare_paper_sim.printed,
                         compare_paper_sim.folder)
    steps = COMPARE_STEPS["paper-sim"]
    data = json.loads((folder / "compare.json").read_text())
    variants = VARIANTS["paper-sim"]
    assert list(compare_paper_sim.results) == list(variants)
    assert set(data["summaries"]) == set(variants)
    for name in variants:
        assert (folder / f"{name}.npz").stat().st_size > 0
        assert json.loads((folder / f"{name}.json").read_text())["controller"] == name
    claims = {c["text"]: c for c in data["claims"]}
    assert claims[f"id-clf-qp-ff walks {steps} steps"]["passed"]
    assert claims["id-clf-qp-ff rms_stance_knee_deg <= 0.5"]["passed"]
    assert not claims[f"id-clf-qp-fest walks {steps} steps"]["passed"]
    assert claims[f"id-clf-qp-fest-ri walks {steps} steps"]["passed"]
    assert code == (0 if all(c["passed"] for c in data["claims"]) else 1) == 1
    assert f"[PASS] id-clf-qp-ff walks {steps} steps" in out
    assert out.startswith((folder / "compare.txt").read_text())
    # C3 against both exact forces: F_f under the FL torque (-ff), and consistent with
    # the QP's own torque (-ffx); each with the RMS in Nm and the correlation.
    for ref in ("-ff", "-ffx"):
        c3 = claims[f"stance torques of {ref} and id-clf-qp-fest-ri differ <= 5% RMS"]
        assert 0 <= c3["value"] < 1 and "Nm, correlation" in c3["detail"]
    assert "clf_closed_loop_met_fraction" in (folder / "compare.txt").read_text()
    assert list(folder.glob("*.png")) or list(folder.glob("*.svg"))
    # reproduce's claims part, from the saved runs (C3 reads their torque logs), writes
    # what compare printed.
    write_claims("paper-sim", _saved_runs(folder.parent, "paper-sim", list(variants)),
                 tmp_path / "again", steps)
    assert (tmp_path / "again" / "compare.txt").read_text() == (folder / "compare.txt").read_text()


def _walk(stance_ticks: list[int], offset: float = 0.0) -> SimulationResult:
    """Logs of a walk whose stances last ``stance_ticks`` ticks (τ from 0 to 1 in each,
    20 swing ticks between) with the knee torque 50 sin(2πτ) + 20 τ + ``offset``."""
    rows, u = [], []
    for n in stance_ticks:
        phases = [(0.0, tau) for tau in np.linspace(0.0, 1.0, n)] + [(1.0, 0.5)] * 20
        for domain, tau in phases:
            d = Diagnostics(np.zeros(len(diagnostics_fields())))
            d.domain, d.tau = domain, tau
            rows.append(d[:])
            u.append(50 * np.sin(2 * np.pi * tau) + 20 * tau + offset)
    return SimulationResult({}, {"diagnostics": np.array(rows), "u_s": np.array(u)[:, None]})


def test_torque_similarity_compares_stances_at_equal_phase():
    """C3 at equal τ: a walk whose stances last 20 % longer (the same torque against τ)
    is the same input; a constant offset of 5 Nm is an RMS difference of 5 Nm. Tick by
    tick, the slower walk would already differ within the first stance."""
    ref = _walk([200, 210, 220])
    slower = stance_torque_similarity(ref, _walk([240, 252, 264]))
    assert slower.stances == 3 and slower.samples == 630
    assert slower.rms_nm < 0.01 and slower.correlation > 0.99999
    shifted = stance_torque_similarity(ref, _walk([200, 210, 220], offset=5.0))
    assert shifted.rms_nm == pytest.approx(5.0) and shifted.correlation == pytest.approx(1.0)
    mid = stance_torque_similarity(ref, _walk([200, 210, 220], offset=5.0), (0.25, 0.75))
    assert mid.samples == pytest.approx(630 / 2, abs=6)


def test_compare_on_paper_hardware_prints_the_estimator_n_table(compare_paper_hardware):
    """paper-hardware on one step (the session's run, ``conftest.compare_paper_hardware``):
    the N table has a column per N of ``N_TABLE`` (N = 10 is the main -fest-ri run) and a
    row per key; the N runs stay out of the claims and the main table."""
    out, folder = compare_paper_hardware.printed, compare_paper_hardware.folder
    assert out.startswith((folder / "compare.txt").read_text())
    table = (folder / "compare.txt").read_text()
    table = table[table.index("estimator N table"):].splitlines()
    assert [f"N = {n}" for n in N_TABLE["paper-hardware"]] == [
        c.strip() for c in table[1].split("  ") if c.strip()]
    rows = {line.split()[0]: line.split()[1:] for line in table[2:]}
    assert list(rows) == list(N_TABLE_KEYS)
    assert all(len(cells) == len(N_TABLE["paper-hardware"]) for cells in rows.values())
    ten = json.loads((folder / "id-clf-qp-fest-ri.json").read_text())
    assert float(rows["rms_stance_knee_deg"][2]) == float(f"{ten['rms_stance_knee_deg']:.4g}")
    one = json.loads((folder / "id-clf-qp-fest-ri@N=1.json").read_text())
    assert float(rows["rms_stance_knee_deg"][0]) == float(f"{one['rms_stance_knee_deg']:.4g}")
    assert one["rms_stance_knee_deg"] != ten["rms_stance_knee_deg"]   # N changes the run
    assert out.index("estimator N table") > out.index("[PASS]")
    assert "@N=" not in out[:out.index("estimator N table")]
    names = list(variant_configs("paper-hardware", COMPARE_STEPS["paper-hardware"],
                                 estimator_ns=N_TABLE["paper-hardware"]))
    # The report page: a row per claim, the provenance of every run's config.
    page = (folder / "index.html").read_text()
    claims = json.loads((folder / "compare.json").read_text())["claim_rows"]
    assert page.count("<tr class='claim ") == len(claims) > 0
    assert set(json.loads((folder / "provenance.json").read_text())["configs"]) == set(names)


def test_robustness_runs_the_cases_and_writes_the_table(tmp_path, capsys):
    """paper-hardware on one step, two controllers, three cases (model error, noise)."""
    cases = "nominal,prosthesis mass x1.2,encoder + IMU noise"
    code = main(["robustness", "--scenario", "paper-hardware", "--steps", "1",
                 "--controllers", "pd,id-clf-qp-fest", "--cases", cases, "--out", str(tmp_path),
                 "--no-progress"])
    assert code == 0
    out = capsys.readouterr().out
    data = json.loads((tmp_path / "robustness.json").read_text())
    assert data["scenario"] == "paper-hardware" and data["steps"] == 1
    assert list(data["runs"]) == cases.split(",")
    for row in data["runs"].values():
        assert set(row) == {"pd", "id-clf-qp-fest"}
        for controller, summary in row.items():
            assert summary["controller"] == controller
    # The PD baseline walks its step in every case (at 200 Hz ID-CLF-QP+F_est does not).
    for case in data["runs"].values():
        assert case["pd"]["steps_completed"] == 1 and not case["pd"]["fell"]
    noisy = data["runs"]["encoder + IMU noise"]["pd"]["rms_stance_knee_deg"]
    assert noisy != data["runs"]["nominal"]["pd"]["rms_stance_knee_deg"]
    table = (tmp_path / "robustness.txt").read_text()
    assert "prosthesis mass x1.2" in table and "1/1" in table
    assert "robustness on paper-hardware" in out


def test_robustness_rejects_an_unknown_case(tmp_path, capsys):
    assert main(["robustness", "--cases", "earthquake", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown case 'earthquake'" in err and len(err.splitlines()) == 1


def test_a_recovery_claim_with_no_stance_off_the_trajectory_is_not_applicable():
    """C6 (recovering within a stance that starts off the trajectory) cannot pass or fail
    on a run whose stances all start on it: N/A, and not counted against the exit code."""
    from types import SimpleNamespace

    from drake_prosthesis.experiments.compare import format_claims, paper_hardware_claims

    def run(**summary):
        base = dict(steps_completed=20, fell=False, rms_stance_knee_deg=1.0,
                    clf_condition_met_fraction=1.0, qp_failures=0, torque_limit_violations=0)
        return SimpleNamespace(summary={**base, **summary})

    def recovery_claim(fest_ri):
        results = {"pd": run(rms_stance_knee_deg=2.0), "id-clf-qp": run(rms_stance_knee_deg=50.0),
                   "id-clf-qp-fest-ri": fest_ri}
        return [c for c in paper_hardware_claims(results, 20) if "recover" in c.text
                or "off the trajectory" in c.text][0]

    none = recovery_claim(run(stances_starting_off_trajectory=0))
    assert none.passed is None and "[N/A ]" in format_claims([none])
    recovered = recovery_claim(run(stances_starting_off_trajectory=2,
                                   stance_recovery_fraction_max=0.1))
    assert recovered.passed is True
    never = recovery_claim(run(stances_starting_off_trajectory=2,
                               stance_recovery_fraction_max=1.0))
    assert never.passed is False
    fell = recovery_claim(run(stances_starting_off_trajectory=0, fell=True, steps_completed=3))
    assert fell.passed is False
