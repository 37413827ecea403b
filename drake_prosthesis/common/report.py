"""Readable tables of run summaries."""

from __future__ import annotations


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def format_summary(summary: dict) -> str:
    """A two-column table of a summary; nested tables (diagnostics, ...) indented."""
    rows = []
    for key, value in summary.items():
        if isinstance(value, dict):
            rows.append((key, ""))
            rows.extend((f"  {k}", v) for k, v in value.items())
        elif not isinstance(value, list):
            rows.append((key, value))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {_fmt(v)}".rstrip() for k, v in rows)
