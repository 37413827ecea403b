"""``reproduce --quick`` and the report page: every part, resumable, one page in a browser.

The page is opened from the file system in Debian's headless Chromium (as the
replay tests do, ``tools.screenshots``): no script error in it or its replays,
every image decoded, every embedded replay's viewer has handled all of its
Meshcat commands, a row per claim, and a screenshot that is not blank. The
browser tests skip only when no Chromium is installed, and never under CI.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import in_ci
from drake_prosthesis.cli import main
from drake_prosthesis.experiments.paper_claims import PAPER_SAYS, claim_id
from drake_prosthesis.experiments.reproduce import LOG, RECORDS, SCENARIOS
from drake_prosthesis.viz.report import (
    MAX_REPLAY_IFRAMES,
    REPLAY_IFRAME_MAX_BYTES,
    embedded_replays,
)
from tools.screenshots import _COUNT_MESHCAT_COMMANDS, HeadlessChromium, find_chromium
from tools.screenshots import meshcat_command_count as commands_in

needs_chromium = pytest.mark.skipif(
    find_chromium() is None and not in_ci(),
    reason="no Chromium: install Debian's `chromium` (apt-get install chromium)")

@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    code = main(["reproduce", "--quick", "--workers", "2", "--out", str(out), "--no-progress"])
    assert code in (0, 1)  # 1: claims failed, as they must on one-step runs
    return out


def _invocations(out: Path) -> list[list[str]]:
    """reproduce.log split by invocation: the lines after each header."""
    runs: list[list[str]] = []
    for line in (out / LOG).read_text().splitlines():
        text = line.split(" ", 1)[1]
        if text.startswith("reproduce "):
            runs.append([])
        else:
            runs[-1].append(text)
    return runs


def _parts(lines: list[str], verb: str) -> set[str]:
    return {re.sub(r" \(.*\)$", "", x.removeprefix(verb + " ")) for x in lines
            if x.startswith(verb + " ")}


def test_quick_reproduce_writes_every_part(quick):
    # Its time (the "under 3 minutes") is measured by
    # `python -m benchmarks --only reproduce`, not asserted here.
    out = quick
    (first,) = _invocations(out)
    assert not _parts(first, "kept")
    ran = _parts(first, "ran")
    for scenario in SCENARIOS:
        assert {f"claims {scenario}", f"figures {scenario}"} <= ran
        compare = json.loads((out / scenario / "compare.json").read_text())
        # A run part per compared run, each with its summary, log and replay.
        for name in compare["summaries"]:
            assert f"run {scenario}/{name}" in ran
            for ext in ("json", "npz", "html"):
                assert (out / scenario / f"{name}.{ext}").stat().st_size > 0
    assert "run paper-sim/id-clf-qp-fest@20000Hz" in ran  # the paper's condition
    assert {"id-clf-qp-fest-ri@N=1", "id-clf-qp-fest-ri@N=5", "id-clf-qp-fest-ri@N=20"} <= {
        p.stem for p in (out / "paper-hardware").glob("*.npz")}
    assert "estimator N table" in (out / "paper-hardware" / "compare.txt").read_text()
    for fig in ("fig3_gait_fit.png", "paper-sim/fig4a_stance_knee_torque.png",
                "paper-sim/fig4b_force_estimate.png", "paper-sim/fig5_knee_tracking.png",
                "paper-sim/fig6_clf_condition.png",
                "paper-hardware/fig5_hardware_knee_tracking.png", "diagram/paper-sim.svg"):
        assert (out / fig).stat().st_size > 1000, fig
    provenance = json.loads((out / "provenance.json").read_text())
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", provenance["versions"]["git_commit"])
    assert provenance["versions"]["drake"]
    assert "paper-sim/id-clf-qp-fest@20000Hz" in provenance["configs"]


def test_the_claims_table_is_every_compare_claim_with_the_paper_words(quick):
    out = quick
    rows = json.loads((out / "claims.json").read_text())["claims"]
    expected = []
    for scenario in SCENARIOS:
        for c in json.loads((out / scenario / "compare.json").read_text())["claims"]:
            expected.append((scenario, c["text"], c["passed"]))
    assert [(r["scenario"], r["text"], r["passed"]) for r in rows] == expected
    assert {r["id"] for r in rows} == set(PAPER_SAYS)  # C1-C7, each measured
    assert all(r["paper"] == PAPER_SAYS[r["id"]] for r in rows)
    text = (out / "claims.txt").read_text()
    assert text.count("\nPASS ") + text.count("\nFAIL ") == len(rows)


def test_claim_ids_follow_the_papers_sections():
    assert claim_id("paper-sim", "id-clf-qp-ff walks 20 steps") == "C1"
    assert claim_id("paper-hardware", "id-clf-qp-fest walks 20 steps") == "C5"
    assert claim_id("paper-sim", "stance torques of -ff and x differ <= 5% RMS") == "C3"
    with pytest.raises(ValueError, match="no paper claim"):
        claim_id("paper-sim", "something else")


def test_rerun_after_an_interruption_redoes_only_the_unfinished_parts(quick, monkeypatch):
    out = quick
    first_commit = json.loads((out / "provenance.json").read_text())["versions"]["git_commit"]
    # A commit made between the two invocations: only the parts redone are its.
    import drake_prosthesis.experiments.reproduce as reproduce_module

    # The commit moves on while the parts run: the invocation's first look is
    # "f…", every later one "e…"; the parts are the invocation's start's.
    new_commit, later = "f" * 40, iter(["f" * 40])
    monkeypatch.setattr(reproduce_module, "versions",
                        lambda: {"git_commit": next(later, "e" * 40)})
    # An interrupted run part (its log gone) and a part whose file was cut short.
    (out / "paper-hardware" / "pd.npz").unlink()
    svg = out / "diagram" / "paper-sim.svg"
    svg.write_bytes(svg.read_bytes()[:100])
    untouched = [out / "paper-sim" / "id-clf-qp-ff.npz", out / "paper-sim" / "compare.json",
                 out / "paper-sim" / "fig5_knee_tracking.png", out / "fig3_gait_fit.png",
                 out / "paper-hardware" / "id-clf-qp.npz"]
    mtimes = {p: p.stat().st_mtime_ns for p in untouched}
    assert main(["reproduce", "--quick", "--out", str(out), "--no-progress"]) in (0, 1)
    last = _invocations(out)[-1]
    assert _parts(last, "ran") == {"run paper-hardware/pd", "claims paper-hardware",
                                   "figures paper-hardware", "diagram"}
    records = {json.loads(p.read_text())["part"] for p in (out / RECORDS).glob("*.json")
               if p.name != "quick_gait.yaml"}
    assert _parts(last, "kept") == records - _parts(last, "ran")
    commits = json.loads((out / "provenance.json").read_text())["part_commits"]
    assert {p for p, c in commits.items() if c == new_commit} == _parts(last, "ran")
    assert {c for p, c in commits.items() if p not in _parts(last, "ran")} == {first_commit}
    header = (out / "index.html").read_text().split("</p>", 1)[0]
    assert first_commit in header and new_commit in header
    assert {p: p.stat().st_mtime_ns for p in untouched} == mtimes
    assert (out / "paper-hardware" / "pd.npz").exists() and svg.stat().st_size > 1000


# --- the page in a browser ----------------------------------------------------------
def _image(png: bytes) -> np.ndarray:
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


_FRAMES = "Array.from(document.querySelectorAll('iframe.replay'))"
#: Each image's alt and whether it loaded whole: decoded, and its bottom tenth drawn
#: opaque on a canvas (a cut-off PNG decodes and has its header's size, but Chromium
#: draws only the rows it had: the rest stay transparent).
_DRAWN = """Promise.all(Array.from(document.images).map(i => i.decode().then(() => {
    const c = document.createElement('canvas');
    c.width = i.naturalWidth; c.height = i.naturalHeight;
    const g = c.getContext('2d'); g.drawImage(i, 0, 0);
    const rows = Math.max(1, Math.floor(c.height / 10));
    const d = g.getImageData(0, c.height - rows, c.width, rows).data;
    let opaque = 0;
    for (let k = 3; k < d.length; k += 4) opaque += d[k] > 0;
    return [i.alt, c.width > 0 && opaque > 0.5 * c.width * rows];
}, () => [i.alt, false])))"""


def _check_page(index: Path, shots: Path) -> dict:
    """Opens the page, waits for every replay; returns what the page shows."""
    html = index.read_text()
    # Nothing from the network: every src and href is data: or a file beside the page.
    for ref in re.findall(r"(?:src|href)='([^']*)'", html):
        assert ref.startswith("data:") or (index.parent / _unquote(ref)).is_file(), ref
    assert "http://" not in html.split("<body>")[0] and "https://" not in html.split("<body>")[0]
    with HeadlessChromium(1280, 900, timeout_s=120) as page:
        page.open(index, before_load=_COUNT_MESHCAT_COMMANDS)
        frames = page.evaluate(f"{_FRAMES}.map(f => f.getAttribute('src'))")
        expected = [commands_in((index.parent / _unquote(src)).read_text()) for src in frames]
        page.wait_for(f"{_FRAMES}.every((f, i) => f.contentWindow.viewer !== undefined && "
                      f"f.contentWindow.__meshcat_commands >= {expected}[i])",
                      "every embedded replay's Meshcat commands", timeout_s=180)
        images = page.evaluate(_DRAWN, await_promise=True)
        claims = page.evaluate("document.querySelectorAll('#claims tbody tr').length")
        top = _image(page.screenshot())
        box = page.evaluate(f"(() => {{ const f = {_FRAMES}[0]; if (!f) return null;"
                            " f.scrollIntoView(); const r = f.getBoundingClientRect();"
                            " return [r.x, r.y, r.width, r.height]; })()")
        replay = None
        if box:
            page.evaluate("new Promise(r => requestAnimationFrame(() => "
                          "requestAnimationFrame(r)))", await_promise=True)
            png = page.screenshot(clip=dict(zip(("x", "y", "width", "height"), box,
                                                strict=True)))
            (shots / f"{index.parent.name}_replay.png").write_bytes(png)
            replay = _image(png)
        (shots / f"{index.parent.name}_top.png").write_bytes(page.screenshot())
        return {"errors": page.errors, "frames": frames, "images": images, "claims": claims,
                "top": top, "replay": replay}


def _unquote(ref: str) -> str:
    import urllib.parse
    return urllib.parse.unquote(ref)


def _not_blank(img: np.ndarray) -> bool:
    """More than a page's background: many colours and real contrast."""
    colours = len(np.unique(img.reshape(-1, 3), axis=0))
    return colours > 50 and img.std() > 20


