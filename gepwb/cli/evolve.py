"""``gepwb evolve``: evolve a GEP formula for one column of a CSV and write its run folder.

Example (the thesis's 63/18 split of 81 rows, §8.2.2.3; GEP settings of Table 8.4)::

    gepwb evolve --data steady_state_81 --target torque_nm \\
        --features spark_advance_deg,throttle_pct,speed_rpm --test-size 18 --seed 1 \\
        --generations 3000 --population 50 --head 8 --genes 3 --linker add \\
        --functions +,-,*,/,sqrt,exp,ln --runs 4 --jobs 2 --out results/gep_torque

This module only parses the options; :func:`gepwb.workflows.evolve.evolve_steady` does the
work. The command ends with a summary on stdout (formula, size, train/test R and RMSE, time,
evaluations, the best run, the folder), or with ``--json`` the same as one JSON object.
"""

from __future__ import annotations

import argparse
import shlex
import time

from gepwb.cli.common import add_split_args, csv_list
from gepwb.cli.console import Console, compile_note
from gepwb.cli.options import (
    Formatter,
    add_engine_args,
    add_output_args,
    add_shape_arg,
    engine_flags,
    engine_kwargs,
)
from gepwb.cli.summary import (
    emit,
    formula_line,
    num,
    pick,
    protections,
    readable_formula,
    score_text,
    shape_lines,
)
from gepwb.cli.summary import seconds_text as secs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evolve",
        help="evolve a GEP formula for a CSV column and write a run folder",
        formatter_class=Formatter,
        description="Gene Expression Programming symbolic regression of --target on "
        "--features.\nWrites manifest.json, metrics.json, predictions.csv, "
        "formula.{tex,py,txt,c,json}, history.csv,\nevolution.json and parity.png in --out, "
        "then prints a summary (or --json).",
    )
    g = p.add_argument_group("data")
    g.add_argument("--data", required=True,
                   help="input CSV, or the name of a bundled dataset (gepwb datasets)")
    g.add_argument("--target", required=True, help="column to model")
    g.add_argument("--features", required=True, type=csv_list, help="input columns, A,B,C")
    add_split_args(g)
    g.add_argument("--split-seed", type=int, default=None,
                   help="seed of the train/test split (default: --seed), so the split can "
                   "stay fixed while --seed varies the evolution")
    add_engine_args(p)
    add_shape_arg(p.add_argument_group("shape constraints"))
    add_output_args(p)
    p.add_argument("--out", required=True, help="run folder to write")
    p.set_defaults(func=run)


def pareto_text(front: list[dict], measure: str, shown: int = 3) -> str:
    """The size/accuracy trade-off in one line: the chosen model and up to ``shown`` simpler
    ones from ``pareto_``, each at least a fifth smaller than the one before."""
    chosen = next((m for m in front if m["chosen"]), None)
    head = f"{len(front)} models in pareto.csv (nodes: training {measure})"
    if chosen is None:
        return head
    simpler, size = [], chosen["complexity"]
    for m in sorted(front, key=lambda m: -m["complexity"]):
        if len(simpler) < shown and m["complexity"] <= 0.8 * size:
            simpler.append(m)
            size = m["complexity"]
    text = f"{head}; chosen {chosen['complexity']}: {num(chosen['train_loss'], 4)}"
    if simpler:
        text += "; simpler " + ", ".join(f"{m['complexity']}: {num(m['train_loss'], 4)}"
                                         for m in simpler)
    return text


def choice_record(model) -> dict | None:
    """The final choice beside the most accurate archived model: rule, the knee's tolerance,
    and each one's size and train/validation loss (None without an archive)."""
    front = list(getattr(model, "pareto_", []) or [])
    chosen = next((m for m in front if m["chosen"]), None)
    accurate = next((m for m in front if m.get("most_accurate")), None)
    if chosen is None:
        return None
    sel = dict(getattr(model, "selection_", {}) or {})

    def row(m: dict | None) -> dict | None:
        return None if m is None else {"complexity": int(m["complexity"]),
                                       "train_loss": m["train_loss"],
                                       "validation_loss": m["validation_loss"]}

    return {"rule": sel.get("rule"), "price": sel.get("price"),
            "tolerance": sel.get("tolerance"), "chosen": row(chosen),
            "most_accurate": row(accurate)}


