"""Writing results without losing them: temporary file, then rename."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np


def atomic_write_bytes(path: Path | str, data: bytes) -> Path:
    """Writes ``data`` to ``path`` through a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def failed_path(path: Path | str) -> Path:
    """Where a failed run's output goes instead of ``path``: ``name.failed.ext``,
    so a failed run never replaces the output of an earlier one."""
    path = Path(path)
    return path.with_name(f"{path.stem}.failed{path.suffix}")


def write_json(path: Path | str, obj: dict) -> Path:
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())


def write_npz(path: Path | str, arrays: dict[str, np.ndarray]) -> Path:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return atomic_write_bytes(path, buffer.getvalue())


def write_text(path: Path | str, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())
