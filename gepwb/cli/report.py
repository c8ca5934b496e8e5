"""``gepwb report``: a folder comparing GEP with the baselines beside the thesis."""

from __future__ import annotations

import argparse

from gepwb.cli.common import positive_int


def _run(args: argparse.Namespace) -> int:
    from gepwb.workflows.report import write_report

    train = None if args.no_dynamic else args.train
    out = write_report(args.out, steady_csv=args.steady, train_csv=train,
                       validation_csv=args.validate, seed=args.seed,
                       generations=args.generations, n_runs=args.runs)
    print(f"gepwb report: wrote {out}/report.md")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write a report comparing GEP with the baselines")
    p.add_argument("--steady", default="datasets/steady_state_81.csv")
    p.add_argument("--train", default="datasets/prbs_2000.csv", help="dynamic training record")
    p.add_argument("--validate", default="datasets/square_wave.csv")
    p.add_argument("--no-dynamic", action="store_true", help="steady-state part only")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--generations", type=positive_int, default=2000)
    p.add_argument("--runs", type=positive_int, default=4)
    p.add_argument("--out", required=True)
    p.set_defaults(func=_run)