def choice_text(rec: dict, measure: str) -> str:
    """``knee (a node costs 0.0069 MSE on the carve-out, tolerance 0.041): chosen 30 nodes,
    train 0.88 / validation 0.98; most accurate 80 nodes, train 0.46 / validation 0.62`` (from
    :func:`choice_record`; losses in the run's ``measure``)."""
    def one(m: dict) -> str:
        return (f"{m['complexity']} nodes, train {num(m['train_loss'], 4)} / validation "
                f"{num(m['validation_loss'], 4)}")

    text = str(rec["rule"])
    if rec.get("price") is not None:
        text += (f" (a node costs {num(rec['price'], 3)} MSE on the carve-out, tolerance "
                 f"{num(rec.get('tolerance'), 3)} MSE)")
    text += f": chosen {one(rec['chosen'])} {measure}"
    acc = rec.get("most_accurate")
    if acc is not None and acc != rec["chosen"]:
        text += f"; most accurate on the carve-out {one(acc)}"
    elif acc is not None:
        text += " (also the most accurate on the carve-out)"
    return text


def runs_text(runs: list[dict], best: int) -> str:
    """The summary's ``runs`` line: each run's final loss, the compact runs' apart, and the
    run the chosen model comes from."""
    main = [r for r in runs if not r.get("compact")]
    small = [r for r in runs if r.get("compact")]
    text = (f"{len(main)} run{'s' if len(main) != 1 else ''}"
            + (f" + {len(small)} compact" if small else "")
            + ", final losses " + ", ".join(num(r.get("loss"), 4) for r in main)
            + (" (compact " + ", ".join(num(r.get("loss"), 4) for r in small) + ")"
               if small else ""))
    if len(runs) > 1:
        # the model is chosen among every run's archive (pareto.csv, by --select-final), so it
        # need not come from the run of lowest final loss
        which = "compact " if runs[best].get("compact") else ""
        text += f"; the chosen model (pareto.csv) is from {which}run {best}"
    return text


def compact_runs(args: argparse.Namespace) -> int:
    """The compact runs the engine will make (``--compact-runs``, else its default)."""
    from gepwb.engine.regressor import DEFAULTS

    given = getattr(args, "compact_runs", None)
    return int(DEFAULTS["compact_runs"] if given is None else given)


def split_seed(args: argparse.Namespace) -> int:
    return args.seed if args.split_seed is None else args.split_seed


def command_line(args: argparse.Namespace) -> str:
    """The command that repeats this run, every engine value explicit (for manifest.json)."""
    parts = ["gepwb", "evolve", "--data", str(args.data), "--target", args.target]
    parts += ["--features", ",".join(args.features)]
    if args.test_size is not None:
        parts += ["--test-size", str(args.test_size)]
    if args.test_frac is not None:
        parts += ["--test-frac", repr(args.test_frac)]
    parts += ["--split-seed", str(split_seed(args)), *engine_flags(args), "--out", args.out]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    from gepwb.workflows.evolve import evolve_steady

    console = Console.from_args(args)
    started = time.perf_counter()
    bar = console.run_bar(args.runs + compact_runs(args), args.generations)
    parameters = {k: v for k, v in vars(args).items()
                  if k not in ("func", "command") and v is not None}
    parameters["split_seed"] = split_seed(args)
    try:
        with console.warnings():
            result = evolve_steady(
                data=args.data, target=args.target, features=args.features, out=args.out,
                engine=engine_kwargs(args, args.functions), test_size=args.test_size,
                test_frac=args.test_frac, split_seed=split_seed(args),
                scheduler=args.scheduler, command=command_line(args), parameters=parameters,
                on_generation=bar.on_generation,
                on_start=lambda: compile_note(console, args.evaluator), stage=console.stage,
            )
            print_summary(args, result, console, started)
    finally:
        console.close_bar(completed=False)
    return 0


