"""Floor 1: one vocabulary for data.

A dataset is a CSV with a snake_case header whose names carry their unit, plus a sidecar
``NAME.meta.json`` (units, provenance, generator parameters, seed, package version); see
``shared/design.md``. Everything that reads or writes tables goes through this module, so that
every command validates input the same way and every write is atomic.
"""

from __future__ import annotations

import contextlib
import contextvars
import csv
import hashlib
import io
import json
import math
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.atomic import (  # noqa: F401 - re-exported: gepwb.data is the one import path
    _csv_cell,
    apply_umask,
    atomic_write_bytes,
    atomic_write_text,
    current_umask,
    format_float,
    write_csv,
    write_json,
)
from gepwb.errors import GepwbError


class DataError(GepwbError, ValueError):
    """Bad input data. The message is one line that names the problem."""


@dataclass
class Dataset:
    """A named-column numeric table with its metadata.

    ``columns`` keeps the CSV order; ``values`` is a float array of shape (rows, columns).
    """

    columns: list[str]
    values: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    source: str | None = None

    def __post_init__(self) -> None:
        self.values = np.asarray(self.values, dtype=float)
        if self.values.ndim != 2 or self.values.shape[1] != len(self.columns):
            raise DataError(
                f"dataset has {len(self.columns)} columns but values of shape {self.values.shape}"
            )
        if len(set(self.columns)) != len(self.columns):
            raise DataError(f"duplicate column names in {self.columns}")

    @property
    def n_rows(self) -> int:
        return int(self.values.shape[0])

    def column(self, name: str) -> np.ndarray:
        """One column as a float array; a missing name raises :class:`DataError`."""
        if name not in self.columns:
            where = f" in {self.source}" if self.source else ""
            raise DataError(
                f"column '{name}' not found{where}; columns are {', '.join(self.columns)}"
            )
        return self.values[:, self.columns.index(name)]

    def matrix(self, names: Sequence[str]) -> np.ndarray:
        """Columns ``names`` stacked as an (rows, len(names)) array."""
        if not names:
            return np.empty((self.n_rows, 0))
        return np.column_stack([self.column(n) for n in names])

    def require_finite(self, names: Iterable[str]) -> None:
        """Raise :class:`DataError` if any of ``names`` holds NaN or inf."""
        for name in names:
            col = self.column(name)
            bad = np.flatnonzero(~np.isfinite(col))
            if bad.size:
                raise DataError(
                    f"column '{name}' has {bad.size} non-finite value(s) (first at row {bad[0]})"
                )

    def subset(self, rows: np.ndarray) -> Dataset:
        return Dataset(list(self.columns), self.values[rows], dict(self.meta), self.source)


def meta_path(csv_path: str | os.PathLike[str]) -> Path:
    """The sidecar metadata path: ``x.csv`` -> ``x.meta.json``."""
    p = Path(csv_path)
    return p.with_name(p.stem + ".meta.json")


#: largest magnitude a required column may hold: the fitness squares residuals, and squares of
#: values beyond ~1e154 overflow; 1e100 leaves room for products of features
MAX_MAGNITUDE = 1e100
SEPARATORS = (",", ";", "\t", "|")
_SEP: contextvars.ContextVar[str | None] = contextvars.ContextVar("gepwb_csv_sep", default=None)
_DECIMAL_COMMA = re.compile(r"^\s*[-+]?[0-9]*,[0-9]+(?:[eE][-+]?[0-9]+)?\s*$")


@contextlib.contextmanager
def csv_separator(sep: str | None) -> Iterator[None]:
    """Within the block, :func:`read_csv` uses ``sep`` unless given one (``--sep``)."""
    if sep is not None and len(_unescape_sep(sep)) != 1:
        raise DataError(f"--sep must be one character, got {sep!r}")
    token = _SEP.set(None if sep is None else _unescape_sep(sep))
    try:
        yield
    finally:
        _SEP.reset(token)


