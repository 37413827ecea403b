"""Block diagrams of a scenario's Diagram: Graphviz DOT, and SVG where ``dot`` exists."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pydrake.systems.framework import Diagram

from drake_prosthesis.files import write_text


def diagram_dot(diagram: Diagram, max_depth: int = 1) -> str:
    return diagram.GetGraphvizString(max_depth=max_depth)


def write_block_diagram(diagram: Diagram, out_dir: Path, stem: str) -> list[Path]:
    """Writes ``stem.dot`` (and ``stem.svg`` when Graphviz is installed)."""
    dot_text = diagram_dot(diagram)
    paths = [write_text(out_dir / f"{stem}.dot", dot_text)]
    dot = shutil.which("dot")
    if dot is not None:
        svg = subprocess.run([dot, "-Tsvg"], input=dot_text.encode(), capture_output=True,
                             check=True).stdout
        from drake_prosthesis.files import atomic_write_bytes
        paths.append(atomic_write_bytes(out_dir / f"{stem}.svg", svg))
    return paths
