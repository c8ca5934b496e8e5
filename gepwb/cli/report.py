"""``gepwb report``: a folder comparing GEP with the baselines beside the thesis.

The defaults are the bundled datasets, so it works from any folder; the work is
:func:`gepwb.workflows.report.write_report`.
"""

from __future__ import annotations

import argparse

from gepwb.cli.common import positive_int
from gepwb.cli.console import Console
from gepwb.cli.options import Formatter


def _run(args: argparse.Namespace) -> int:
    from gepwb.bundled import resolve_data
    from gepwb.workflows.report import write_report

    console = Console.from_args(args)
    steady = str(resolve_data(args.steady))
    train = None if args.no_dynamic else str(resolve_data(args.train))
    validate = None if args.no_dynamic else str(resolve_data(args.validate))
    with console.warnings(), console.stage("fitting the models of the report"):
        out = write_report(args.out, steady_csv=steady, train_csv=train,
                           validation_csv=validate, seed=args.seed,
                           generations=args.generations, n_runs=args.runs)
    print(f"gepwb report: wrote {out}/report.md")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write a report comparing GEP with the baselines",
                       formatter_class=Formatter)
    p.add_argument("--steady", default="steady_state_81",
                   help="steady-state table: a CSV or a bundled dataset name")
    p.add_argument("--train", default="prbs_2000",
                   help="dynamic training record: a CSV or a bundled dataset name")
    p.add_argument("--validate", default="square_wave",
                   help="dynamic validation record: a CSV or a bundled dataset name")
    p.add_argument("--no-dynamic", action="store_true", help="steady-state part only")
    p.add_argument("--seed", type=int, default=0, help="seed of the split and every model")
    p.add_argument("--generations", type=positive_int, default=2000,
                   help="GEP generations per run")
    p.add_argument("--runs", type=positive_int, default=4, help="independent GEP runs")
    level = p.add_mutually_exclusive_group()
    level.add_argument("--quiet", "-q", action="store_true", help="no stage lines or notes")
    level.add_argument("--verbose", "-v", action="store_true",
                       help="stage timings and library warnings in full")
    p.add_argument("--out", required=True, help="report folder to write")
    p.set_defaults(func=_run)
