"""The results table: one CSV row per finished run, appended and flushed as it finishes.

Append-only: a run retried later (``--retry-failed``) gets a new row, and the
last row of a run id is the one that counts (``latest``). Opening a table
that an interruption left with a half-written last line drops that line, so
that a resumed study appends to whole rows only.
"""

import csv
import io
import os
from pathlib import Path

from drake_prosthesis.common.errors import UserError
from drake_prosthesis.common.files import atomic_write_bytes


class ResultsTable:
    """``path``: the CSV; ``columns``: its header (checked against an existing file's)."""

    def __init__(self, path: Path | str, columns: list[str]):
        self.path = Path(path)
        self.columns = list(columns)
        self._rows = self._read_existing()

    def _read_existing(self) -> list[dict]:
        if not self.path.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(self.path, _csv_line(self.columns).encode())
            return []
        text = self.path.read_text()
        whole = text[:text.rfind("\n") + 1]
        reader = csv.reader(io.StringIO(whole))
        header = next(reader, None)
        if header != self.columns:
            raise UserError(f"{self.path}: its columns are not this study's "
                            "(another spec's results? use another --out)")
        records = [r for r in reader if len(r) == len(header)]
        rows = [dict(zip(header, r, strict=True)) for r in records]
        clean = _csv_line(header) + "".join(_csv_line(r) for r in records)
        if clean != text:
            atomic_write_bytes(self.path, clean.encode())
        return rows

    def rows(self) -> list[dict]:
        return list(self._rows)

    def latest(self) -> dict[str, dict]:
        """The last row of every run id."""
        return {r["run_id"]: r for r in self._rows}

    def append(self, row: dict) -> None:
        values = ["" if row.get(c) is None else row.get(c) for c in self.columns]
        with open(self.path, "a", newline="") as f:
            f.write(_csv_line(values))
            f.flush()
            os.fsync(f.fileno())
        self._rows.append({c: str(v) for c, v in zip(self.columns, values, strict=True)})


def _csv_line(values) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(values)
    return buffer.getvalue()


def read_results(path: Path | str) -> list[dict]:
    """The latest row of every run of a results CSV (for the report)."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"results table {path} not found")
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if None not in r.values()]
    if not rows or "run_id" not in rows[0]:
        raise UserError(f"{path}: no study results in it")
    return list({r["run_id"]: r for r in rows}.values())
