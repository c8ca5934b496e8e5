"""``gepwb baseline ann``: the steady-state ANN of thesis §8.2.1 on any CSV.

Example (the thesis's 63/18 split)::

    gepwb baseline ann --data steady_state_81 --target torque_nm \\
        --features spark_advance_deg,throttle_pct,speed_rpm --test-size 18 --seed 0 \\
        --out results/ann_torque

The work is :func:`gepwb.workflows.ann_run.fit_ann`: the steady-state run folder with the
closed form of §8.2.1.3 as ``formula.tex/.py/.txt`` and the weights as ``weights.json``. The
command ends with a summary (or ``--json``).
"""

from __future__ import annotations

import argparse

from gepwb.cli.common import add_split_args, csv_list, positive_int
from gepwb.cli.console import Console
from gepwb.cli.options import Formatter, add_output_args
from gepwb.cli.summary import emit, pick, score_text
from gepwb.cli.summary import seconds_text as secs

#: ``baselines.ann.NORMALISATIONS``, spelt here so that building the parser does not import
#: scipy (a test checks that the two agree)
NORMALISATIONS = ("thesis", "minmax")


def hidden_range(text: str) -> range:
    """``"7-15"`` -> range(7, 16)."""
    try:
        lo, hi = (int(t) for t in text.split("-", 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a range like 7-15, got {text!r}") from None
    if lo < 1 or hi < lo:
        raise argparse.ArgumentTypeError(f"expected 1 <= LO <= HI in LO-HI, got {text!r}")
    return range(lo, hi + 1)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ann",
        help="steady-state n-h-1 logsig network trained by Levenberg-Marquardt (thesis §8.2.1)",
        description="Fit the thesis's steady-state ANN, write a run folder, print a summary.",
        formatter_class=Formatter,
    )
    p.add_argument("--data", required=True,
                   help="input CSV, or the name of a bundled dataset (gepwb datasets)")
    p.add_argument("--target", required=True, help="output column, e.g. torque_nm")
    p.add_argument("--features", required=True, type=csv_list, help="input columns, A,B,C")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--hidden", type=positive_int, default=None,
                   help="hidden units (default: 13, or 15 for a BSFC target, as the thesis)")
    g.add_argument("--hidden-trial", type=hidden_range, default=None, metavar="LO-HI",
                   help="choose the hidden size by trial on validation folds, e.g. 7-15")
    add_split_args(p)
    p.add_argument("--normalisation", choices=NORMALISATIONS, default="thesis",
                   help="thesis: x / max|x| and y / round_up(max|y|) (needs a positive "
                   "target); minmax: both mapped into [0.1, 0.9] (any sign)")
    p.add_argument("--restarts", type=positive_int, default=5, help="LM restarts")
    p.add_argument("--max-nfev", type=positive_int, default=3000,
                   help="LM function evaluations per restart")
    p.add_argument("--weight-decay", type=float, default=1e-6,
                   help="weight decay added to the LM cost")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the initial weights (and of the split unless --split-seed)")
    p.add_argument("--split-seed", type=int, default=None,
                   help="seed of the train/test split (default: --seed)")
    add_output_args(p, progress=False)
    p.add_argument("--out", required=True, help="run folder to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gepwb.workflows.ann_run import fit_ann

    console = Console.from_args(args)
    with console.warnings():
        res = fit_ann(data=args.data, target=args.target, features=args.features,
                      out=args.out, hidden=args.hidden, hidden_trial=args.hidden_trial,
                      normalisation=args.normalisation, restarts=args.restarts,
                      max_nfev=args.max_nfev, weight_decay=args.weight_decay,
                      test_size=args.test_size, test_frac=args.test_frac, seed=args.seed,
                      split_seed=args.split_seed, stage=console.stage)
    train, test = res.metrics["train"], res.metrics["test"]
    payload = {"command": "baseline ann", "target": args.target, "features": args.features,
               "model": res.title.split(":")[0], "hidden": int(res.model.hidden_),
               "train": {**pick(train), "n": res.n_train},
               "test": {**pick(test), "n": res.n_test} if test else None,
               "seconds": res.seconds, "folder": str(res.folder)}
    lines = [("model", f"{res.title.split(':')[0]} logsig, LM (closed form in "
                       f"{res.folder}/formula.txt)"),
             ("train", score_text(train, res.n_train)),
             ("test", score_text(test, res.n_test) if test else "no test rows"),
             ("time", secs(res.seconds)),
             ("folder", str(res.folder))]
    emit(f"gepwb baseline ann: {args.target} from {', '.join(args.features)}", lines, payload,
         args.json)
    return 0
