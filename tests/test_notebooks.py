"""The worked examples in ``notebooks/`` run from top to bottom (nbclient, the
``python3`` kernel of this environment's ipykernel) and show what they promise."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from conftest import COMPARE_STEPS

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


def _execute(name: str, setup: str | None = None, check: str | None = None):
    """Runs the notebook; ``setup``: code run first in its kernel, ``check``: code run
    last (their cells print nothing and are dropped: the outputs are the notebook's)."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    if setup is not None:
        nb.cells.insert(0, nbformat.v4.new_code_cell(setup))
    if check is not None:
        nb.cells.append(nbformat.v4.new_code_cell(check))
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()   # raises CellExecutionError on the first failing cell
    for index, code in ((-1, check), (0, setup)):
        if code is not None:
            assert not nb.cells[index].outputs, nb.cells[index].outputs
            del nb.cells[index]
    return nb


#: Run first in paper_reproduction's kernel: ``compare.simulate_variants`` answers the
#: notebook's call (paper-sim, its 2 steps, one worker, no extra runs) with the runs the
#: session's ``compare --scenario paper-sim --steps 2`` saved (``load_results``; the
#: round trip is test_figures'); any other call runs as it would. ``SERVED`` counts the
#: calls answered.
SAVED_COMPARE_RUNS = """
import drake_prosthesis.experiments.compare as _compare
from drake_prosthesis.experiments.figures_command import load_results as _load_results

_simulate_variants, SERVED = _compare.simulate_variants, []


def _saved_runs(scenario, steps, workers=1, progress=True, command="compare", rate_hz=None,
                estimator_ns=()):
    if (scenario, steps, workers, rate_hz, tuple(estimator_ns)) == ("paper-sim", {steps}, 1,
                                                                    None, ()):
        SERVED.append(scenario)
        return _load_results({folder!r}, scenario)
    return _simulate_variants(scenario, steps, workers, progress, command, rate_hz,
                              estimator_ns)


_compare.simulate_variants = _saved_runs
"""


def _outputs(nb) -> tuple[str, int]:
    """All text the notebook printed, and how many images it showed."""
    text, images = [], 0
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            assert out.output_type != "error", out
            if out.output_type == "stream":
                text.append(out.text)
            elif "data" in out:
                text.append(out.data.get("text/plain", ""))
                images += "image/png" in out.data
    return "".join(text), images


def _row(text: str, key: str) -> str:
    m = re.search(rf"^{re.escape(key)}\s+(\S+)", text, re.MULTILINE)
    assert m, f"no '{key}' row in the output"
    return m.group(1)


def test_quickstart_walks_two_steps_plots_and_writes_a_replay():
    text, images = _outputs(_execute("quickstart.ipynb"))
    assert "prosthesis_controller" in text and "ProsthesisController" in text
    assert _row(text, "steps_completed") == "2" and _row(text, "fell") == "False"
    assert images == 1
    m = re.search(r"replay written: (\S+) \((\d+) kB\)", text)
    assert m and Path(m.group(1)).is_file() and int(m.group(2)) > 100


def test_paper_reproduction_shows_the_table_claims_and_figures(compare_paper_sim):
    """The notebook's own code (``run_compare``: the logs, claims and figures it writes,
    the table and claims it prints, the figures it shows) on the session's paper-sim runs
    (its ``run_compare`` call is compare's: ``conftest.compare_paper_sim``)."""
    setup = SAVED_COMPARE_RUNS.format(steps=COMPARE_STEPS["paper-sim"],
                                      folder=str(compare_paper_sim.folder))
    nb = _execute("paper_reproduction.ipynb", setup, check="assert SERVED == ['paper-sim']")
    text, images = _outputs(nb)
    table = text.splitlines()
    assert all(name in table[0] for name in ("pd", "id-clf-qp", "id-clf-qp-ff",
                                              "id-clf-qp-fest"))
    steps = _row(text, "steps_completed")
    assert steps.isdigit()
    assert "[PASS] id-clf-qp-ff walks 2 steps" in text
    assert text.count("[PASS]") + text.count("[FAIL]") >= 10
    assert images >= 4   # Figs. 4a, 4b, 5 (two), 6


def test_custom_controller_is_swapped_in_and_walks():
    text, images = _outputs(_execute("custom_controller.ipynb"))
    assert "ImpedanceController" in text
    assert _row(text, "steps_completed") == "2" and _row(text, "fell") == "False"
    rms = float(_row(text, "rms_stance_knee_deg"))
    assert 0.0 < rms < 10.0
    assert _row(text, "qp_solves") == "0"   # an impedance law: no QP
    assert images == 1
