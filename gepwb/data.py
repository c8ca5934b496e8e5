"""Floor 1: one vocabulary for data.

A dataset is a CSV with a snake_case header whose names carry their unit, plus a sidecar
``NAME.meta.json`` (units, provenance, generator parameters, seed, package version); see the
data conventions in docs/guide.md. Everything that reads or writes tables goes through this
module, so that every command validates input the same way and every write is atomic.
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
import stat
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


def _not_regular(mode: int) -> str:
    """What a file that is not a regular file is, in words."""
    if stat.S_ISFIFO(mode):
        return "it is a FIFO"
    if stat.S_ISSOCK(mode):
        return "it is a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "it is a device"
    return "it is not a plain file"


def open_regular(path: str | os.PathLike[str], what: str = "data file") -> int:
    """A file descriptor for reading ``path``, which must be a regular file.

    The file is opened with ``O_NONBLOCK`` and checked with ``fstat`` before anything is read,
    so a FIFO, socket or device never blocks the command: it is refused with one
    :class:`DataError` line (``... is not a regular file (it is a FIFO)``), as is a
    folder (``... is a folder, not a file``) and a missing path (``... not found: PATH``).
    """
    shown = os.fspath(path)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(shown, flags)
    except (FileNotFoundError, NotADirectoryError):
        raise DataError(f"{what} not found: {shown}") from None
    except IsADirectoryError:
        raise DataError(f"{what} {shown} is a folder, not a file") from None
    except OSError as exc:
        with contextlib.suppress(OSError):  # a socket cannot be opened: say what it is
            mode = os.stat(shown).st_mode
            if not stat.S_ISREG(mode):
                raise DataError(f"{what} {shown} is not a regular file "
                                f"({_not_regular(mode)})") from None
        raise DataError(f"cannot read {what} {shown}: {exc.strerror or exc}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        if stat.S_ISDIR(mode):
            raise DataError(f"{what} {shown} is a folder, not a file")
        raise DataError(f"{what} {shown} is not a regular file ({_not_regular(mode)})")
    return fd


def read_regular(path: str | os.PathLike[str], what: str = "data file",
                 limit: int | None = None) -> bytes:
    """The bytes of the regular file ``path`` (:func:`open_regular`); beyond ``limit`` bytes
    it is refused with a :class:`DataError` naming the limit."""
    fd = open_regular(path, what)
    try:
        with os.fdopen(fd, "rb") as fh:
            raw = fh.read() if limit is None else fh.read(limit + 1)
    except OSError as exc:
        raise DataError(f"cannot read {what} {os.fspath(path)}: {exc.strerror or exc}") from None
    if limit is not None and len(raw) > limit:
        raise DataError(f"{what} {os.fspath(path)} is larger than the limit of {limit:,} bytes")
    return raw


def decode_text(raw: bytes, p: Path, what: str = "data file") -> str:
    """``raw`` as text: UTF-8 (a BOM is dropped) or UTF-16 with its BOM (see :func:`read_text`)."""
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


def read_text(path: str | os.PathLike[str], what: str = "data file") -> str:
    """A text file as ``str``: UTF-8 (a BOM is dropped) or UTF-16 with its BOM.

    Undecodable bytes, binary content, an unreadable file, a folder and anything that is not a
    regular file (a FIFO, a device: never read, so never a hang) raise :class:`DataError`
    (one line).
    """
    p = Path(path)
    return decode_text(read_regular(p, what), p, what)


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
    if not os.path.exists(mp):  # a FIFO or folder of that name is refused by read_text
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


_LINE = re.compile(r"[^\r\n]+")
_RAW_LINE = re.compile(rb"[^\r\n]+")
#: files from this size on are parsed by numpy's C reader first (:func:`_fast_values`)
FAST_PARSE_BYTES = 1 << 20


def _first_line(text: str) -> str | None:
    """The first line of ``text`` that is not blank (without splitting the whole text)."""
    return next((m.group() for m in _LINE.finditer(text) if m.group().strip()), None)


def _parse_table(text: str, p: Path, sep: str | None) -> tuple[list[str], list[list[str]], str]:
    first = _first_line(text)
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


def read_table(
    path: str | os.PathLike[str], *, sep: str | None = None
) -> tuple[list[str], list[list[str]], str]:
    """The header, the rows (as text cells) and the separator of a CSV (see :func:`read_csv`)."""
    p = Path(path)
    return _parse_table(read_text(p), p, sep)


def _fast_values(raw: bytes, sep: str | None, *, minimum: int = FAST_PARSE_BYTES
                 ) -> tuple[list[str], str, np.ndarray] | None:
    """Header, separator and values of a large plain numeric UTF-8 CSV, parsed by numpy's C
    reader (about 2 s and 200 MB for a million rows of four columns); None when the file is
    small or anything about it needs the general reader (quotes, ``\\r`` line ends, text or
    empty cells, decimal commas, a ragged row), which then gives the exact result or message.
    """
    if len(raw) < minimum or raw.startswith((b"\xff\xfe", b"\xfe\xff")) or b'"' in raw \
            or b"\r" in raw:
        return None
    start = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
    line = next((m for m in _RAW_LINE.finditer(raw, start) if m.group().strip()), None)
    if line is None:
        return None
    first = line.group().decode("utf-8")
    sep = _unescape_sep(sep) if sep is not None else _SEP.get() or detect_separator(first)
    header = [h.strip() for h in next(csv.reader([first], delimiter=sep,
                                                 skipinitialspace=True))]
    if not all(header):
        return None
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            values = np.loadtxt(io.BytesIO(raw), delimiter=sep, dtype=float, comments=None,
                                skiprows=raw.count(b"\n", 0, line.end()) + 1, ndmin=2,
                                encoding="utf-8")
    except (ValueError, TypeError, UnicodeDecodeError):
        return None
    if values.shape[1] != len(header) or not values.shape[0]:
        return None
    return header, sep, values


def _cell_values(header: list[str], rows: list[list[str]], sep: str, required: set[str],
                 p: Path) -> np.ndarray:
    """The cells as floats: NaN for text in a column that is not required."""
    values = np.full((len(rows), len(header)), np.nan)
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
    return values


def read_csv(
    path: str | os.PathLike[str], *, require: Sequence[str] = (), sep: str | None = None
) -> Dataset:
    """Read a numeric CSV (and its sidecar metadata when present).

    ``require`` names columns that must exist, be numeric, finite and of a magnitude the
    fitness can square. Columns that are not required may hold text; they become NaN. The
    separator is ``sep``, else the one of :func:`csv_separator`, else detected from the header
    (``,``, ``;``, tab or ``|``); with ``;`` or tab, decimal commas (``1,5``) are read too. A UTF-8
    BOM, quoted headers and spaces around names are fine. Errors are :class:`DataError`, one line.
    Large plain numeric files take numpy's fast reader (:func:`_fast_values`), same values.
    """
    p = Path(path)
    raw = read_regular(p)
    fast = None
    if len(raw) >= FAST_PARSE_BYTES and decode_text(raw, p) is not None:  # checked, not kept
        fast = _fast_values(raw, sep)
    if fast is not None:
        header, sep, values = fast
    else:
        header, rows, sep = _parse_table(decode_text(raw, p), p, sep)
    del raw
    for name in require:
        if name not in header:
            raise DataError(f"column '{name}' not found in {p}; columns are {', '.join(header)}")
    if fast is None:
        values = _cell_values(header, rows, sep, set(require), p)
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