def _unescape_sep(sep: str) -> str:
    return {"\\t": "\t", "tab": "\t", "TAB": "\t"}.get(sep, sep)


def read_text(path: str | os.PathLike[str], what: str = "data file") -> str:
    """A text file as ``str``: UTF-8 (a BOM is dropped) or UTF-16 with its BOM.

    Undecodable bytes, binary content or an unreadable file raise :class:`DataError` (one line).
    """
    p = Path(path)
    if p.is_dir():
        raise DataError(f"{what} {p} is a folder, not a file")
    if not p.is_file():
        raise DataError(f"{what} not found: {p}")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise DataError(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            return raw.decode("utf-16")
        except UnicodeDecodeError:
            raise DataError(f"{what} {p} is not valid UTF-16 text") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError(
            f"{what} {p} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
            "save it as UTF-8"
        ) from None
    if "\x00" in text:
        raise DataError(f"{what} {p} is not a text file (it holds NUL bytes)")
    return text


def detect_separator(header_line: str) -> str:
    """The separator of a CSV header line: the candidate that splits it into most fields."""
    best, best_n = ",", 1
    for sep in SEPARATORS:
        n = len(next(csv.reader([header_line], delimiter=sep)))
        if n > best_n:
            best, best_n = sep, n
    return best


def _number(cell: str, decimal_comma: bool) -> float:
    try:
        return float(cell)
    except ValueError:
        if decimal_comma and _DECIMAL_COMMA.match(cell):
            return float(cell.replace(",", "."))
        raise


def read_meta(csv_path: str | os.PathLike[str]) -> dict[str, Any]:
    """The sidecar ``NAME.meta.json`` of a CSV ({} when absent); a corrupt one is a DataError."""
    mp = meta_path(csv_path)
    if not mp.is_file():
        return {}
    text = read_text(mp, "metadata file")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(
            f"metadata file {mp} is not valid JSON (line {exc.lineno}, column {exc.colno}); "
            "fix or remove it"
        ) from None
    if not isinstance(meta, dict):
        raise DataError(f"metadata file {mp} must hold a JSON object")
    return meta


def check_magnitude(name: str, col: np.ndarray, where: str = "") -> None:
    """Refuse a column whose values the fitness cannot square (|x| > 1e100 or all < 1e-100)."""
    finite = col[np.isfinite(col)]
    if not finite.size:
        return
    big = float(np.max(np.abs(finite)))
    if big > MAX_MAGNITUDE:
        scale = 10.0 ** math.floor(math.log10(big))
        raise DataError(
            f"column '{name}'{where} holds values up to {big:.3g} in magnitude, beyond "
            f"{MAX_MAGNITUDE:g}; rescale it (e.g. divide by {scale:g})"
        )
    if 0.0 < big < 1.0 / MAX_MAGNITUDE:
        raise DataError(
            f"column '{name}'{where} holds values no larger than {big:.3g} in magnitude; rescale "
            f"it (e.g. multiply by {10.0 ** -math.floor(math.log10(big)):g})"
        )


def read_table(
    path: str | os.PathLike[str], *, sep: str | None = None
) -> tuple[list[str], list[list[str]], str]:
    """The header, the rows (as text cells) and the separator of a CSV (see :func:`read_csv`)."""
    p = Path(path)
    text = read_text(p)
    first = next((ln for ln in text.splitlines() if ln.strip()), None)
    if first is None:
        raise DataError(f"data file is empty: {p}")
    sep = _unescape_sep(sep) if sep is not None else _SEP.get() or detect_separator(first)
    try:
        reader = csv.reader(io.StringIO(text, newline=""), delimiter=sep, skipinitialspace=True)
        records = [r for r in reader if r and any(c.strip() for c in r)]
    except csv.Error as exc:
        raise DataError(f"{p} is not a readable CSV: {exc}") from None
    header = [h.strip() for h in records[0]]
    rows = records[1:]
    if header and header[-1] == "" and all(len(r) == len(header) and not r[-1].strip()
                                           for r in rows):
        header, rows = header[:-1], [r[:-1] for r in rows]  # a trailing separator on each line
    for j, name in enumerate(header):
        if not name:
            raise DataError(f"{p}: column {j + 1} of the header has no name")
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise DataError(f"{p}: row {i} has {len(row)} fields, header has {len(header)}")
    return header, rows, sep


def read_csv(
    path: str | os.PathLike[str], *, require: Sequence[str] = (), sep: str | None = None
) -> Dataset:
    """Read a numeric CSV (and its sidecar metadata when present).

    ``require`` names columns that must exist, be numeric, finite and of a magnitude the
    fitness can square. Columns that are not required may hold text; they become NaN. The
    separator is ``sep``, else the one of :func:`csv_separator`, else detected from the header
    (``,``, ``;``, tab or ``|``); with ``;`` or tab, decimal commas (``1,5``) are read too. A UTF-8
    BOM, quoted headers and spaces around names are fine. Errors are :class:`DataError`, one line.
    """
    p = Path(path)
    header, rows, sep = read_table(p, sep=sep)
    for name in require:
        if name not in header:
            raise DataError(f"column '{name}' not found in {p}; columns are {', '.join(header)}")
    values = np.full((len(rows), len(header)), np.nan)
    required = set(require)
    decimal_comma = sep != ","
    for i, row in enumerate(rows):
        for j, cell in enumerate(row):
            try:
                values[i, j] = _number(cell, decimal_comma)
            except ValueError:
                if header[j] in required:
                    raise DataError(
                        f"column '{header[j]}' is not numeric in {p} (row {i}: {cell!r})"
                    ) from None
    ds = Dataset(header, values, read_meta(p), str(p))
    ds.require_finite(require)
    for name in require:
        check_magnitude(name, ds.column(name), f" in {p}")
    return ds


def file_sha256(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


# ----------------------------------------------------------------------------- splits


def split_indices(
    n_rows: int,
    *,
    test_size: int | None = None,
    test_frac: float | None = None,
    seed: int = 0,
    min_train: int = 2,
    min_test: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Random train/test split of ``n_rows`` row indices (both sorted).

    Give ``test_size`` (a count, e.g. 18 for the thesis's 63/18 split of 81 rows) or
    ``test_frac`` (a fraction in [0, 1)); neither means no test set. The permutation comes
    from ``numpy.random.default_rng(seed)``, so the split depends on the seed only.
    """
    if test_size is not None and test_frac is not None:
        raise DataError("give test_size or test_frac, not both")
    if test_frac is not None:
        if not 0.0 <= test_frac < 1.0:
            raise DataError(f"test fraction must be in [0, 1), got {test_frac}")
        test_size = int(round(test_frac * n_rows))
    n_test = int(test_size or 0)
    if n_test < 0:
        raise DataError(f"test size must be non-negative, got {n_test}")
    if n_test and n_test < min_test:
        raise DataError(f"test set of {n_test} rows is smaller than the minimum {min_test}")
    if n_rows - n_test < min_train:
        raise DataError(
            f"too few rows: {n_rows} rows leave {n_rows - n_test} for training, need {min_train}"
        )
    perm = np.random.default_rng(seed).permutation(n_rows)
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])


# ----------------------------------------------------------------------------- lagged signals


def lag_name(column: str, lag: int) -> str:
    """``<column>_lag<k>``: the one naming convention, :func:`gepwb.dynamic.lag_name`."""
    from gepwb.dynamic import lag_name as _lag_name

    return _lag_name(column, lag)


def lagged(ds: Dataset, lags: dict[str, Sequence[int]], target: str | None = None) -> Dataset:
    """A NARX regressor table of ``ds``: :func:`gepwb.dynamic.lagged` (which documents it)."""
    from gepwb.dynamic import lagged as _lagged

    return _lagged(ds, lags, target)
