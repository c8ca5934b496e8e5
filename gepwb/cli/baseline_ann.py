"""``gepwb baseline ann``: the steady-state ANN of thesis §8.2.1 on any CSV.

Example (the thesis's 63/18 split)::

    gepwb baseline ann --data datasets/steady_state_81.csv --target torque_nm \
        --features spark_advance_deg,throttle_pct,speed_rpm --test-size 18 --seed 0 \
        --out results/ann_torque

Writes the steady-state run folder (:func:`gepwb.workflows.steady_run.write_steady_run`) with
the closed form of §8.2.1.3 as ``formula.tex/.py/.txt`` and the weights as ``weights.json``.
"""

from __future__ import annotations

import argparse
import keyword
import time

import numpy as np

from baselines import ann_export
from baselines.ann import NORMALISATIONS, SteadyANN
from gepwb.cli.common import add_split_args, csv_list, positive_int, require
from gepwb.data import read_csv, split_indices
from gepwb.errors import GepwbError
from gepwb.workflows.steady_run import split_scores, write_steady_run

THESIS_HIDDEN = {"torque": 13, "bsfc": 15}  # §8.2.1.2: 3-13-1 for T, 3-15-1 for BSFC


def default_hidden(target: str) -> int:
    """13 hidden units (the thesis's torque network), 15 for a BSFC target."""
    return THESIS_HIDDEN["bsfc"] if "bsfc" in target.lower() else THESIS_HIDDEN["torque"]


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
        description="Fit the thesis's steady-state ANN and write a run folder.",
    )
    p.add_argument("--data", required=True, help="input CSV")
    p.add_argument("--target", required=True, help="output column, e.g. torque_nm")
    p.add_argument("--features", required=True, type=csv_list, help="input columns, A,B,C")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--hidden",
        type=positive_int,
        default=None,
        help="hidden units (default 13, or 15 for a BSFC target)",
    )
    g.add_argument(
        "--hidden-trial",
        type=hidden_range,
        default=None,
        metavar="LO-HI",
        help="choose the hidden size by trial on validation folds, e.g. 7-15",
    )
    add_split_args(p)
    p.add_argument("--normalisation", choices=NORMALISATIONS, default="thesis")
    p.add_argument("--restarts", type=positive_int, default=5, help="LM restarts (default 5)")
    p.add_argument(
        "--max-nfev",
        type=positive_int,
        default=3000,
        help="LM function evaluations per restart (default 3000)",
    )
    p.add_argument(
        "--weight-decay",
        type=float,
        default=1e-6,
        help="weight decay added to the LM cost (default 1e-6)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="run folder to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    features = list(args.features)
    require(args.target not in features, f"target '{args.target}' is also listed as a feature")
    require(len(set(features)) == len(features), f"duplicate features in {features}")
    bad = [f for f in features if not f.isidentifier() or keyword.iskeyword(f)]
    require(not bad, f"feature names must be Python identifiers for the formula: {bad}")
    ds = read_csv(args.data, require=[*features, args.target])
    X, y = ds.matrix(features), ds.column(args.target)
    train, test = split_indices(
        ds.n_rows, test_size=args.test_size, test_frac=args.test_frac, seed=args.seed
    )
    hidden = args.hidden if args.hidden is not None else default_hidden(args.target)
    model = SteadyANN(
        hidden=hidden,
        normalisation=args.normalisation,
        n_restarts=args.restarts,
        max_nfev=args.max_nfev,
        hidden_trial=args.hidden_trial,
        weight_decay=args.weight_decay,
        random_state=args.seed,
    )
    t0 = time.perf_counter()
    model.fit(X[train], y[train])
    fit_s = time.perf_counter() - t0
    y_pred = model.predict(X)
    if not np.all(np.isfinite(y_pred)):
        raise GepwbError("the fitted network gives non-finite predictions")

    source = ann_export.to_python(model, features, target=args.target)
    check = ann_export.load_python(source)(**{f: X[:, i] for i, f in enumerate(features)})
    require(
        bool(np.allclose(check, y_pred, rtol=1e-9, atol=0.0)),
        "exported formula does not reproduce the network's predictions",
    )
    params = {
        "model": "SteadyANN",
        **{k: v for k, v in model.get_params().items() if k != "hidden_trial"},
        "hidden_trial": list(args.hidden_trial) if args.hidden_trial else None,
        "hidden_used": model.hidden_,
        "seed": args.seed,
        "test_size": args.test_size,
        "test_frac": args.test_frac,
        "target": args.target,
        "features": features,
    }
    title = f"ANN {model.n_features_in_}-{model.hidden_}-1: {args.target}"
    write_steady_run(
        args.out,
        command="gepwb baseline ann",
        parameters=params,
        data_file=args.data,
        target=args.target,
        features=features,
        y=y,
        y_pred=y_pred,
        train_idx=train,
        test_idx=test,
        formula_tex=ann_export.latex(model, features, target=args.target),
        formula_py=source,
        formula_txt=ann_export.to_text(model, features),
        extra_json={
            "weights.json": model.parameters_dict(),
            "fit.json": {"fit_seconds": fit_s, "nfev": model.nfev_, "hidden": model.hidden_},
        },
        title=title,
    )
    metrics = split_scores(y, y_pred, train, test)
    for split in ("train", "test"):
        s = metrics[split]
        if s:
            print(f"{split}: R {s['R']:.5f}  MSE {s['MSE']:.5g}  MAPE {s['MAPE']:.4f}")
    print(f"{title}; fit {fit_s:.2f} s; run folder {args.out}")
    return 0
