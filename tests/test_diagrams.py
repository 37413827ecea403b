"""Block diagrams: deterministic DOT, sub-Diagrams, and the committed diagrams/ kept current.

The committed ``diagrams/*.dot`` must equal what ``drake-prosthesis diagram
--all`` writes now (normalised DOT, compared exactly). An SVG's layout depends
on the Graphviz build and its fonts (the same version 2.43.0 laid the same DOT
out 3425 and 3470 pt wide on two font setups), so an SVG is compared by its
content only: it must draw exactly the DOT's nodes and edges (its ``<title>``s)
on any machine, and the same titles and text as a fresh rendering of the DOT
wherever ``dot`` is installed.
"""

from __future__ import annotations

import random
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Gain

from conftest import in_ci
from drake_prosthesis.cli import main
from drake_prosthesis.common.errors import UserError
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.scenarios import load_scenario, scenario_names
from drake_prosthesis.viz.block_diagram import (
    block_diagram_files,
    normalize_dot,
    svg_from_dot,
    write_block_diagram,
)

DIAGRAMS = Path(__file__).resolve().parent.parent / "diagrams"
REGENERATE = "run `drake-prosthesis diagram --all` and commit diagrams/"
needs_dot = pytest.mark.skipif(shutil.which("dot") is None and not in_ci(),
                               reason="Graphviz `dot` not installed")


def _nested_diagram():
    """top: src → controller (a Diagram: gain → adder) → y."""
    inner = DiagramBuilder()
    gain = inner.AddNamedSystem("gain", Gain(2.0, 2))
    adder = inner.AddNamedSystem("adder", Adder(2, 2))
    inner.Connect(gain.get_output_port(), adder.get_input_port(0))
    inner.ExportInput(gain.get_input_port(), "in")
    inner.ExportInput(adder.get_input_port(1), "bias")
    inner.ExportOutput(adder.get_output_port(), "out")
    controller = inner.Build()
    controller.set_name("controller")
    outer = DiagramBuilder()
    src = outer.AddNamedSystem("src", ConstantVectorSource(np.zeros(2)))
    outer.AddSystem(controller)
    outer.Connect(src.get_output_port(), controller.GetInputPort("in"))
    outer.Connect(src.get_output_port(), controller.GetInputPort("bias"))
    outer.ExportOutput(controller.GetOutputPort("out"), "y")
    top = outer.Build()
    top.set_name("top")
    return top


def _nodes_and_edges(dot: str) -> tuple[set[str], set[str]]:
    """Node ids and port-level edges ("a:y0->b:u0") of a normalised DOT."""
    nodes = set(re.findall(r"^(\w+) \[", dot, re.M))
    edges = {f"{a}:{pa}->{b}:{pb}" for a, pa, b, pb in
             re.findall(r"^(\w+):(\w+):[nsew]+ -> (\w+):(\w+):[nsew]+", dot, re.M)}
    return nodes, edges


def _node_links(edges: set[str]) -> set[str]:
    """"a:y0->b:u0" → "a->b" (Graphviz's SVG titles name nodes, not ports)."""
    return {re.sub(r":\w+", "", e) for e in edges}


def _svg_nodes_and_links(svg: str) -> tuple[set[str], set[str]]:
    nodes = set(re.findall(r'<g id="node\d+" class="node">\s*<title>(.*?)</title>', svg))
    edges = {t.replace("&#45;&gt;", "->") for t in
             re.findall(r'<g id="edge\d+" class="edge">\s*<title>(.*?)</title>', svg)}
    return nodes, _node_links(edges)


def _dot_nodes_and_links(dot: str) -> tuple[set[str], set[str]]:
    nodes, edges = _nodes_and_edges(dot)
    return nodes, _node_links(edges)


