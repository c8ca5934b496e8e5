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


def _signal_names(model: Any) -> tuple[list[str], list[list[int]]]:
    """The model's own input names in its regressors (``u``, or ``u1``, ``u2``, ...) and
    their delays."""
    lags = model.lags_
    names = ["u"] if lags.n_inputs == 1 else [f"u{i + 1}" for i in range(lags.n_inputs)]
    return names, lags.input_lags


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


def difference_equation_tex(model: Any, inputs: list[str], output: str) -> str:
    """``formula.tex`` of a NARX run: y(t) = f(y(t-1), ..., u(t-nk), ...) in LaTeX."""
    import sympy as sp

    from gepwb.export import to_sympy
    from gepwb.export.latex_export import name_latex

    t = sp.Symbol("t")
    lags, formula = model.lags_, model.formula_
    expr = to_sympy(formula, exact=False)
    ours, delays = _signal_names(model)
    sub: dict[str, Any] = {f"y_lag{i}": sp.Function(name_latex(output))(t - i)
                           for i in range(1, lags.na + 1)}
    for code, real, ks in zip(ours, inputs, delays, strict=True):
        sub.update({(f"{code}_lag{k}" if k else code): sp.Function(name_latex(real))(t - k)
                    for k in ks})
    expr = expr.subs({s: sub[s.name] for s in expr.free_symbols if s.name in sub})
    expr = expr.xreplace({n: sp.Float(n, 6) for n in expr.atoms(sp.Float)})
    regs = ", ".join(model.feature_names_in_)
    return (f"% GEP-NARX difference equation (thesis Eq. 8.17); regressors {regs}; constants "
            f"to 6 digits (formula.json holds them exactly)\n"
            f"{name_latex(output)}(t) = {sp.latex(expr)}\n")


def simulate_source(model: Any, inputs: Sequence[str]) -> str:
    """Python source of ``simulate(*, y_init, <one keyword per input column>)`` for
    formula.py: the free run of the one-step ``model``, NaN from the sample where it leaves
    the finite numbers or the bound."""
    from gepwb.export.names import code_names

    lags = model.lags_
    ours, delays = _signal_names(model)
    kw = code_names(list(inputs))
    kwargs = [f"y_lag{i}=y[t - {i}]" for i in range(1, lags.na + 1)]
    for code, arg, ks in zip(ours, kw, delays, strict=True):
        kwargs += [f"{code}_lag{k}={arg}[t - {k}]" if k else f"{code}={arg}[t]" for k in ks]
    named = ", ".join(f"{c} is {a}" for c, a in zip(_signal_names(model)[0], kw, strict=True))
    ours = kw
    args = ", ".join(ours)
    lines = [
        "", "", f"MAX_LAG = {lags.max_lag}", f"BOUND = {float(model.bound_)!r}",
        f"INPUTS = {tuple(ours)!r}", f"# in the regressors' names, {named}", "", "",
        f"def simulate(*, y_init, {args}):",
        '    """Free run (parallel model): y(t) from its own past outputs, started from the first',
        "    MAX_LAG values of y_init; as long as the inputs; NaN from the sample where it",
        '    diverges (non-finite or |y| > BOUND)."""',
    ]
    lines += [f"    {c} = np.asarray({c}, dtype=float).ravel()" for c in ours]
    lines += [
        "    y0 = np.asarray(y_init, dtype=float).ravel()",
        "    if y0.size < MAX_LAG:",
        '        raise ValueError(f"simulate needs {MAX_LAG} initial outputs")',
        *([f"    if len({{{', '.join(f'{c}.size' for c in ours)}}}) != 1:",
           '        raise ValueError("the inputs must have the same length")']
          if len(ours) > 1 else []),
        f"    y = np.full({ours[0]}.size, np.nan)",
        "    y[:MAX_LAG] = y0[:MAX_LAG]",
        "    for t in range(MAX_LAG, y.size):",
        f"        v = float(model({', '.join(kwargs)}))",
        "        if not np.isfinite(v) or abs(v) > BOUND:",
        "            break",
        "        y[t] = v",
        "    return y",
    ]
    return "\n".join(lines) + "\n"


def simulate_c_source(model: Any, inputs: Sequence[str]) -> str:
    """C99 ``simulate`` for formula.c: the free run of ``model`` over n samples in place, one
    input array per input column (named after it)."""
    from gepwb.export.names import code_names

    lags = model.lags_
    _, delays = _signal_names(model)
    ours = code_names(list(inputs))
    args = [f"y[t - {i}]" for i in range(1, lags.na + 1)]
    for code, ks in zip(ours, delays, strict=True):
        args += [f"{code}[t - {k}]" for k in ks]
    params = ", ".join(f"const double *{c}" for c in ours)
    return "\n".join([
        "", f"#define GEPWB_MAX_LAG {lags.max_lag}",
        f"#define GEPWB_BOUND {float(model.bound_)!r}", "",
        "/* Free run: y[0..GEPWB_MAX_LAG-1] hold the initial outputs; fills the rest of y from",
        "   the inputs; returns n, or the sample where it diverged (from there y is NAN). */",
        f"int simulate(int n, double *y, {params})", "{",
        "    for (int t = GEPWB_MAX_LAG; t < n; ++t) {",
        f"        const double v = model({', '.join(args)});",
        "        if (!isfinite(v) || fabs(v) > GEPWB_BOUND) {",
        "            for (int s = t; s < n; ++s) y[s] = NAN;",
        "            return t;", "        }", "        y[t] = v;", "    }", "    return n;", "}",
        ""])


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
