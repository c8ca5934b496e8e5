"""Floor 1: every write is atomic and follows the umask.

A file is written to a temporary file beside its target and renamed into place, so a reader
never sees half a file; it gets the mode a new file gets under the umask (not ``tempfile``'s
0600). JSON is standard (non-finite floats become null); CSV floats are in shortest
round-trip form, so they reload bit-identically. Re-exported by :mod:`gepwb.data`.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def current_umask() -> int:
    """The process's umask, read without changing it (Linux ``/proc``), else by a quick swap."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def apply_umask(path: str | os.PathLike[str], *, directory: bool = False) -> None:
    """Give a file (0666) or folder (0777) made by ``tempfile`` the mode the umask asks for."""
    os.chmod(path, (0o777 if directory else 0o666) & ~current_umask())


def _atomic_write(path: str | os.PathLike[str], data: bytes) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to a temporary file beside ``path`` and rename it into place.

    The file gets the mode the umask gives a new file (not ``tempfile``'s 0600)."""
    return _atomic_write(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Bytes version of :func:`atomic_write_text`."""
    return _atomic_write(path, bytes(data))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _clean_json(obj: Any) -> Any:
    """Replace non-finite floats by None so the JSON stays standard."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {k: _clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean_json(v) for v in obj]
    return obj


def json_text(obj: Any) -> str:
    """The text :func:`write_json` writes: standard JSON (non-finite floats as null)."""
    return json.dumps(_clean_json(json.loads(json.dumps(obj, default=_json_default))),
                      indent=2) + "\n"


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as :func:`json_text` atomically."""
    return atomic_write_text(path, json_text(obj))


def format_float(x: float) -> str:
    """Shortest round-trip repr of a float (so CSVs reload bit-identically)."""
    return repr(float(x))


def _csv_cell(text: str, sep: str = ",") -> str:
    """A CSV cell, quoted when it holds the separator, a quote or a line break."""
    if any(ch in text for ch in sep + '"\r\n') or text != text.strip():
        return '"' + text.replace('"', '""') + '"'
    return text


def write_csv(
    path: str | os.PathLike[str],
    columns: Sequence[str],
    data: Sequence[Sequence[Any]] | np.ndarray,
    meta: Mapping[str, Any] | None = None,
    sep: str = ",",
) -> Path:
    """Atomically write a CSV (floats in round-trip repr) and, if given, its sidecar meta."""
    lines = [sep.join(_csv_cell(str(c), sep) for c in columns)]
    for row in data:
        cells = []
        for v in row:
            if isinstance(v, (float, np.floating)):
                cells.append(format_float(v))
            else:
                cells.append(_csv_cell(str(v), sep))
        lines.append(sep.join(cells))
    out = atomic_write_text(path, "\n".join(lines) + "\n")
    if meta is not None:
        p = Path(path)
        write_json(p.with_name(p.stem + ".meta.json"), dict(meta))  # gepwb.data.meta_path
    return out
