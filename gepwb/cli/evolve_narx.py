"""``gepwb evolve-narx``: evolve a NARX-form formula y(t) = f(y(t-1..na), u(t-nk..)).

    gepwb evolve-narx --data TRAIN.csv [--validate VAL.csv] --input throttle_pct
        --output torque_nm --na 2 --nb 2 --nk 1 --generations 1000 --seed 0 --out DIR

Scored one-step-ahead and in free-run simulation on both records, in the dynamic run folder of
the baselines (metrics.json, predictions.csv, parameters.json with the formula, plots).
"""

from __future__ import annotations

import argparse

from gepwb.cli.common import positive_int


def _run(args: argparse.Namespace) -> int:
    from gepwb.cli.baseline_dynamic import _read
    from gepwb.engine.narx import GEPNARX
    from gepwb.workflows.dynamic_run import run_dynamic

    model = GEPNARX(na=args.na, nb=args.nb, nk=args.nk, generations=args.generations,
                    population=args.population, head=args.head, genes=args.genes,
                    functions=args.functions, n_runs=args.runs, n_jobs=args.jobs,
                    random_state=args.seed)
    train = _read(args.data, args.input, args.output)
    validation = _read(args.validate, args.input, args.output) if args.validate else None
    files = {"train": args.data, **({"validation": args.validate} if args.validate else {})}
    result = run_dynamic(model, train, validation, args.out, command="gepwb evolve-narx",
                         parameters={"input": args.input, "output": args.output,
                                     **model.get_params()},
                         data_files=files, output_name=args.output)
    for split, block in result["metrics"].items():
        one, free = block["one_step"], block["free_run"]
        free_r = "diverged" if free.get("diverged") else f"R {free['R']:.5f} MSE {free['MSE']:.4g}"
        print(f"{split}: one-step R {one['R']:.5f} MSE {one['MSE']:.4g}; free run {free_r}")
    print(f"formula: {result['parameters']['formula']}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evolve-narx", help="evolve a NARX-form GEP formula for u -> y")
    p.add_argument("--data", required=True, help="training record (CSV)")
    p.add_argument("--validate", default=None, help="independent validation record (CSV)")
    p.add_argument("--input", required=True)
    p.add_argument("--output", required=True)
    p.add_argument("--na", type=int, default=2)
    p.add_argument("--nb", type=int, default=2)
    p.add_argument("--nk", type=int, default=1)
    p.add_argument("--generations", type=positive_int, default=1000)
    p.add_argument("--population", type=positive_int, default=50)
    p.add_argument("--head", type=positive_int, default=8)
    p.add_argument("--genes", type=positive_int, default=3)
    p.add_argument("--functions", default="+,-,*,/,sq,tanh")
    p.add_argument("--runs", type=positive_int, default=2)
    p.add_argument("--jobs", type=positive_int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.set_defaults(func=_run)
