"""Floor 3: ``gepwb evolve`` as a function: read, split, evolve, export, write the run folder.

:func:`evolve_steady` checks everything the user can get wrong before the evolution starts
(columns, names the exports cannot carry, a constant target, too few rows, unknown functions),
fits a :class:`gepwb.engine.regressor.GEPRegressor` with the given engine parameters, renders
the formula once in every export form and writes the steady-state run folder all-or-nothing
(:func:`gepwb.workflows.steady_run.write_steady_run`). It prints nothing: the caller passes a
``stage`` context factory and an ``on_generation`` hook, and gets an :class:`EvolveResult`.

The split uses ``split_seed`` (the CLI's ``--split-seed``, by default ``--seed``) and the
evolution uses the engine's ``random_state``, so the split can stay fixed while the evolution
varies.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.bundled import resolve_data
from gepwb.data import DataError, Dataset, read_csv, read_table, split_indices
from gepwb.errors import GepwbError

Stage = Callable[[str], contextlib.AbstractContextManager]


@contextlib.contextmanager
def _quiet_stage(text: str) -> Iterator[None]:
    yield


@dataclass
class EvolveResult:
    """What one ``evolve`` produced: the fitted model, the split, scores and the folder."""

    model: Any
    X: np.ndarray
    y: np.ndarray
    train_idx: np.ndarray
    test_idx: np.ndarray
    metrics: dict[str, dict[str, float]]
    seconds: float
    folder: Path
    data_file: Path
    runs: list[dict[str, Any]] = field(default_factory=list)


def check_columns(target: str, features: Sequence[str]) -> None:
    """Distinct features, not the target, and names every export can carry."""
    features = list(features)
    if len(set(features)) != len(features):
        dup = sorted({f for f in features if features.count(f) > 1})
        raise GepwbError(f"feature column(s) given twice: {', '.join(dup)}")
    if target in features:
        raise GepwbError(f"target column '{target}' is also listed as a feature; drop it from "
                         "--features")
    from gepwb.export.c_export import check_c_names
    from gepwb.export.python_export import check_python_names

    check_python_names(features)
    check_c_names(features)
    from gepwb.export.names import check_feature_name

    check_feature_name(target, "target name")  # printed in formula.tex and the plots


def read_columns(path: str | os.PathLike[str], names: Sequence[str]) -> Dataset:
    """:func:`gepwb.data.read_csv` requiring ``names``; a missing column that is a near miss of
    one in the header is named (``did you mean``), so a typo is fixed at once."""
    import difflib

    try:
        return read_csv(path, require=list(names))
    except DataError as exc:
        missing = next((n for n in names if str(exc).startswith(f"column '{n}' not found")), None)
        if missing is None:
            raise
        header = read_table(Path(path))[0]
        close = difflib.get_close_matches(missing, header, n=1, cutoff=0.6)
        if not close:
            raise
        raise DataError(f"column '{missing}' not found in {path}; did you mean '{close[0]}'? "
                        f"(columns: {', '.join(header)})") from None


def split_rows(n_rows: int, test_size: int | None, test_frac: float | None,
               seed: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gepwb.data.split_indices`, its "too few rows" naming the options to change."""
    try:
        return split_indices(n_rows, test_size=test_size, test_frac=test_frac, seed=seed)
    except DataError as exc:
        if "too few rows" in str(exc) and (test_size or test_frac):
            raise DataError(f"{exc}; hold out fewer rows (--test-size / --test-frac)") from None
        raise


def check_target_not_constant(target: str, y: np.ndarray, where: str) -> None:
    """A constant target column is refused (one line naming it and where it is constant)."""
    if y.size and np.ptp(y) == 0.0:
        raise DataError(f"target column '{target}' is constant ({float(y[0])!r}) {where}")


def resolve_functions(text: str | Sequence[str]) -> tuple[str, ...]:
    """Primitive names of a ``--functions`` list; an unknown name is a one-line error."""
    from gepwb.engine.primitives import resolve_functions as resolve

    try:
        return tuple(p.name for p in resolve(text))
    except (ValueError, KeyError) as exc:
        raise GepwbError(str(exc).strip("'\"")) from None


