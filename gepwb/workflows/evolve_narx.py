"""Floor 3: ``gepwb evolve-narx`` as a function: a NARX-form GEP formula for u -> y.

:func:`evolve_narx` reads the training (and validation) record, fits a
:class:`gepwb.engine.narx.GEPNARX` built from the orders and every engine parameter, and lets
:func:`gepwb.workflows.dynamic_run.run_dynamic` score it one-step-ahead and in free run and
write the dynamic run folder. It prints nothing.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.bundled import resolve_data
from gepwb.errors import GepwbError
from gepwb.export.narx_export import (
    difference_equation_tex,
    simulate_c_source,
    simulate_source,
)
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


def input_columns(input_col: str | Sequence[str], output_col: str) -> list[str]:
    """The input columns: ``"throttle_pct,speed_rpm"`` or a list; distinct, not the output."""
    cols = [c.strip() for c in input_col.split(",")] if isinstance(input_col, str) \
        else [str(c).strip() for c in input_col]
    if not cols or not all(cols):
        raise GepwbError(f"--input needs column names separated by commas, got {input_col!r}")
    twice = sorted({c for c in cols if cols.count(c) > 1})
    if twice:
        raise GepwbError(f"input column {twice[0]} is given twice")
    if output_col in cols:
        raise GepwbError(f"the output column {output_col} is also given as an input")
    return cols


def per_input(name: str, value: Any, n_inputs: int) -> Any:
    """An order given once for every input (``2``), or one per input (``2,1`` / [2, 1]), as
    an int or a tuple of as many ints as there are inputs; None stays None (chosen)."""
    if value is None or np.ndim(value) == 0 and not isinstance(value, str):
        return value
    items = [v.strip() for v in value.split(",")] if isinstance(value, str) else list(value)
    try:
        vals = tuple(int(v) for v in items)
    except (TypeError, ValueError):
        raise GepwbError(f"--{name} must be integers, got {value!r}") from None
    if any(v < 0 for v in vals):
        raise GepwbError(f"--{name} must be integers >= 0, got {value!r}")
    if len(vals) == 1:
        return vals[0]
    if len(vals) != n_inputs:
        raise GepwbError(f"--{name} gives {len(vals)} values for {n_inputs} input(s); give one "
                         "value for all or one per input")
    return vals


def narx_files(model: Any, inputs: list[str], output: str) -> dict[str, str]:
    """The formula files of a fitted GEP-NARX run folder (as a static run's, for a difference
    equation): formula.json, formula.txt, formula.tex, formula.py (``model`` one step,
    ``simulate`` free run) and formula.c."""
    from gepwb.export import formula_to_json, to_c, to_python, to_sympy_string

    f = model.formula_
    c_src = to_c(f)
    if "#include <math.h>" not in c_src:
        c_src = "#include <math.h>\n" + c_src
    files = {"formula.json": formula_to_json(f), "formula.txt": to_sympy_string(f) + "\n",
             "formula.tex": difference_equation_tex(model, inputs, output),
             "formula.py": to_python(f) + simulate_source(model, inputs),
             "formula.c": c_src + simulate_c_source(model, inputs)}
    if getattr(model, "pareto_", None) is not None:
        files["pareto.csv"] = pareto_text(model.pareto_)
    if getattr(model, "stability_", None) is not None:
        record = {"box": model.stability_["box"], "stability": model.stability_}
        files["envelope.json"] = json.dumps(record, indent=2) + "\n"
    return files


def pareto_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """``pareto.csv`` of a multigene GEP-NARX run: every scored model's size and free-run
    errors (:data:`gepwb.engine.narx_multigene.ARCHIVE_COLUMNS`), the chosen one marked."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    columns = list(rows[0]) if rows else []
    w.writerow(columns)
    for r in rows:
        w.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in columns])
    return buf.getvalue()


def read_record(data: str | os.PathLike[str], u_col: str | Sequence[str], y_col: str
                ) -> tuple[Path, tuple[np.ndarray, np.ndarray]]:
    """The file ``data`` names (a path or a bundled name) and its input and output columns:
    u 1-D for one input column, (samples, inputs) for several."""
    path = resolve_data(data)
    cols = [u_col] if isinstance(u_col, str) else list(u_col)
    ds = read_columns(path, [*cols, y_col])
    u = ds.column(cols[0]).copy() if len(cols) == 1 else ds.matrix(cols).copy()
    return path, (u, ds.column(y_col).copy())


def evolve_narx(
    *,
    data: str | os.PathLike[str],
    input_col: str | Sequence[str],
    output_col: str,
    out: str | os.PathLike[str],
    orders: Mapping[str, Any],
    engine: Mapping[str, Any],
    validate: str | os.PathLike[str] | None = None,
    scheduler: str | None = None,
    command: str = "gepwb evolve-narx",
    on_generation: Callable[[int, int, float], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> NarxResult:
    """Evolve y(t) = f(y(t-1..na), u_i(t-nk_i..t-nk_i-nb_i+1) for each input) on ``data``;
    write the run folder.

    ``input_col`` is one column, several comma-separated (``"throttle_pct,speed_rpm"``) or a
    list. ``orders`` holds ``na``, ``nb``, ``nk`` (``nb``/``nk``: one value for every input or
    one per input) and optionally GEP-NARX's ``focus``, ``k`` and its other parameters
    (:class:`gepwb.engine.narx.GEPNARX`); an order given as None is chosen on the training
    record (:meth:`GEPNARX.select_orders`), never on ``validate``."""
    from gepwb.engine.narx import GEPNARX
    from gepwb.workflows.dynamic_run import run_dynamic

    cols = input_columns(input_col, output_col)
    orders = dict(orders)
    for key in ("nb", "nk"):
        orders[key] = per_input(key, orders.get(key), len(cols))
    engine = dict(engine)
    engine["functions"] = resolve_functions(engine.get("functions", "+,-,*,/,sq,tanh"))
    train_path, train = read_record(data, cols, output_col)
    files = {"train": train_path}
    validation = None
    if validate is not None:
        files["validation"], validation = read_record(validate, cols, output_col)
    if any(orders.get(k) is None for k in ("na", "nb", "nk")):  # chosen on the training record
        chosen, _ = GEPNARX.select_orders(*train, **orders)
        orders.update(chosen)
    model = GEPNARX(**orders, **engine, on_generation=on_generation)
    params = {"input": ",".join(cols), "inputs": cols, "output": output_col,
              **{k: v for k, v in model.get_params().items()
                 if k not in ("progress", "on_generation")}}
    if on_start is not None:
        on_start()
    t0 = time.perf_counter()
    with dask_client(engine.get("backend"), scheduler, int(engine.get("n_jobs", 1))):
        result = run_dynamic(model, train, validation, out, command=command, parameters=params,
                             data_files=files, output_name=output_col,
                             extra_text=lambda m: narx_files(m, cols, output_col))
    return NarxResult(model=model, metrics=result["metrics"],
                      seconds=time.perf_counter() - t0, folder=Path(result["out_dir"]),
                      data_files=files, train_rows=regressor_rows(model, *train))
