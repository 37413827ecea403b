"""The run report: one self-contained ``index.html`` from what a results folder holds.

    drake-prosthesis report DIR

``write_report(directory)`` reads ``directory`` and its immediate sub-folders
(``compare`` writes one per scenario) and writes ``directory/index.html``:

* the claims table — ``claims.json`` (what ``reproduce`` writes: every claim
  C1-C7 with its measured number and the paper's words), else the claim rows
  of each ``compare.json``;
* the block diagrams — every ``*.svg`` (Graphviz's, from ``diagram``), inline
  as ``data:`` images;
* per folder: the runs' headline numbers (one column per ``<run>.json``
  summary), ``compare.txt`` as written (the variants' table, the claims and the N
  table), every ``*.png`` figure inline as a ``data:`` image, each run's Meshcat
  replay (``<run>.html``, ``Meshcat.StaticHtml``) and each run's full summary;
* the provenance — every ``provenance.json`` (the command, drake's version, the
  project's git commit, each run's config), else the versions at report time.

A replay is embedded as an ``<iframe>`` of its own file, by a relative link,
when it is at most ``REPLAY_IFRAME_MAX_BYTES``, and at most
``MAX_REPLAY_IFRAMES`` are (each is a WebGL viewer: Chromium keeps at most 16
WebGL contexts live in a page), given out in turn to each folder's runs in run
order (``compare``'s); the other replays are linked.
Nothing is fetched from the network: the page, its images and the replays (which
carry their viewer's script inline) open from the file system without a server.
"""

from __future__ import annotations

import base64
import html
import json
import urllib.parse
from datetime import datetime, timezone
from pathlib import Path

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import write_text
from drake_prosthesis.common.provenance import versions

#: A replay up to this size is embedded (an iframe); a larger one is linked.
REPLAY_IFRAME_MAX_BYTES = 10_000_000
#: At most this many replays are embedded in one page (the rest are linked).
MAX_REPLAY_IFRAMES = 12
#: The headline numbers of each run, in the per-folder table.
SUMMARY_KEYS = ("controller", "human_timing", "steps_completed", "fell", "sim_time_s",
                "rms_stance_knee_deg", "torque_effort", "clf_condition_met_fraction",
                "qp_failures", "torque_limit_violations", "force_estimate_nrmse",
                "real_time_factor")
#: JSON files of a results folder that are not a run's summary.
NOT_RUNS = {"compare.json", "claims.json", "provenance.json"}
INDEX = "index.html"