@contextlib.contextmanager
def dask_client(backend: str | None, scheduler: str | None, n_jobs: int) -> Iterator[None]:
    """With ``backend == "dask"``, connect a ``distributed.Client`` for the run's duration."""
    if backend != "dask":
        yield
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise GepwbError("--backend dask needs the dask extra: pip install 'gepwb[dask]'") from None
    if scheduler:
        with Client(scheduler):
            yield
    else:
        workers = n_jobs if n_jobs > 0 else (os.cpu_count() or 1)
        with LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None,
                          processes=True) as cluster, Client(cluster):
            yield


def _history_table(history: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]] | None:
    if not history:
        return None
    cols = list(history[0])
    rows = [["" if h.get(c) is None else h.get(c) for c in cols] for h in history]
    return cols, rows


def _jsonable(v: Any) -> Any:
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return repr(v)


def evolve_steady(
    *,
    data: str | os.PathLike[str],
    target: str,
    features: Sequence[str],
    out: str | os.PathLike[str],
    engine: Mapping[str, Any],
    test_size: int | None = None,
    test_frac: float | None = None,
    split_seed: int = 0,
    scheduler: str | None = None,
    command: str = "gepwb evolve",
    parameters: Mapping[str, Any] | None = None,
    on_generation: Callable[[int, int, float], None] | None = None,
    stage: Stage = _quiet_stage,
    on_start: Callable[[], None] | None = None,
) -> EvolveResult:
    """Evolve ``target`` from ``features`` of the CSV (or bundled dataset) ``data``; write
    the run folder ``out``. ``engine`` holds the ``GEPRegressor`` parameters; ``on_start`` is
    called once every input is checked, just before the evolution; ``on_generation(run,
    generation, best_loss)`` is the engine's progress hook."""
    engine = dict(engine)
    engine["functions"] = resolve_functions(engine.get("functions", "add,sub,mul,div"))
    features = list(features)
    check_columns(target, features)
    path = resolve_data(data)
    ds = read_columns(path, [target, *features])
    X, y = ds.matrix(features), ds.column(target)
    check_target_not_constant(target, y, f"in {path}")
    train_idx, test_idx = split_rows(ds.n_rows, test_size, test_frac, split_seed)
    check_target_not_constant(target, y[train_idx], "on the training rows")
    from gepwb.runfolder import check_space, run_folder_bytes

    # a full disk is found now, not after the fit (measured size of the folder, with a margin)
    check_space(out, run_folder_bytes(ds.n_rows, int(engine.get("generations", 0) or 0)))

    from gepwb.engine.regressor import GEPRegressor

    model = GEPRegressor(**engine, on_generation=on_generation)
    if on_start is not None:
        on_start()
    t0 = time.perf_counter()
    try:
        with dask_client(engine.get("backend"), scheduler, int(engine.get("n_jobs", 1))):
            model.fit(X[train_idx], y[train_idx], feature_names=features,
                      X_test=X[test_idx] if test_idx.size else None,
                      y_test=y[test_idx] if test_idx.size else None)
    except ValueError as exc:
        raise GepwbError(f"evolution failed: {exc}") from None
    seconds = time.perf_counter() - t0
    y_pred = np.asarray(model.predict(X), dtype=float)
    folder = write_evolve_folder(out, model, command=command, parameters=parameters or {},
                                 data_file=path, target=target, features=features, y=y,
                                 y_pred=y_pred, train_idx=train_idx, test_idx=test_idx,
                                 seconds=seconds, stage=stage, X=X)
    from gepwb.workflows.steady_run import split_scores

    return EvolveResult(model=model, X=X, y=y, train_idx=train_idx, test_idx=test_idx,
                        metrics=split_scores(y, y_pred, train_idx, test_idx), seconds=seconds,
                        folder=folder, data_file=path,
                        runs=list(getattr(model, "runs_", []) or []))


