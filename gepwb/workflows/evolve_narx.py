"""Floor 3: ``gepwb evolve-narx`` as a function: a NARX-form GEP formula for u -> y.

:func:`evolve_narx` reads the training (and validation) record, fits a
:class:`gepwb.engine.narx.GEPNARX` built from the orders and every engine parameter, and lets
:func:`gepwb.workflows.dynamic_run.run_dynamic` score it one-step-ahead and in free run and
write the dynamic run folder. It prints nothing.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.bundled import resolve_data
from gepwb.workflows.evolve import dask_client, read_columns, resolve_functions


@dataclass
class NarxResult:
    """The fitted model, its scores (``{split: {"one_step": S, "free_run": S}}``) and folder."""

    model: Any
    metrics: dict[str, Any]
    seconds: float
    folder: Path
    data_files: dict[str, Path]
    train_rows: tuple[np.ndarray, np.ndarray] | None = None  # regressor table, targets


def regressor_rows(model: Any, u: np.ndarray, y: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray] | None:
    """The fitted model's regressor table on a record (what the formula reads), or None."""
    from gepwb.dynamic import regressors

    lags = getattr(model, "lags_", None)
    return None if lags is None else regressors(u, y, lags)


def read_record(data: str | os.PathLike[str], u_col: str, y_col: str
                ) -> tuple[Path, tuple[np.ndarray, np.ndarray]]:
    """The file ``data`` names (a path or a bundled name) and its input and output columns."""
    path = resolve_data(data)
    ds = read_columns(path, [u_col, y_col])
    return path, (ds.column(u_col).copy(), ds.column(y_col).copy())


def evolve_narx(
    *,
    data: str | os.PathLike[str],
    input_col: str,
    output_col: str,
    out: str | os.PathLike[str],
    orders: Mapping[str, int],
    engine: Mapping[str, Any],
    validate: str | os.PathLike[str] | None = None,
    scheduler: str | None = None,
    command: str = "gepwb evolve-narx",
    on_generation: Callable[[int, int, float], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> NarxResult:
    """Evolve y(t) = f(y(t-1..na), u(t-nk..t-nk-nb+1)) on ``data``; write the run folder."""
    from gepwb.engine.narx import GEPNARX
    from gepwb.workflows.dynamic_run import run_dynamic

    engine = dict(engine)
    engine["functions"] = resolve_functions(engine.get("functions", "+,-,*,/,sq,tanh"))
    train_path, train = read_record(data, input_col, output_col)
    files = {"train": train_path}
    validation = None
    if validate is not None:
        files["validation"], validation = read_record(validate, input_col, output_col)
    model = GEPNARX(**dict(orders), **engine, on_generation=on_generation)
    params = {"input": input_col, "output": output_col,
              **{k: v for k, v in model.get_params().items()
                 if k not in ("progress", "on_generation")}}
    if on_start is not None:
        on_start()
    t0 = time.perf_counter()
    with dask_client(engine.get("backend"), scheduler, int(engine.get("n_jobs", 1))):
        result = run_dynamic(model, train, validation, out, command=command, parameters=params,
                             data_files=files, output_name=output_col)
    return NarxResult(model=model, metrics=result["metrics"],
                      seconds=time.perf_counter() - t0, folder=Path(result["out_dir"]),
                      data_files=files, train_rows=regressor_rows(model, *train))
