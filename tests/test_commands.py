"""``compare`` and ``robustness`` as a user runs them, on one step."""

from __future__ import annotations

import json

from drake_prosthesis.cli import main


def test_compare_runs_every_variant_and_reports_the_claims(tmp_path, capsys):
    """paper-sim on one step: a table, the claims with PASS/FAIL, a log and summary per
    variant and the figures; the exit code is 1 while a claim fails (at 1 kHz
    ID-CLF-QP+F_est does not walk)."""
    code = main(["compare", "--scenario", "paper-sim", "--steps", "1", "--out", str(tmp_path),
                 "--no-progress"])
    out = capsys.readouterr().out
    folder = tmp_path / "paper-sim"
    data = json.loads((folder / "compare.json").read_text())
    variants = ("pd", "id-clf-qp", "id-clf-qp-ff", "id-clf-qp-fest", "id-clf-qp-fest-ri")
    assert set(data["summaries"]) == set(variants)
    for name in variants:
        assert (folder / f"{name}.npz").stat().st_size > 0
        assert json.loads((folder / f"{name}.json").read_text())["controller"] == name
    claims = {c["text"]: c for c in data["claims"]}
    assert claims["id-clf-qp-ff walks 1 steps"]["passed"]
    assert claims["id-clf-qp-ff rms_stance_knee_deg <= 0.5"]["passed"]
    assert not claims["id-clf-qp-fest walks 1 steps"]["passed"]
    assert claims["id-clf-qp-fest-ri walks 1 steps"]["passed"]
    assert code == (0 if all(c["passed"] for c in data["claims"]) else 1) == 1
    assert "[PASS] id-clf-qp-ff walks 1 steps" in out
    assert "clf_closed_loop_met_fraction" in (folder / "compare.txt").read_text()
    assert list(folder.glob("*.png")) or list(folder.glob("*.svg"))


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
