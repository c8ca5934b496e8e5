"""``gepwb compare steady|dynamic``: GEP and the baselines side by side with the thesis.

The defaults are the bundled datasets (``gepwb datasets``), so both work from any folder;
``--json FILE`` also writes the rows to FILE. The work is :mod:`gepwb.workflows.compare`.
"""

from __future__ import annotations

import argparse

from gepwb.cli.common import csv_list, positive_int
from gepwb.cli.console import Console
from gepwb.cli.options import Formatter, jobs_count
from gepwb.data import write_json

STEADY_COLUMNS = ("model", "target", "test_R", "test_MSE", "test_MAPE", "thesis_test_R",
                  "thesis_test_MSE", "thesis_test_MAPE", "train_R", "fit_seconds")
DYNAMIC_COLUMNS = ("model", "focus", "orders", "train_one_step_R", "train_free_run_R",
                   "validation_one_step_R", "validation_one_step_MSE", "validation_free_run_R",
                   "validation_free_run_MSE", "validation_free_run_MAPE", "thesis_test_R",
                   "fit_seconds")
#: ``--focus`` choices: the fits made for each model with a focus parameter
FOCUS_CHOICES = {"both": ("simulation", "prediction"), "simulation": ("simulation",),
                 "prediction": ("prediction",)}


def _finish(args: argparse.Namespace, rows: list[dict], columns: tuple[str, ...],
            key: str) -> None:
    from gepwb.workflows.compare import format_table

    print(format_table(rows, columns))
    scored = [r for r in rows if isinstance(r.get(key), (int, float))]
    if scored:
        best = max(scored, key=lambda r: r[key])
        print(f"best {key}: {best['model']}"
              + (f" ({best['target']})" if "target" in best else "")
              + (f" (focus {best['focus']})" if "focus" in best else "") + f" {best[key]:.5f}")
    if args.json:
        write_json(args.json, {"rows": rows})
        print(f"rows written to {args.json}")


def _steady(args: argparse.Namespace) -> int:
    from gepwb.bundled import resolve_data
    from gepwb.workflows.compare import compare_steady

    console = Console.from_args(args)
    data = str(resolve_data(args.data))
    with console.warnings():
        rows = compare_steady(data, args.targets, args.features, args.test_size, args.seed,
                              args.generations, args.runs, args.jobs,
                              on_model=lambda text: console.say(f"fitting {text} ..."))
    _finish(args, rows, STEADY_COLUMNS, "test_R")
    return 0


def _dynamic(args: argparse.Namespace) -> int:
    from gepwb.bundled import resolve_data
    from gepwb.workflows.compare import compare_dynamic

    console = Console.from_args(args)
    train, validate = str(resolve_data(args.data)), str(resolve_data(args.validate))
    with console.warnings():
        rows = compare_dynamic(train, validate, args.input, args.output, args.seed,
                               on_model=lambda text: console.say(f"fitting {text} ..."),
                               focuses=FOCUS_CHOICES[args.focus])
    _finish(args, rows, DYNAMIC_COLUMNS, "validation_free_run_R")
    print("focus: simulation = fitted on the free-run error (our default); prediction = the "
          "thesis's one-step fit. one_step and free_run columns are scores, not fits.")
    return 0


def _quiet_args(p: argparse.ArgumentParser) -> None:
    level = p.add_mutually_exclusive_group()
    level.add_argument("--quiet", "-q", action="store_true", help="no stage lines or notes")
    level.add_argument("--verbose", "-v", action="store_true",
                       help="stage timings and library warnings in full")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="GEP and baselines side by side with the thesis")
    inner = p.add_subparsers(dest="comparison", metavar="WHAT", required=True)
    s = inner.add_parser("steady", help="GEP vs ANN on a steady-state table (Tables 8.2, 8.5)",
                         formatter_class=Formatter)
    s.add_argument("--data", default="steady_state_81",
                   help="steady-state table: a CSV or a bundled dataset name")
    s.add_argument("--targets", type=csv_list, default=["torque_nm", "bsfc_g_per_kwh"],
                   help="columns to model, one GEP and one ANN each")
    s.add_argument("--features", type=csv_list,
                   default=["spark_advance_deg", "throttle_pct", "speed_rpm"],
                   help="input columns")
    s.add_argument("--test-size", type=positive_int, default=18,
                   help="rows held out (the thesis's 63/18 split of 81)")
    s.add_argument("--seed", type=int, default=0, help="seed of the split and the models")
    s.add_argument("--generations", type=positive_int, default=2000,
                   help="GEP generations per run")
    s.add_argument("--runs", type=positive_int, default=4, help="independent GEP runs")
    s.add_argument("--jobs", type=jobs_count, default=1,
                   help="workers for the independent GEP runs (parallelises across --runs)")
    s.add_argument("--json", default=None, metavar="FILE",
                   help="also write the rows as JSON to FILE")
    _quiet_args(s)
    s.set_defaults(func=_steady)
    d = inner.add_parser("dynamic", help="the dynamic baselines and GEP-NARX, one-step and "
                         "free run", formatter_class=Formatter)
    d.add_argument("--data", default="prbs_2000",
                   help="training record: a CSV or a bundled dataset name")
    d.add_argument("--validate", default="square_wave",
                   help="validation record: a CSV or a bundled dataset name")
    d.add_argument("--input", default="throttle_pct", help="input column u")
    d.add_argument("--output", default="torque_nm", help="output column y")
    d.add_argument("--seed", type=int, default=0, help="seed of every model")
    d.add_argument("--focus", choices=tuple(FOCUS_CHOICES), default="both",
                   help="what the models with a focus option are fitted on: both side by "
                   "side, the free-run error (simulation, our default) or the thesis's "
                   "one-step error (prediction); RBF and Elman have one fit")
    d.add_argument("--json", default=None, metavar="FILE",
                   help="also write the rows as JSON to FILE")
    _quiet_args(d)
    d.set_defaults(func=_dynamic)
