"""``gepwb report``: the replication report (report.html, report.md, report.json) comparing
GEP with the ANN and the dynamic models beside the thesis, with a thesis audit.

The defaults are the bundled datasets and the bench-like records beside them, so it works
from any folder; the work is :func:`gepwb.workflows.report.write_report`.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from gepwb.cli.common import positive_int
from gepwb.cli.console import Console
from gepwb.cli.options import Formatter


def _bench(spec: str) -> str:
    """A bench record: an existing file, else ``<bundled datasets>/bench/<name>.csv``."""
    from gepwb.bundled import bundled_dir
    from gepwb.data import DataError

    if Path(spec).is_file():
        return spec
    folder = bundled_dir()
    name = spec if spec.endswith(".csv") else f"{spec}.csv"
    if folder is not None and (folder / "bench" / name).is_file():
        return str(folder / "bench" / name)
    raise DataError(f"bench record not found: {spec} (give a CSV, or --no-bench)")


def _command(args: argparse.Namespace) -> str:
    argv = [a for a in sys.argv[1:]] if sys.argv and "report" in sys.argv[1:2] else []
    return "gepwb " + (shlex.join(argv) if argv else f"report --out {args.out}")


def _run(args: argparse.Namespace) -> int:
    from gepwb.bundled import resolve_data
    from gepwb.workflows.report import write_report

    console = Console.from_args(args)
    t0 = time.perf_counter()
    steady = str(resolve_data(args.steady))
    train = None if args.no_dynamic else str(resolve_data(args.train))
    validate = None if args.no_dynamic else str(resolve_data(args.validate))
    bench = {"bench_steady_csv": None, "bench_train_csv": None, "bench_validation_csv": None}
    if not args.no_bench:
        bench["bench_steady_csv"] = _bench(args.bench_steady)
        if not args.no_dynamic:
            bench["bench_train_csv"] = _bench(args.bench_train)
            bench["bench_validation_csv"] = _bench(args.bench_validate)
    with console.warnings(), console.stage("fitting the models of the report"):
        out = write_report(args.out, steady_csv=steady, train_csv=train,
                           validation_csv=validate, seed=args.seed,
                           generations=args.generations, n_runs=args.runs,
                           quick=args.quick, jobs=args.jobs, command=_command(args),
                           shape=args.shape or (), **bench)
    print(f"gepwb report: wrote {out}/report.html, report.md, report.json "
          f"in {time.perf_counter() - t0:.0f} s")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write the replication report (HTML, Markdown, JSON) "
                       "comparing GEP with the baselines beside the thesis",
                       formatter_class=Formatter)
    p.add_argument("--steady", default="steady_state_81",
                   help="steady-state table: a CSV or a bundled dataset name")
    p.add_argument("--train", default="prbs_2000",
                   help="dynamic training record: a CSV or a bundled dataset name")
    p.add_argument("--validate", default="square_wave",
                   help="dynamic validation record: a CSV or a bundled dataset name")
    p.add_argument("--bench-steady", default="steady_state_81",
                   help="bench-like steady-state table: a CSV or a name in datasets/bench")
    p.add_argument("--bench-train", default="prbs_2000",
                   help="bench-like dynamic training record (CSV or name in datasets/bench)")
    p.add_argument("--bench-validate", default="square_wave",
                   help="bench-like validation record (CSV or name in datasets/bench)")
    p.add_argument("--no-dynamic", action="store_true", help="steady-state part only")
    p.add_argument("--no-bench", action="store_true",
                   help="leave out the bench-like records (Honest data section)")
    p.add_argument("--seed", type=int, default=0, help="seed of the split and every model")
    p.add_argument("--generations", type=positive_int, default=None,
                   help="GEP generations per run (default 2000; 40 with --quick)")
    p.add_argument("--runs", type=positive_int, default=None,
                   help="independent GEP runs (default 4; 1 with --quick)")
    p.add_argument("--quick", action="store_true",
                   help="small budgets and 600-sample records (for tests; the numbers are "
                   "not the report's)")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="worker processes for the fits (each fit is seeded, so the numbers do "
                   "not depend on the number of workers)")
    p.add_argument("--shape", action="append", default=None, metavar="CONSTRAINT",
                   help="shape constraint on the torque model, repeatable (as gepwb evolve's, "
                   "e.g. increasing:throttle_pct): the default GEP torque fit is repeated "
                   "under the constraints and a section sets the two models side by side, "
                   "with their partial-dependence curves")
    level = p.add_mutually_exclusive_group()
    level.add_argument("--quiet", "-q", action="store_true", help="no stage lines or notes")
    level.add_argument("--verbose", "-v", action="store_true",
                       help="stage timings and library warnings in full")
    p.add_argument("--out", required=True, help="report folder to write")
    p.set_defaults(func=_run)
