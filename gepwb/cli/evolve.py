"""``gepwb evolve``: evolve a GEP formula for one column of a CSV and write its run folder.

Example (the thesis's 63/18 split of 81 rows, §8.2.2.3; GEP settings of Table 8.4)::

    gepwb evolve --data engine.csv --target torque_nm --features sa_deg,tp_pct,speed_rpm \\
        --test-size 18 --seed 1 --generations 3000 --population 50 --head 8 --genes 3 \\
        --linker add --functions +,-,*,/,sqrt,exp,ln --jobs 2 --out results/gep_torque

Every problem the user can fix (missing file or column, non-numeric or non-finite values, a
constant target, too few rows for the split, an unknown function) is found before the
evolution starts and reported in one line (exit code 2); the run folder is written
all-or-nothing by :func:`gepwb.workflows.steady_run.write_steady_run`, with ``formula.json``
beside the formula files so that ``gepwb export`` can render the formula again later.
"""

from __future__ import annotations

import argparse
import contextlib
import shlex
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from gepwb.cli.common import add_split_args, csv_list, positive_int
from gepwb.data import DataError, read_csv, split_indices
from gepwb.errors import GepwbError

FITNESS_CHOICES = ("rmse", "mse", "mae", "r2", "selection-range")
SELECTION_CHOICES = ("tournament", "roulette")


def _jobs(text: str) -> int:
    v = int(text)
    if v == 0:
        raise argparse.ArgumentTypeError("--jobs must be a positive count or negative (joblib)")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evolve",
        help="evolve a GEP formula for a CSV column and write a run folder",
        description="Gene Expression Programming symbolic regression of --target on "
        "--features; writes manifest.json, metrics.json, predictions.csv, formula.{tex,py,txt,"
        "c,json}, history.csv and parity.png in --out.",
    )
    p.add_argument("--data", required=True, help="input CSV")
    p.add_argument("--target", required=True, help="column to model")
    p.add_argument("--features", required=True, type=csv_list, help="input columns, A,B,C")
    add_split_args(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the split and the evolution")
    p.add_argument("--generations", type=positive_int, default=200)
    p.add_argument("--population", type=positive_int, default=50)
    p.add_argument("--head", type=positive_int, default=8, help="head length h")
    p.add_argument("--genes", type=positive_int, default=3, help="genes per chromosome")
    p.add_argument("--linker", choices=("add", "mul"), default="add")
    p.add_argument(
        "--functions",
        default="add,sub,mul,div",
        help="function set, names or aliases: add,sub,mul,div,pow,exp,ln,log10,sqrt,sq,cube,"
        "inv,sin,cos,tanh (or +,-,*,/,^,log,x2,x3,1/x)",
    )
    p.add_argument(
        "--constants",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="random numerical constants (a Dc domain; default on)",
    )
    p.add_argument("--n-constants", type=positive_int, default=10, help="constants per gene")
    p.add_argument("--fitness", choices=FITNESS_CHOICES, default="rmse")
    p.add_argument("--selection", choices=SELECTION_CHOICES, default="tournament")
    p.add_argument(
        "--no-linear-scaling",
        action="store_true",
        help="fit the raw formula (no intercept + slope * formula output map)",
    )
    p.add_argument("--runs", type=positive_int, default=1, help="independent runs; best kept")
    p.add_argument("--jobs", type=_jobs, default=1, help="parallel joblib workers")
    p.add_argument("--backend", default=None,
                   help="joblib backend for --jobs > 1: loky (default), threading, "
                   "multiprocessing, or dask (needs gepwb[dask])")
    p.add_argument("--scheduler", default=None,
                   help="with --backend dask: address of a running Dask scheduler "
                   "(default: a local cluster for this run)")
    p.add_argument("--checkpoint", default=None, help="checkpoint file (written, resumed)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--out", required=True, help="run folder to write")
    p.set_defaults(func=run)


def _command_line(args: argparse.Namespace) -> str:
    parts = ["gepwb", "evolve", "--data", args.data, "--target", args.target]
    parts += ["--features", ",".join(args.features)]
    if args.test_size is not None:
        parts += ["--test-size", str(args.test_size)]
    if args.test_frac is not None:
        parts += ["--test-frac", repr(args.test_frac)]
    for flag in ("seed", "generations", "population", "head", "genes", "linker", "functions"):
        parts += [f"--{flag}", str(getattr(args, flag))]
    parts += ["--constants" if args.constants else "--no-constants"]
    parts += ["--n-constants", str(args.n_constants), "--fitness", args.fitness]
    parts += ["--selection", args.selection, "--runs", str(args.runs), "--jobs", str(args.jobs)]
    if args.no_linear_scaling:
        parts.append("--no-linear-scaling")
    if args.checkpoint:
        parts += ["--checkpoint", args.checkpoint]
    parts += ["--out", args.out]
    return shlex.join(parts)


def _check_columns(target: str, features: list[str]) -> None:
    if len(set(features)) != len(features):
        dup = sorted({f for f in features if features.count(f) > 1})
        raise GepwbError(f"feature column(s) given twice: {', '.join(dup)}")
    if target in features:
        raise GepwbError(f"target column '{target}' is also listed as a feature")
    from gepwb.export.c_export import check_c_names
    from gepwb.export.python_export import check_python_names

    check_python_names(features)
    check_c_names(features)


def _check_target(target: str, y: np.ndarray, where: str) -> None:
    if y.size and np.ptp(y) == 0.0:
        raise DataError(f"target column '{target}' is constant ({float(y[0])!r}) {where}")


def _history_table(history: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]] | None:
    if not history:
        return None
    cols = list(history[0])
    rows = [["" if h.get(c) is None else h.get(c) for c in cols] for h in history]
    return cols, rows