def write_evolve_folder(out: str | os.PathLike[str], model: Any, *, command: str,
                        parameters: Mapping[str, Any], data_file: str | os.PathLike[str],
                        target: str, features: Sequence[str], y: np.ndarray,
                        y_pred: np.ndarray, train_idx: np.ndarray, test_idx: np.ndarray,
                        seconds: float, stage: Stage = _quiet_stage,
                        X: np.ndarray | None = None) -> Path:
    """The run folder of a fitted ``GEPRegressor``: every export of its formula, its history,
    ``evolution.json`` (time, evaluations, runs) and the steady-state files."""
    from gepwb.export import formula_to_json, to_c, to_latex, to_python, to_sympy_string
    from gepwb.runfolder import raise_for_failed, try_export
    from gepwb.workflows.steady_run import write_steady_run

    best = model.best_
    failed: dict[str, str] = {}  # an export that fails must not lose the fit
    tr = np.asarray(train_idx, dtype=int)
    from functools import partial

    from gepwb.workflows.export import envelope_with_protections, model_box

    box = model_box(model)  # protections the envelope proves idle are dropped (exports)
    with stage("exporting the formula (SymPy, LaTeX, Python, C)"):
        formula_txt = try_export(failed, "formula.txt", to_sympy_string, best, box=box)
        formula_tex = try_export(failed, "formula.tex", to_latex, best, target=target,
                                 X=None if X is None else np.asarray(X)[tr], y=y[tr], box=box)
        formula_py = try_export(failed, "formula.py", to_python, best, box=box)
        formula_c = try_export(failed, "formula.c", to_c, best, box=box)
    pareto_text, envelope_json = _pareto_and_envelope(model, failed,
                                                      partial(to_sympy_string, box=box))
    envelope_json = envelope_with_protections(envelope_json, best, box)
    params = dict(parameters)
    params["regressor"] = {k: _jsonable(v) for k, v in model.get_params().items()
                           if k not in ("progress", "on_generation")}
    history = list(getattr(model, "history_", []) or [])
    with stage(f"writing the run folder {out}"):
        folder = write_steady_run(
            out, command=command, parameters=params, data_file=data_file, target=target,
            features=features, y=y, y_pred=y_pred, train_idx=train_idx, test_idx=test_idx,
            formula_tex=formula_tex, formula_py=formula_py, formula_txt=formula_txt,
            formula_c=formula_c, history=_history_table(history),
            extra_json={"evolution.json": {
                "seconds": seconds,
                "n_evaluations": int(getattr(model, "n_evaluations_", 0)),
                "generations_run": len(history),
                "best_run": int(getattr(model, "best_run_", 0)),
                "runs": [{k: _jsonable(v) for k, v in r.items()}
                         for r in getattr(model, "runs_", []) or []],
                "formula": formula_txt,
                "notes": list(getattr(model, "notes_", []) or []),
            }, **({"envelope.json": envelope_json} if envelope_json is not None else {})},
            extra_text={"formula.json": formula_to_json(best),
                        **({"pareto.csv": pareto_text} if pareto_text is not None else {})},
            title=f"GEP: {target}",
        )
    raise_for_failed(failed, folder)
    return folder


def _pareto_and_envelope(model: Any, failed: dict[str, str],
                         to_string: Callable[[Any], str]) -> tuple[str | None, dict | None]:
    """``pareto.csv`` (every archived model, formulas in formula.txt's SymPy form, ``chosen``
    on the final one) and ``envelope.json`` of a fitted GEPRegressor (None without them)."""
    from gepwb.engine.envelope import envelope_record
    from gepwb.engine.pareto import pareto_csv_text

    front = list(getattr(model, "pareto_", []) or [])
    chosen = [i for i, row in enumerate(front) if row["chosen"]]
    text = None
    if front and chosen:
        try:
            text = pareto_csv_text([r["complexity"] for r in front],
                                   [r["train_loss"] for r in front],
                                   [r["validation_loss"] for r in front],
                                   [_formula_cell(to_string, r["formula"]) for r in front],
                                   chosen[0])
        except Exception as exc:  # an export that fails must not lose the fit
            failed["pareto.csv"] = f"{type(exc).__name__}: {exc}"
    result = getattr(model, "envelope_", None)
    if result is None:
        return text, None
    record = envelope_record(result)
    shape = getattr(model, "shape_", None)
    if shape:  # one object per shape constraint (gepwb.engine.shape.ShapeResult.record)
        record["shape"] = [r.record() for r in shape]
    return text, _finite_json(record)


def _formula_cell(to_string: Callable[[Any], str], formula: Any) -> str:
    """An archived model's SymPy text; empty where the model is too large for a SymPy form
    (formula.txt has none either), so one huge archived model does not cost the whole file."""
    from gepwb.errors import GepwbError

    try:
        return to_string(formula)
    except GepwbError:
        return ""


def _finite_json(obj: Any) -> Any:
    """JSON has no inf or NaN: those become null."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    return obj
