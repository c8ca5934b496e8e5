"""Floor 3: apply a saved run to new data (``gepwb predict RUN --data CSV --out CSV``).

The output CSV holds the data's rows as they are (every column, text included) plus a
``y_pred`` column: the steady model's predictions, or a NARX run's free-run simulation from the
record's inputs (every input column of the run) and its first measured outputs (empty cells
from a divergence on). The model is
:func:`gepwb.load_run`'s: rebuilt from ``formula.json`` without executing anything.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.data import DataError, format_float, read_csv, read_table, write_csv
from gepwb.load import load_run

PRED_COLUMN = "y_pred"


def predict_csv(run_dir: str | os.PathLike[str], data_csv: str | os.PathLike[str],
                out_csv: str | os.PathLike[str], *, sep: str | None = None) -> dict[str, Any]:
    """Predict every row of ``data_csv`` with the run's model; write ``out_csv``.

    Returns ``{"rows", "kind", "features", "out", "empty"}`` (``empty``: rows whose prediction
    is not finite, written as empty cells). Errors are one-line :class:`DataError` /
    :class:`gepwb.errors.GepwbError`; nothing is written then, also when a steady model gives
    no finite prediction on any row.
    """
    model = load_run(run_dir)
    header, rows, used_sep = read_table(data_csv, sep=sep)
    if PRED_COLUMN in header:
        raise DataError(f"{data_csv} already has a '{PRED_COLUMN}' column; rename it first")
    if model.kind == "narx":
        *u_names, y_name = model.input_names
        ds = read_csv(data_csv, require=u_names, sep=sep)
        y = ds.column(y_name)
        m = model.max_lag
        if ds.n_rows <= m:
            raise DataError(f"{data_csv} has {ds.n_rows} rows; the free run needs more than {m}")
        if not np.all(np.isfinite(y[:m])):
            raise DataError(f"the first {m} values of '{y_name}' in {data_csv} must be numbers "
                            "(the free run starts from them)")
        y_pred = model.simulate(ds.matrix(u_names), y[:m])
    else:
        ds = read_csv(data_csv, require=model.feature_names, sep=sep)
        y_pred = model.predict(ds.matrix(model.feature_names))
    y_pred = np.asarray(y_pred, dtype=float)
    empty = int(np.count_nonzero(~np.isfinite(y_pred)))
    if model.kind == "steady" and y_pred.size and empty == y_pred.size:
        raise DataError(f"the run's formula gives no finite prediction on any of the "
                        f"{y_pred.size} rows of {data_csv} (every value overflows or is "
                        "undefined); nothing written")
    out_rows = [[*row, format_float(v) if math.isfinite(v) else ""]
                for row, v in zip(rows, y_pred.tolist(), strict=True)]
    write_csv(out_csv, [*header, PRED_COLUMN], out_rows, sep=used_sep)  # the data's separator
    return {"rows": len(out_rows), "kind": model.kind, "features": model.feature_names,
            "out": str(Path(out_csv)), "empty": empty}