@contextlib.contextmanager
def _dask_client(args: argparse.Namespace) -> Iterator[None]:
    """With ``--backend dask``, connect a ``distributed.Client`` for the run's duration."""
    if args.backend != "dask":
        yield
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise GepwbError("--backend dask needs the dask extra: pip install 'gepwb[dask]'") from None
    if args.scheduler:
        with Client(args.scheduler):
            yield
    else:
        with LocalCluster(n_workers=args.jobs, threads_per_worker=1, dashboard_address=None,
                          processes=True) as cluster, Client(cluster):
            yield


def run(args: argparse.Namespace) -> int:
    from gepwb.engine.primitives import resolve_functions

    try:
        functions = tuple(p.name for p in resolve_functions(args.functions))
    except ValueError as exc:
        raise GepwbError(str(exc)) from None
    features = list(args.features)
    _check_columns(args.target, features)
    ds = read_csv(args.data, require=[args.target, *features])
    X = ds.matrix(features)
    y = ds.column(args.target)
    _check_target(args.target, y, f"in {args.data}")
    train_idx, test_idx = split_indices(
        ds.n_rows, test_size=args.test_size, test_frac=args.test_frac, seed=args.seed
    )
    _check_target(args.target, y[train_idx], "on the training rows")

    from gepwb.engine.regressor import GEPRegressor

    model = GEPRegressor(
        population=args.population,
        generations=args.generations,
        head=args.head,
        genes=args.genes,
        linker=args.linker,
        functions=functions,
        n_constants=args.n_constants if args.constants else 0,
        selection=args.selection,
        fitness=args.fitness,
        linear_scaling=not args.no_linear_scaling,
        n_runs=args.runs,
        n_jobs=args.jobs,
        backend=args.backend,
        random_state=args.seed,
        checkpoint=args.checkpoint,
        progress=not args.no_progress,
    )
    t0 = time.perf_counter()
    try:
        with _dask_client(args):
            model.fit(
                X[train_idx],
                y[train_idx],
                feature_names=features,
                X_test=X[test_idx] if test_idx.size else None,
                y_test=y[test_idx] if test_idx.size else None,
            )
    except ValueError as exc:
        raise GepwbError(f"evolution failed: {exc}") from None
    seconds = time.perf_counter() - t0
    y_pred = np.asarray(model.predict(X), dtype=float)
    write_run_folder(args, model, features, y, y_pred, train_idx, test_idx, seconds)
    return 0


def write_run_folder(
    args: argparse.Namespace,
    model: Any,
    features: list[str],
    y: np.ndarray,
    y_pred: np.ndarray,
    train_idx: np.ndarray,
    test_idx: np.ndarray,
    seconds: float,
) -> None:
    from gepwb.export import formula_to_json, to_c, to_latex, to_python, to_sympy_string
    from gepwb.workflows.steady_run import write_steady_run

    best = model.best_
    parameters = {
        k: v for k, v in vars(args).items() if k not in ("func", "command") and v is not None
    }
    parameters["regressor"] = {k: _jsonable(v) for k, v in model.get_params().items()}
    out = write_steady_run(
        args.out,
        command=_command_line(args),
        parameters=parameters,
        data_file=args.data,
        target=args.target,
        features=features,
        y=y,
        y_pred=y_pred,
        train_idx=train_idx,
        test_idx=test_idx,
        formula_tex=to_latex(best, target=args.target),
        formula_py=to_python(best),
        formula_txt=to_sympy_string(best),
        formula_c=to_c(best),
        history=_history_table(list(getattr(model, "history_", []) or [])),
        extra_json={
            "evolution.json": {
                "seconds": seconds,
                "n_evaluations": int(getattr(model, "n_evaluations_", 0)),
                "generations_run": len(getattr(model, "history_", []) or []),
                "formula": to_sympy_string(best),
            }
        },
        extra_text={"formula.json": formula_to_json(best)},
        title=f"GEP: {args.target}",
    )
    print(f"gepwb evolve: wrote {out}")


def _jsonable(v: Any) -> Any:
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return repr(v)
