"""Block diagrams of a scenario's Diagram: Graphviz DOT, and SVG where ``dot`` exists.

``write_block_diagram(diagram, out_dir, stem)`` writes ``stem.dot`` (the
whole diagram, one level deep) and, for every subsystem that is itself a
Diagram, at any depth, ``stem.<subsystem path>.dot``; each with its ``.svg``
when Graphviz is installed.

Drake's DOT names things by system id (``digraph _98``, ``cluster98diagram``,
``s3``) and SceneGraph names an unnamed source by its id (``Source_20_pose``);
ids come from a process-wide counter, so the text changes from run to run.
``normalize_dot`` rewrites them to stable names (``s_plant``,
``cluster_drake_prosthesis_passive_diagram``, ``Source_1_pose``) and sorts the
edges of each block (Drake lists them in pointer order), so the same diagram
gives the same DOT in every run: the committed ``diagrams/*.dot`` can be
checked for staleness.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from pydrake.systems.framework import Diagram

from drake_prosthesis.common.files import atomic_write_bytes, write_text

# Lines of Drake's DOT that carry system ids (never the HTML label lines).
_GRAPH = re.compile(r"^digraph _(\d+) \{$")
_CLUSTER = re.compile(r"^subgraph cluster(s?)(\d+)(diagram|subsystems|in|out) \{$")
_NODE = re.compile(r"^s(\d+)(in|out)? \[")
_EDGE = re.compile(r"^s(\d+)(in|out)?(:\S+) -> s(\d+)(in|out)?(:\S+)(.*)$")
_NAME = re.compile(r"^name=(.*)$")
_SOURCE = re.compile(r">Source_(\d+)_(pose|configuration)<")


def _identifier(name: str) -> str:
    return re.sub(r"\W", "_", name).strip("_") or "system"


def _system_names(lines: list[str]) -> dict[str, str]:
    """System id → stable identifier, from the ``name=`` line after each id."""
    names: dict[str, str] = {}
    used: set[str] = set()
    pending = None
    for line in lines:
        m = _GRAPH.match(line) or _CLUSTER.match(line) or _NODE.match(line)
        if m is not None:
            sid = m.group(2) if m.re is _CLUSTER else m.group(1)
            if sid not in names:
                pending = sid
            continue
        m = _NAME.match(line)
        if m is not None and pending is not None:
            base = _identifier(m.group(1))
            name, k = base, 2
            while name in used:
                name, k = f"{base}_{k}", k + 1
            names[pending] = name
            used.add(name)
            pending = None
    return names


def normalize_dot(dot: str) -> str:
    """Drake's DOT with system ids replaced by names and edges sorted (deterministic)."""
    lines = dot.splitlines()
    names = _system_names(lines)

    def sys(sid: str) -> str:
        if sid not in names:  # a system without a name line: keep its id, marked
            names[sid] = f"id{sid}"
        return names[sid]

    def node(sid: str, suffix: str | None) -> str:
        return f"s_{sys(sid)}" + (f"_{suffix}" if suffix else "")

    sources: dict[str, int] = {}

    def source(m: re.Match) -> str:
        n = sources.setdefault(m.group(1), len(sources) + 1)
        return f">Source_{n}_{m.group(2)}<"

    out: list[str] = []
    edges: list[str] = []
    for line in lines:
        m = _EDGE.match(line)
        if m is not None:
            a, a_in, a_port, b, b_in, b_port, rest = m.groups()
            edges.append(f"{node(a, a_in)}{a_port} -> {node(b, b_in)}{b_port}{rest}")
            continue
        out.extend(sorted(edges))
        edges = []
        if (m := _GRAPH.match(line)) is not None:
            line = f"digraph {sys(m.group(1))} {{"
        elif (m := _CLUSTER.match(line)) is not None:
            s, sid, kind = m.groups()
            line = f"subgraph cluster{s}_{sys(sid)}_{kind} {{"
        elif (m := _NODE.match(line)) is not None:
            line = node(m.group(1), m.group(2)) + " [" + line[m.end():]
        else:
            line = _SOURCE.sub(source, line)
        out.append(line)
    out.extend(sorted(edges))
    return "\n".join(out) + "\n"


def diagram_dot(diagram: Diagram, max_depth: int = 1) -> str:
    """The diagram's DOT, ``max_depth`` levels deep, normalised."""
    return normalize_dot(diagram.GetGraphvizString(max_depth=max_depth))


def subdiagrams(diagram: Diagram, prefix: str = "") -> list[tuple[str, Diagram]]:
    """Every subsystem that is a Diagram, at any depth, with its dotted path of names."""
    found = []
    for system in diagram.GetSystems():
        if isinstance(system, Diagram):
            path = f"{prefix}{_identifier(system.get_name())}"
            found.append((path, system))
            found.extend(subdiagrams(system, f"{path}."))
    return found


def svg_from_dot(dot_text: str) -> bytes | None:
    """Graphviz's SVG of ``dot_text``; None when ``dot`` is not installed."""
    dot = shutil.which("dot")
    if dot is None:
        return None
    return subprocess.run([dot, "-Tsvg"], input=dot_text.encode(), capture_output=True,
                          check=True).stdout


def graphviz_version() -> str | None:
    """``dot -V``'s version (e.g. '2.43.0'); None when Graphviz is not installed."""
    dot = shutil.which("dot")
    if dot is None:
        return None
    text = subprocess.run([dot, "-V"], capture_output=True, text=True).stderr
    m = re.search(r"version (\S+)", text)
    return m.group(1) if m else None


def block_diagram_files(diagram: Diagram, stem: str) -> dict[str, str]:
    """File name → normalised DOT, for the diagram and each sub-Diagram."""
    files = {f"{stem}.dot": diagram_dot(diagram)}
    for path, sub in subdiagrams(diagram):
        files[f"{stem}.{path}.dot"] = diagram_dot(sub)
    return files


def write_block_diagram(diagram: Diagram, out_dir: Path, stem: str) -> list[Path]:
    """Writes ``stem.dot`` and one DOT per sub-Diagram (and their SVGs with Graphviz)."""
    out_dir = Path(out_dir)
    paths = []
    for name, dot_text in block_diagram_files(diagram, stem).items():
        paths.append(write_text(out_dir / name, dot_text))
        svg = svg_from_dot(dot_text)
        if svg is not None:
            paths.append(atomic_write_bytes(out_dir / f"{name[:-4]}.svg", svg))
    return paths
