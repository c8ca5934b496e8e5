"""Floor 1: one vocabulary for data.

A dataset is a CSV with a snake_case header whose names carry their unit, plus a sidecar
``NAME.meta.json`` (units, provenance, generator parameters, seed, package version); see
``shared/design.md``. Everything that reads or writes tables goes through this module, so that
every command validates input the same way and every write is atomic.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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


def read_csv(path: str | os.PathLike[str], *, require: Sequence[str] = ()) -> Dataset:
    """Read a numeric CSV (and its sidecar metadata when present).

    ``require`` names columns that must exist, be numeric and finite. Columns that are not
    required may hold text; they become NaN. Errors are :class:`DataError` with one line.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"data file not found: {p}")
    with p.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise DataError(f"data file is empty: {p}") from None
        rows = [r for r in reader if r and any(c.strip() for c in r)]
    for name in require:
        if name not in header:
            raise DataError(f"column '{name}' not found in {p}; columns are {', '.join(header)}")
    values = np.full((len(rows), len(header)), np.nan)
    required = set(require)
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise DataError(f"{p}: row {i} has {len(row)} fields, header has {len(header)}")
        for j, cell in enumerate(row):
            try:
                values[i, j] = float(cell)
            except ValueError:
                if header[j] in required:
                    raise DataError(
                        f"column '{header[j]}' is not numeric in {p} (row {i}: {cell!r})"
                    ) from None
    meta: dict[str, Any] = {}
    mp = meta_path(p)
    if mp.is_file():
        meta = json.loads(mp.read_text())
    ds = Dataset(header, values, meta, str(p))
    ds.require_finite(require)
    return ds


def file_sha256(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


# ----------------------------------------------------------------------------- atomic writes


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p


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


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    text = json.dumps(_clean_json(json.loads(json.dumps(obj, default=_json_default))), indent=2)
    return atomic_write_text(path, text + "\n")


def format_float(x: float) -> str:
    """Shortest round-trip repr of a float (so CSVs reload bit-identically)."""
    return repr(float(x))


def write_csv(
    path: str | os.PathLike[str],
    columns: Sequence[str],
    data: Sequence[Sequence[Any]] | np.ndarray,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Atomically write a CSV (floats in round-trip repr) and, if given, its sidecar meta."""
    lines = [",".join(columns)]
    for row in data:
        cells = []
        for v in row:
            if isinstance(v, (float, np.floating)):
                cells.append(format_float(v))
            else:
                cells.append(str(v))
        lines.append(",".join(cells))
    out = atomic_write_text(path, "\n".join(lines) + "\n")
    if meta is not None:
        write_json(meta_path(path), dict(meta))
    return out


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
    """Name of a lagged copy of a column, e.g. ``torque_nm_lag1`` for torque_nm(t-1).

    The name stays a Python identifier so that every exporter can use it as an argument."""
    return f"{column}_lag{lag}" if lag else column


def lagged(ds: Dataset, lags: dict[str, Sequence[int]], target: str | None = None) -> Dataset:
    """A NARX regressor table: for each column, its copies delayed by the given lags.

    ``lagged(ds, {"torque_nm": [1, 2], "throttle_pct": [1, 2, 3]}, target="torque_nm")`` has the
    columns ``torque_nm_lag1, torque_nm_lag2, throttle_pct_lag1, ..., torque_nm`` and starts at
    the first row where every lag is available (``row`` in the metadata maps back). These
    columns are ordinary terminals for the GEP engine: y(t-1), u(t-2), ... (thesis Eq. 8.17).
    """
    if not lags:
        raise DataError("no lags given")
    max_lag = max((max(v) for v in lags.values() if len(v)), default=0)
    if any(int(k) < 0 for v in lags.values() for k in v):
        raise DataError("lags must be non-negative")
    if ds.n_rows <= max_lag + 1:
        raise DataError(f"{ds.n_rows} rows are too few for a maximum lag of {max_lag}")
    rows = np.arange(max_lag, ds.n_rows)
    names: list[str] = []
    cols: list[np.ndarray] = []
    for column, ks in lags.items():
        base = ds.column(column)
        for k in ks:
            names.append(lag_name(column, int(k)))
            cols.append(base[rows - int(k)])
    if target is not None:
        names.append(target)
        cols.append(ds.column(target)[rows])
    meta = dict(ds.meta)
    meta["lagged_from"] = {"source": ds.source, "lags": {k: list(v) for k, v in lags.items()},
                           "first_row": int(max_lag)}
    return Dataset(names, np.column_stack(cols), meta, ds.source)