def test_normalized_dot_has_no_system_ids_and_is_the_same_every_build():
    config = load_scenario("passive")
    raw = [build_diagram(config).diagram.GetGraphvizString(max_depth=1) for _ in range(2)]
    assert raw[0] != raw[1], "Drake's DOT is expected to carry per-process system ids"
    dots = [normalize_dot(r) for r in raw]
    assert dots[0] == dots[1]
    dot = dots[0]
    assert not re.search(r"^(s\d+|digraph _\d+)|cluster\d|Source_\d{2,}_", dot, re.M)
    assert "digraph drake_prosthesis_passive {" in dot
    nodes, edges = _nodes_and_edges(dot)
    assert {"s_plant", "s_human_controller", "s_prosthesis_controller", "s_scene_graph",
            "s_log_F_f"} <= nodes
    assert "s_human_controller:y0->s_plant:u0" in edges  # u_r
    assert "s_prosthesis_controller:y0->s_plant:u1" in edges  # u_s


def test_edge_order_does_not_matter():
    """Drake lists a block's edges in pointer order; the normalised DOT sorts them."""
    lines = _nested_diagram().GetGraphvizString().splitlines()
    reference = normalize_dot("\n".join(lines))
    for seed in range(3):
        assert normalize_dot("\n".join(_shuffle_within_blocks(lines, seed))) == reference
    n_edges = sum(" -> " in line for line in lines)
    assert sum(" -> " in line for line in reference.splitlines()) == n_edges == 7


def _shuffle_within_blocks(lines: list[str], seed: int) -> list[str]:
    out, run = [], []
    rng = random.Random(seed)
    for line in lines + [""]:
        if " -> " in line:
            run.append(line)
            continue
        rng.shuffle(run)
        out.extend(run)
        run = []
        out.append(line)
    return out[:-1]


def test_each_sub_diagram_gets_its_own_dot(tmp_path):
    top = _nested_diagram()
    files = block_diagram_files(top, "demo")
    assert sorted(files) == ["demo.controller.dot", "demo.dot"]
    top_nodes, _ = _nodes_and_edges(files["demo.dot"])
    assert {"s_src", "s_controller"} <= top_nodes and "s_gain" not in top_nodes
    sub_nodes, sub_edges = _nodes_and_edges(files["demo.controller.dot"])
    assert {"s_gain", "s_adder", "s_controller_in", "s_controller_out"} <= sub_nodes
    assert "s_gain:y0->s_adder:u0" in sub_edges
    written = write_block_diagram(top, tmp_path, "demo")
    assert (tmp_path / "demo.controller.dot").read_text() == files["demo.controller.dot"]
    if shutil.which("dot") or in_ci():
        assert tmp_path / "demo.controller.svg" in written


@needs_dot
def test_svg_draws_the_dot_nodes_and_edges():
    dot = block_diagram_files(_nested_diagram(), "demo")["demo.controller.dot"]
    svg = svg_from_dot(dot).decode()
    assert _svg_nodes_and_links(svg) == _dot_nodes_and_links(dot)


# --- the committed diagrams -------------------------------------------------------
@pytest.fixture(scope="module")
def current_files() -> dict[str, str]:
    files = {}
    for name in scenario_names():
        try:
            built = build_diagram(load_scenario(name), detail="loop")
        except UserError as e:
            pytest.fail(f"scenario '{name}' has no diagram to compare: {e}")
        files.update(block_diagram_files(built.diagram, name))
    return files


def test_committed_dot_files_are_current(current_files):
    committed = {p.name: p.read_text() for p in DIAGRAMS.glob("*.dot")}
    missing = sorted(set(current_files) - set(committed))
    orphans = sorted(set(committed) - set(current_files))
    stale = sorted(n for n in set(current_files) & set(committed)
                   if committed[n] != current_files[n])
    assert not (missing or orphans or stale), (
        f"diagrams/ out of date (missing {missing}, stale {stale}, no scenario makes "
        f"{orphans}): {REGENERATE}")


def _svg_content(svg: str) -> tuple[list[str], list[str]]:
    """An SVG reduced to what does not depend on the Graphviz build or its fonts: the
    titles of its nodes and edges and the text it draws, each sorted (no coordinates,
    sizes, version comment or element ids)."""
    titles = re.findall(r'<g id="(?:node|edge)\d+" class="(?:node|edge)">\s*<title>(.*?)</title>',
                        svg)
    texts = [t.strip() for t in re.findall(r"<text[^>]*>(.*?)</text>", svg, re.S)]
    return sorted(titles), sorted(texts)