_CSS = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
table { border-collapse: collapse; font-size: .85em; margin: .5em 0; }
td, th { border: 1px solid #ccc; padding: .2em .5em; text-align: left; vertical-align: top; }
td.num { text-align: right; font-family: monospace; }
tr.PASS td.mark { background: #cfc; } tr.FAIL td.mark { background: #fcc; }
tr.NA td.mark { background: #eee; }
pre { background: #f6f6f6; padding: .5em; overflow-x: auto; font-size: .8em; }
figure { display: inline-block; margin: .5em; vertical-align: top; }
figure img { max-width: 560px; border: 1px solid #ddd; }
img.diagram { max-width: 100%; border: 1px solid #ddd; }
iframe.replay { width: 560px; height: 400px; border: 1px solid #999; }
.replays figure { width: 570px; }
"""


def _e(x) -> str:
    return html.escape(str(x))


def _number(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def _data_uri(path: Path, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode()}"


def _read_json(path: Path) -> dict | list | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _folders(directory: Path) -> list[Path]:
    """``directory`` and its visible sub-folders: those named by ``claims.json``'s
    scenarios first, in its order, then the others by name."""
    subs = sorted(p for p in directory.iterdir() if p.is_dir() and not p.name.startswith("."))
    claims = _read_json(directory / "claims.json")
    named = [r.get("scenario") for r in claims.get("claims", [])] if isinstance(claims, dict) \
        else []
    order = list(dict.fromkeys(named))
    subs.sort(key=lambda p: (order.index(p.name) if p.name in order else len(order), p.name))
    return [directory, *subs]


def _runs(folder: Path) -> dict[str, dict]:
    """The run summaries of a folder: ``<run>.json`` with ``steps_completed``."""
    runs = {}
    for path in sorted(folder.glob("*.json")):
        if path.name in NOT_RUNS:
            continue
        data = _read_json(path)
        if isinstance(data, dict) and "steps_completed" in data:
            runs[path.stem] = data
    order = _read_json(folder / "compare.json")
    if isinstance(order, dict) and isinstance(order.get("summaries"), dict):
        first = [k for k in order["summaries"] if k in runs]
        runs = {k: runs[k] for k in [*first, *(k for k in runs if k not in first)]}
    return runs


# --- the claims ------------------------------------------------------------------
def claim_rows_in(directory: Path) -> list[dict]:
    """The claims of a results folder: ``claims.json``'s rows, else each
    ``compare.json``'s (its ``claim_rows``, else its plain ``claims``)."""
    top = _read_json(directory / "claims.json")
    if isinstance(top, dict) and isinstance(top.get("claims"), list):
        return top["claims"]
    rows = []
    for folder in _folders(directory):
        data = _read_json(folder / "compare.json")
        if not isinstance(data, dict):
            continue
        scenario = data.get("scenario", folder.name)
        for c in data.get("claim_rows") or data.get("claims", []):
            rows.append({"scenario": scenario, "id": c.get("id", ""), "paper": c.get("paper", ""),
                         **c})
    return rows


def _mark(passed) -> str:
    return "N/A" if passed is None else "PASS" if passed else "FAIL"


def _claims_table(rows: list[dict]) -> str:
    if not rows:
        return "<p>No claims in this folder (no <code>claims.json</code> or " \
               "<code>compare.json</code>).</p>"
    marks = [_mark(r.get("passed")) for r in rows]
    head = (f"<p>{marks.count('PASS')} PASS, {marks.count('FAIL')} FAIL, "
            f"{marks.count('N/A')} N/A of {len(rows)} claim rows.</p>")
    body = "".join(
        f"<tr class='claim {m.replace('/', '')}'><td class='mark'>{m}</td>"
        f"<td>{_e(r.get('id', ''))}</td><td>{_e(r.get('scenario', ''))}</td>"
        f"<td>{_e(r.get('text', ''))}</td><td class='num'>{_e(_number(r.get('value')))}</td>"
        f"<td>{_e(r.get('paper', ''))}</td><td>{_e(r.get('detail', ''))}</td></tr>"
        for r, m in zip(rows, marks, strict=True))
    return (head + "<table id='claims'><thead><tr><th>result</th><th>claim</th>"
            "<th>scenario</th><th>row (threshold)</th><th>measured</th><th>the paper</th>"
            f"<th>detail</th></tr></thead><tbody>{body}</tbody></table>")


# --- a folder's runs -------------------------------------------------------------
def _summary_table(runs: dict[str, dict]) -> str:
    head = "".join(f"<th>{_e(n)}</th>" for n in runs)
    body = "".join(
        f"<tr><th>{_e(k)}</th>"
        + "".join(f"<td class='num'>{_e(_number(s.get(k)))}</td>" for s in runs.values())
        + "</tr>" for k in SUMMARY_KEYS)
    return f"<table class='summaries'><tr><th></th>{head}</tr>{body}</table>"


def _figures(folder: Path) -> str:
    items = "".join(
        f"<figure><img class='figure' alt='{_e(p.stem)}' src='{_data_uri(p, 'image/png')}'>"
        f"<figcaption>{_e(p.stem)}</figcaption></figure>"
        for p in sorted(folder.glob("*.png")))
    return f"<div class='figures'>{items}</div>" if items else ""


def _replay_files(folder: Path) -> list[Path]:
    """A folder's replays (``*.html`` but the report), its runs' in run order first."""
    files = [p for p in sorted(folder.glob("*.html")) if p.name != INDEX]
    order = list(_runs(folder))
    return sorted(files, key=lambda p: (order.index(p.stem) if p.stem in order else len(order),
                                        p.name))


def embedded_replays(directory: Path) -> set[Path]:
    """The replays the page embeds: at most ``MAX_REPLAY_IFRAMES`` of at most
    ``REPLAY_IFRAME_MAX_BYTES``, given to each folder in turn."""
    queues = [[p for p in _replay_files(f) if p.stat().st_size <= REPLAY_IFRAME_MAX_BYTES]
              for f in _folders(directory)]
    chosen: set[Path] = set()
    while len(chosen) < MAX_REPLAY_IFRAMES and any(queues):
        for q in queues:
            if q and len(chosen) < MAX_REPLAY_IFRAMES:
                chosen.add(q.pop(0))
    return chosen


def _replays(folder: Path, directory: Path, embedded: set[Path]) -> str:
    """Each ``<run>.html`` of ``folder``: an iframe (relative link) when it is in
    ``embedded``, else a link saying why."""
    items = []
    for path in _replay_files(folder):
        href = urllib.parse.quote(path.relative_to(directory).as_posix())
        size = path.stat().st_size
        caption = f"{_e(path.stem)} ({size / 1e6:.1f} MB)"
        if path in embedded:
            items.append(f"<figure><iframe class='replay' src='{href}' title='{_e(path.stem)}'>"
                         f"</iframe><figcaption><a href='{href}'>{caption}</a>"
                         "</figcaption></figure>")
        else:
            why = (f"larger than {REPLAY_IFRAME_MAX_BYTES / 1e6:g} MB"
                   if size > REPLAY_IFRAME_MAX_BYTES
                   else f"the page embeds at most {MAX_REPLAY_IFRAMES} replays")
            items.append(f"<figure><a class='replay-link' href='{href}'>{caption}</a>: "
                         f"linked, not embedded ({why})</figure>")
    if not items:
        return ""
    return ("<h3>Meshcat replays</h3><p>The walker in the paper's colours; F_f as a magenta "
            "arrow (1 m per 1000 N); drag to orbit, the controls to play.</p>"
            f"<div class='replays'>{''.join(items)}</div>")


def _full_summaries(runs: dict[str, dict]) -> str:
    return "".join(f"<details><summary>{_e(n)}: full summary</summary>"
                   f"<pre>{_e(json.dumps(s, indent=2))}</pre></details>"
                   for n, s in runs.items())


def _folder_section(folder: Path, directory: Path, embedded: set[Path]) -> str:
    runs = _runs(folder)
    compare = folder / "compare.txt"
    parts = [
        _summary_table(runs) if runs else "",
        (f"<h3>compare.txt</h3><pre>{_e(compare.read_text())}</pre>" if compare.exists()
         else ""),
        _figures(folder),
        _replays(folder, directory, embedded),
        _full_summaries(runs)]
    if not any(parts):
        return ""
    name = "this folder" if folder == directory else folder.name
    return f"<section class='folder'><h2>Runs: {_e(name)}</h2>{''.join(parts)}</section>"


# --- diagrams and provenance -----------------------------------------------------
def _diagrams(directory: Path) -> str:
    svgs = [p for f in _folders(directory) for p in sorted(f.glob("*.svg"))]
    items = "".join(
        f"<figure><img class='diagram' alt='{_e(p.stem)}' src='{_data_uri(p, 'image/svg+xml')}'>"
        f"<figcaption>{_e(p.relative_to(directory).as_posix())}</figcaption></figure>"
        for p in svgs)
    if not items:
        return ("<p>No block diagram in this folder (write one with "
                "<code>drake-prosthesis diagram --out DIR</code>).</p>")
    return ("<p>The paper's loop (Fig. 2) as Drake draws the Diagram: plant, human "
            f"controller, the Prosthesis as one block, and its inside.</p>{items}")


def _provenance_records(directory: Path) -> list[tuple[Path, dict]]:
    """Every folder's provenance.json that reads as a record, with its path."""
    records = [(p, _read_json(p)) for f in _folders(directory)
               for p in [f / "provenance.json"] if p.exists()]
    return [(p, r) for p, r in records if isinstance(r, dict)]


def _provenance(directory: Path) -> str:
    records = _provenance_records(directory)
    if not records:
        v = versions()
        return ("<p>No <code>provenance.json</code> here: the versions at report time.</p>"
                + _versions_table(v))
    out = []
    for path, r in records:
        configs = "".join(f"<details><summary>config: {_e(n)}</summary><pre>{_e(t)}</pre>"
                          "</details>" for n, t in r.get("configs", {}).items())
        out.append(f"<h3>{_e(path.relative_to(directory).as_posix())}</h3>"
                   f"<p>command: <code>{_e(r.get('command', ''))}</code>, written "
                   f"{_e(r.get('written_utc', ''))}</p>"
                   + _versions_table(r.get("versions", {})) + configs)
    return "".join(out)


def _commits(directory: Path) -> str:
    """Which commit made the results (from their provenance.json: the commit at the
    start of the command, and each resumed part's), beside the one checked out now."""
    made = set()
    for _, r in _provenance_records(directory):
        made.add(r.get("versions", {}).get("git_commit"))
        made.update((r.get("part_commits") or {}).values())
    made.discard(None)
    now = versions().get("git_commit")
    if not made:
        return f"No provenance.json here; checked out now: <code>{_e(now)}</code>."
    text = "Results made at commit " + ", ".join(f"<code>{_e(c)}</code>" for c in sorted(made))
    return text + ("." if made == {now} else f" (checked out now: <code>{_e(now)}</code>).")


def _versions_table(v: dict) -> str:
    rows = "".join(f"<tr><th>{_e(k)}</th><td>{_e(x)}</td></tr>" for k, x in v.items())
    return f"<table class='versions'>{rows}</table>"


def report_html(directory: Path, title: str | None = None) -> str:
    """The report page of ``directory`` (see the module docstring)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise UserError(f"report: {directory} is not a directory")
    title = title or f"drake_prosthesis: {directory.resolve().name}"
    embedded = embedded_replays(directory)
    folders = "".join(_folder_section(f, directory, embedded) for f in _folders(directory))
    now = datetime.now(timezone.utc).isoformat(timespec="seconds")
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{_e(title)}</h1><p>Gehlhar &amp; Ames, <i>Model-Dependent Prosthesis Control "
        f"with Interaction Force Estimation</i>, reproduced with Drake. {_commits(directory)} "
        f"Report written {_e(now)}.</p>"
        f"<section><h2>The paper's claims</h2>{_claims_table(claim_rows_in(directory))}"
        f"</section><section><h2>Block diagram</h2>{_diagrams(directory)}</section>"
        f"{folders}<section><h2>Provenance</h2>{_provenance(directory)}</section>"
        "</body></html>\n")


def write_report(directory: Path | str, title: str | None = None) -> Path:
    """Writes ``directory/index.html`` (atomically); returns its path."""
    directory = Path(directory)
    return write_text(directory / INDEX, report_html(directory, title))


def write_scenario_diagram(scenario: str, out_dir: Path) -> list[Path]:
    """The paper-level block diagram of ``scenario`` (the loop, the Prosthesis one
    block, and its inside) as DOT and, with Graphviz, SVG in ``out_dir``."""
    from drake_prosthesis.sim.diagram import build_diagram
    from drake_prosthesis.sim.scenarios import load_scenario
    from drake_prosthesis.viz.block_diagram import write_block_diagram

    built = build_diagram(load_scenario(scenario), detail="loop")
    return write_block_diagram(built.diagram, out_dir, scenario)


def add_arguments(p) -> None:
    p.add_argument("directory", type=Path, help="a results folder (reproduce, compare, "
                                                "simulate --report)")
    p.add_argument("--title", default=None)


def run(args) -> int:
    path = write_report(args.directory, args.title)
    print(f"wrote {path}")
    return 0
