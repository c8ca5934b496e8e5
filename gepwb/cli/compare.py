"""``gepwb compare steady|dynamic``: GEP and the baselines side by side with the thesis."""

from __future__ import annotations

import argparse

from gepwb.cli.common import csv_list, positive_int
from gepwb.data import write_json

STEADY_COLUMNS = ("model", "target", "test_R", "test_MSE", "test_MAPE", "thesis_test_R",
                  "thesis_test_MSE", "thesis_test_MAPE", "train_R", "fit_seconds")
DYNAMIC_COLUMNS = ("model", "train_one_step_R", "train_free_run_R", "validation_one_step_R",
                   "validation_one_step_MSE", "validation_free_run_R",
                   "validation_free_run_MSE", "validation_free_run_MAPE", "thesis_test_R",
                   "fit_seconds")


def _steady(args: argparse.Namespace) -> int:
    from gepwb.workflows.compare import compare_steady, format_table

    rows = compare_steady(args.data, args.targets, args.features, args.test_size, args.seed,
                          args.generations, args.runs, args.jobs)
    print(format_table(rows, STEADY_COLUMNS))
    if args.json:
        write_json(args.json, {"rows": rows})
    return 0


def _dynamic(args: argparse.Namespace) -> int:
    from gepwb.workflows.compare import compare_dynamic, format_table

    rows = compare_dynamic(args.data, args.validate, args.input, args.output, args.seed)
    print(format_table(rows, DYNAMIC_COLUMNS))
    if args.json:
        write_json(args.json, {"rows": rows})
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="GEP and baselines side by side with the thesis")
    inner = p.add_subparsers(dest="comparison", metavar="WHAT", required=True)
    s = inner.add_parser("steady", help="GEP vs ANN on a steady-state table (Tables 8.2, 8.5)")
    s.add_argument("--data", default="datasets/steady_state_81.csv")
    s.add_argument("--targets", type=csv_list, default=["torque_nm", "bsfc_g_per_kwh"])
    s.add_argument("--features", type=csv_list,
                   default=["spark_advance_deg", "throttle_pct", "speed_rpm"])
    s.add_argument("--test-size", type=positive_int, default=18)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--generations", type=positive_int, default=2000)
    s.add_argument("--runs", type=positive_int, default=4)
    s.add_argument("--jobs", type=positive_int, default=1)
    s.add_argument("--json", default=None)
    s.set_defaults(func=_steady)
    d = inner.add_parser("dynamic", help="the five dynamic baselines, one-step and free run")
    d.add_argument("--data", default="datasets/prbs_2000.csv")
    d.add_argument("--validate", default="datasets/square_wave.csv")
    d.add_argument("--input", default="throttle_pct")
    d.add_argument("--output", default="torque_nm")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--json", default=None)
    d.set_defaults(func=_dynamic)