def shape_summary(model, console: Console, payload: dict) -> None:
    """The shape constraints' verdicts into the JSON summary, their notes to stderr."""
    if getattr(model, "shape_", None):
        payload["shape"] = [r.record() for r in model.shape_]
        for note in getattr(model, "notes_", []) or []:
            if "shape" in note or "contradicts" in note:
                console.note(note)


def print_summary(args: argparse.Namespace, result, console: Console,
                  started: float | None = None) -> None:
    """The summary lines of a finished evolve (or its JSON object with ``--json``)."""
    from gepwb.workflows.export import model_box

    model = result.model
    box = model_box(model)  # the envelope: signs known, idle protections dropped
    with console.stage("simplifying the formula for the summary"):
        text, size, digits = readable_formula(model.best_, result.X[result.train_idx],
                                              result.y[result.train_idx],
                                              exact_file=result.folder / "formula.txt", box=box)
    protected = protections(model.best_, box)
    n_train = int(result.train_idx.size)
    if size > n_train:
        console.note(f"the formula has {size} nodes but the fit had only {n_train} training "
                     f"row{'s' if n_train != 1 else ''}: it may fit them by heart; use more rows "
                     "or a smaller model (--head, --genes)")
    train, test = result.metrics["train"], result.metrics["test"]
    runs = result.runs
    best = int(getattr(model, "best_run_", 0))
    evaluations = int(getattr(model, "n_evaluations_", 0))
    losses = [r.get("loss") for r in runs]
    wall = result.seconds if started is None else time.perf_counter() - started
    payload = {
        "command": "evolve",
        "target": args.target,
        "features": list(args.features),
        "formula": text,
        "formula_digits": digits,
        "size": size,
        "protected": protected,
        "train": {**pick(train), "n": int(result.train_idx.size)},
        "test": {**pick(test), "n": int(result.test_idx.size)} if test else None,
        "seconds": result.seconds,
        "wall_seconds": wall,
        "evaluations": evaluations,
        "best_run": best,
        "runs": len(runs) or args.runs,
        "run_losses": losses,
        "compact_runs": [bool(r.get("compact")) for r in runs],
        "seed": args.seed,
        "split_seed": split_seed(args),
        "folder": str(result.folder),
    }
    run_text = runs_text(runs, best)
    front = list(getattr(model, "pareto_", []) or [])
    payload["pareto"] = [{"complexity": int(m["complexity"]), "train_loss": m["train_loss"],
                          "chosen": bool(m["chosen"])} for m in front]
    choice = choice_record(model)
    payload["choice"] = choice
    shape_summary(model, console, payload)
    lines = [
        ("formula", f"{args.target} = {formula_line(text, str(result.folder))}"),
        ("size", f"{size} nodes" + (f" (constants to {digits} significant digits)" if digits
                                    else " (exact constants)")),
        *([("protected", "; ".join(protected) + " (the formula shows the plain form)")]
          if protected else []),
        ("train", score_text(train, int(result.train_idx.size))),
        ("test", score_text(test, int(result.test_idx.size)) if test else "no test rows"),
        *([("pareto", pareto_text(front, str(model.fitness)))] if front else []),
        *([("choice", choice_text(choice, str(model.fitness)))] if choice else []),
        *shape_lines(getattr(model, "shape_", None) or []),
        ("runs", run_text),
        ("time", f"{secs(result.seconds)} evolving, {evaluations:,} evaluations; "
                 f"{secs(wall)} in all"),
        ("folder", str(result.folder)),
    ]
    emit(f"gepwb evolve: {args.target} from {', '.join(args.features)}", lines, payload,
         args.json)
