"""Readable tables of run summaries."""

from __future__ import annotations


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def format_summary(summary: dict) -> str:
    """A two-column table of a summary's scalar entries (diagnostics indented)."""
    rows = [(k, v) for k, v in summary.items() if not isinstance(v, dict | list)]
    for k, v in summary.get("diagnostics", {}).items():
        rows.append((f"  {k}", v))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {_fmt(v)}" for k, v in rows)
