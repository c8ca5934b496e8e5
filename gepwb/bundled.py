"""Floor 1: the bundled datasets, addressable by name from any folder.

The CSVs of the top-level ``datasets/`` folder (made by the rig emulator; see its README) ship
inside the wheel as ``gepwb/datasets/`` (``setup.py`` maps the package ``gepwb.datasets`` onto
that folder at build time, so git holds one copy). In a source checkout they are read where they
are. :func:`resolve_data` turns what a user typed after ``--data`` into a file: an existing path
first, else a bundled dataset's name (``steady_state_81`` or ``steady_state_81.csv``; the
bench-like records as ``bench/steady_state_81``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from gepwb.data import DataError, open_regular

_PACKAGE = Path(__file__).resolve().parent


def bundled_dir() -> Path | None:
    """The folder holding the bundled CSVs: installed package data, else the checkout's."""
    for folder in (_PACKAGE / "datasets", _PACKAGE.parent / "datasets"):
        if folder.is_dir() and any(folder.glob("*.csv")):
            return folder
    return None


@dataclass(frozen=True)
class BundledDataset:
    """One bundled dataset: its name, file, size, columns and the protocol that made it."""

    name: str
    path: Path
    n_rows: int
    columns: tuple[str, ...]
    protocol: str


def _describe(path: Path) -> BundledDataset:
    with path.open() as fh:
        header = fh.readline().strip().split(",")
        n_rows = sum(1 for line in fh if line.strip())
    meta = path.with_name(path.stem + ".meta.json")
    protocol = ""
    if meta.is_file():
        try:
            protocol = str(json.loads(meta.read_text()).get("protocol", ""))
        except (json.JSONDecodeError, AttributeError):
            protocol = ""
    return BundledDataset(path.stem, path, n_rows, tuple(h.strip() for h in header), protocol)


def _bundled_files(folder: Path) -> list[Path]:
    """The CSVs of the folder and of its sub-folders one level down (``bench/``)."""
    return [*sorted(folder.glob("*.csv")), *sorted(folder.glob("*/*.csv"))]


def _name(folder: Path, path: Path) -> str:
    return path.relative_to(folder).with_suffix("").as_posix()


def list_bundled() -> list[BundledDataset]:
    """Every bundled dataset, sorted by name (``bench/...`` for the bench-like records; empty
    when none is installed)."""
    folder = bundled_dir()
    if folder is None:
        return []
    out = []
    for p in _bundled_files(folder):
        d = _describe(p)
        out.append(BundledDataset(_name(folder, p), d.path, d.n_rows, d.columns, d.protocol))
    return out


def bundled_names() -> list[str]:
    folder = bundled_dir()
    return [_name(folder, p) for p in _bundled_files(folder)] if folder else []


def resolve_data(spec: str | os.PathLike[str]) -> Path:
    """The CSV that ``spec`` names: an existing file, else a bundled dataset of that name.

    Raises :class:`DataError` (``data file not found: ...``) listing the bundled names when
    neither matches; a path that exists but is a folder (``... is a folder, not a file``) or not
    a regular file (a FIFO, a device: ``... is not a regular file``) is refused as such.
    """
    path = Path(spec)
    if os.path.lexists(path):
        # a folder, a FIFO or a device is named as what it is (open_regular's one-line
        # refusal, never read), not reported as a missing bundled dataset
        os.close(open_regular(path))
        return path
    text = str(spec)
    folder = bundled_dir()
    stem = text[:-4] if text.endswith(".csv") else text
    if folder is not None and stem in bundled_names():
        return folder / f"{stem}.csv"
    names = bundled_names()
    hint = (f"; bundled datasets: {', '.join(names)} (gepwb datasets lists them)" if names
            else "")
    raise DataError(f"data file not found: {text} (no such file, nor a bundled dataset{hint})")