def test_svg_content_ignores_layout_and_version():
    a = ('<!-- Generated by graphviz version 2.43.0 -->\n<svg width="3425pt">'
         '<g id="node1" class="node">\n<title>s1</title><text x="1" font-family="Times">'
         'u_r</text></g></svg>')
    b = a.replace("2.43.0", "9.0.0").replace("3425pt", "3470pt").replace('x="1"', 'x="2.5"')
    assert _svg_content(a) == _svg_content(b) == (["s1"], ["u_r"])
    assert _svg_content(a.replace(">u_r<", ">u_s<")) != _svg_content(a)


def test_committed_svgs_match_their_dot(current_files):
    """Each committed SVG draws its DOT's nodes and edges; with Graphviz installed
    (always under CI), it draws the same titles and text as a rendering of the DOT
    now. Layout, fonts and version differ between Graphviz builds and are not
    compared."""
    for name in current_files:
        dot_path = DIAGRAMS / name
        svg_path = dot_path.with_suffix(".svg")
        assert svg_path.exists(), f"{svg_path.name} is missing: {REGENERATE}"
        svg = svg_path.read_text()
        assert _svg_nodes_and_links(svg) == _dot_nodes_and_links(dot_path.read_text()), (
            f"{svg_path.name} does not draw {dot_path.name}: {REGENERATE}")
        if shutil.which("dot") or in_ci():
            fresh = svg_from_dot(dot_path.read_text()).decode()
            assert _svg_content(fresh) == _svg_content(svg), (
                f"{svg_path.name} draws other labels than {dot_path.name}: {REGENERATE}")


def test_diagram_all_writes_every_scenario(tmp_path, capsys, current_files):
    assert main(["diagram", "--all", "--out", str(tmp_path)]) == 0
    written = {p.name: p.read_text() for p in tmp_path.glob("*.dot")}
    assert written == current_files
    assert len(capsys.readouterr().out.splitlines()) == len(list(tmp_path.iterdir()))


def test_diagram_all_with_scenario_is_a_one_line_error(capsys):
    assert main(["diagram", "--all", "--scenario", "passive"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not both" in err and len(err.splitlines()) == 1


def test_default_view_is_the_loop_with_the_prosthesis_as_one_block(current_files):
    """Fig. 2: plant, human, Prosthesis (one block, its parts in a file of their
    own), the F_f oracle for id-clf-qp-ff; no loggers, no taps."""
    nodes, edges = _nodes_and_edges(current_files["paper-sim.dot"])
    assert {"s_plant", "s_human_controller", "s_prosthesis"} <= nodes
    assert not any(n.startswith(("s_log_", "s_force_truth", "s_scene_graph")) for n in nodes)
    assert "s_prosthesis:y0->s_plant:u1" in edges            # u_s
    assert "s_plant:y0->s_prosthesis:u0" in edges            # x, read by its sensors
    inner, inner_edges = _nodes_and_edges(current_files["paper-sim.prosthesis.dot"])
    assert {"s_sensors", "s_force_estimator", "s_prosthesis_controller"} <= inner
    assert "s_force_estimator:y0->s_prosthesis_controller:u3" in inner_edges  # F_hat
    hardware, _ = _nodes_and_edges(current_files["paper-hardware.prosthesis.dot"])
    assert "s_motor_drive" in hardware and "s_motor_drive" not in inner


def test_full_detail_keeps_every_logger(tmp_path):
    assert main(["diagram", "--scenario", "paper-sim", "--detail", "full",
                 "--out", str(tmp_path)]) == 0
    nodes, _ = _nodes_and_edges((tmp_path / "paper-sim-full.dot").read_text())
    loggers = {n for n in nodes if n.startswith("s_log_")}
    # 13: with the F_socket log of paper-sim's id-clf-qp-fest-ri
    assert len(loggers) == 14 and {"s_force_truth", "s_true_state", "s_scene_graph"} <= nodes
