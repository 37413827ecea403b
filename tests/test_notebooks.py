"""The worked examples in ``notebooks/`` run from top to bottom (nbclient, the
``python3`` kernel of this environment's ipykernel) and show what they promise."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


def _execute(name: str):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()   # raises CellExecutionError on the first failing cell
    return nb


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


def test_paper_reproduction_shows_the_table_claims_and_figures():
    text, images = _outputs(_execute("paper_reproduction.ipynb"))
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