@needs_chromium
def test_report_page_loads_every_image_and_replay_without_errors(quick, tmp_path):
    out = quick
    shown = _check_page(out / "index.html", tmp_path)
    assert shown["errors"] == [], shown["errors"]
    assert shown["images"] and all(ok for _, ok in shown["images"]), shown["images"]
    alts = {alt for alt, _ in shown["images"]}
    assert {"fig3_gait_fit", "fig4a_stance_knee_torque", "fig6_clf_condition",
            "paper-sim", "paper-sim.prosthesis"} <= alts
    rows = json.loads((out / "claims.json").read_text())["claims"]
    assert shown["claims"] == len(rows)
    # Each run's replay: embedded (as many as the page may), the rest linked.
    replays = [p for s in SCENARIOS for p in (out / s).glob("*.html")]
    assert len(shown["frames"]) == min(MAX_REPLAY_IFRAMES, len(replays))
    assert all(p.stat().st_size <= REPLAY_IFRAME_MAX_BYTES for p in embedded_replays(out))
    html = (out / "index.html").read_text()
    assert html.count("class='replay-link'") == len(replays) - len(shown["frames"])
    assert _not_blank(shown["top"]), f"blank page (see {tmp_path})"
    # The first embedded replay shows the walker, not an empty canvas.
    assert shown["replay"] is not None and _not_blank(shown["replay"]), tmp_path


@needs_chromium
def test_simulate_report_writes_a_page_with_its_replay_and_diagram(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "passive", "--no-progress",
                 "--report", str(out)]) == 0
    assert {"zero-torque.json", "zero-torque.npz", "zero-torque.html",
            "provenance.json", "index.html"} <= {p.name for p in out.iterdir()}
    shown = _check_page(out / "index.html", tmp_path)
    assert shown["errors"] == []
    assert shown["frames"] == ["zero-torque.html"]
    assert [alt for alt, ok in shown["images"] if ok] == ["passive"]
    assert shown["claims"] == 0 and _not_blank(shown["replay"])


@pytest.mark.parametrize("argv, field", [
    (["reproduce", "--workers", "0"], "--workers"), (["reproduce", "--steps", "0"], "--steps"),
    (["reproduce", "--rate-hz", "-1"], "--rate-hz"), (["report", "no/such/folder"], "report")])
def test_bad_input_is_one_line_naming_the_field(argv, field, tmp_path, capsys):
    out = ["--out", str(tmp_path / "r")] if argv[0] == "reproduce" else []
    assert main([*argv, *out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err
    assert not (tmp_path / "r").exists()
