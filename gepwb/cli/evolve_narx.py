"""``gepwb evolve-narx``: evolve a NARX-form formula y(t) = f(y(t-1..na), u(t-nk..)).

    gepwb evolve-narx --data prbs_2000 --validate square_wave --input throttle_pct \\
        --output torque_nm --na 2 --nb 2 --nk 1 --generations 1000 --seed 0 --out DIR
    gepwb evolve-narx ... --input throttle_pct,speed_rpm --nb 2,1 --nk 1,2 ...

Every engine flag is the one of ``gepwb evolve`` (:func:`gepwb.cli.options.add_engine_args`).
Scored one-step-ahead and in free-run simulation on both records, in the dynamic run folder
of the baselines; the work is :func:`gepwb.workflows.evolve_narx.evolve_narx`.
"""

from __future__ import annotations

import argparse
import shlex
import time
from typing import Any

from gepwb.cli.common import nonneg_int, positive_int
from gepwb.cli.console import Console, compile_note
from gepwb.cli.options import (
    Formatter,
    add_engine_args,
    add_output_args,
    engine_flags,
    engine_kwargs,
)
from gepwb.cli.summary import (
    dynamic_lines,
    dynamic_payload,
    emit,
    formula_line,
    num,
    protections,
    readable_formula,
)
from gepwb.cli.summary import seconds_text as secs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evolve-narx", help="evolve a NARX-form GEP formula for u -> y",
        formatter_class=Formatter,
        description="GEP in NARX form (thesis Eq. 8.17): y(t) = f(y(t-1..na), "
        "u(t-nk..t-nk-nb+1)),\nchosen and refined on its free-run error (--focus), scored "
        "one-step and in free run.",
    )
    g = p.add_argument_group("data and orders")
    g.add_argument("--data", required=True,
                   help="training record: a CSV or a bundled dataset name (e.g. prbs_2000)")
    g.add_argument("--validate", default=None,
                   help="independent validation record, CSV or bundled name (e.g. square_wave)")
    g.add_argument("--input", required=True,
                   help="input column(s) u, e.g. throttle_pct, or several comma-separated: "
                   "throttle_pct,speed_rpm")
    g.add_argument("--output", required=True, help="output column y, e.g. torque_nm")
    g.add_argument("--na", type=nonneg_int, default=None,
                   help="past outputs y(t-1..t-na) (default: chosen, see below)")
    g.add_argument("--nb", type=order_list, default=None, metavar="NB[,NB...]",
                   help="input terms u(t-nk..t-nk-nb+1): one value for every input or one "
                   "per input, e.g. 2,1 (default: chosen)")
    g.add_argument("--nk", type=order_list, default=None, metavar="NK[,NK...]",
                   help="input delay in samples, one value or one per input (default: "
                   "chosen). Orders not given are chosen from na, nb in 1..3 and nk in 0, 1 "
                   "(then per input) by the free-run error of a polynomial NARX on the last "
                   "quarter of the training record (never on --validate)")
    g.add_argument("--focus", choices=("simulation", "prediction", "k-step"),
                   default="simulation",
                   help="training error the evolution's fitness, the final choice and the "
                   "constant refinement use: free run (simulation), one-step (prediction, "
                   "the thesis's fit) or k-step (multiple shooting)")
    g.add_argument("--k-steps", type=positive_int, default=10, metavar="K",
                   help="horizon of --focus k-step (multiple shooting over windows of K)")
    g.add_argument("--warm-start", type=fraction_list, default=None, metavar="W[,W...]",
                   help="share of the generations evolved on the one-step error before the "
                   "--focus error drives the evolution: one value, or one per run (cycled); "
                   "1 = one-step throughout (default: GEP-NARX's, see its docs)")
    g.add_argument("--method", choices=("evolve", "multigene"), default="evolve",
                   help="evolve: one formula evolved on the --focus error; multigene: the "
                   "genes the multigene engine evolves on the one-step table and a polynomial "
                   "library as candidate regressors, selected by forward orthogonal least "
                   "squares, chosen on the last quarter of the training record and refined "
                   "on the free-run error (pareto.csv and envelope.json in the run folder; "
                   "where --generations, --runs, --genes, --head, --linker keep their defaults "
                   "the genes' engine runs 2 x 200 generations of 6 genes of head 4, weighted)")
    add_engine_args(p, generations=1000, runs=3, functions="+,-,*,/,sq,tanh", genes=3, head=8,
                    linker="add", linkers=("add", "mul"))
    add_output_args(p)
    p.add_argument("--out", required=True, help="run folder to write")
    p.set_defaults(func=run)


def order_list(text: str) -> int | tuple[int, ...]:
    """``"2"`` -> 2, ``"2,1"`` -> (2, 1): an order for every input or one per input."""
    vals = tuple(nonneg_int(t.strip()) for t in text.split(","))
    return vals[0] if len(vals) == 1 else vals


def fraction_list(text: str) -> float | tuple[float, ...]:
    """``"0.5"`` -> 0.5, ``"0,0.5,1"`` -> (0.0, 0.5, 1.0): fractions in [0, 1]."""
    try:
        vals = tuple(float(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected fractions, got {text!r}") from None
    if not all(0.0 <= v <= 1.0 for v in vals):
        raise argparse.ArgumentTypeError(f"expected fractions in [0, 1], got {text!r}")
    return vals[0] if len(vals) == 1 else vals


def order_text(value: int | tuple[int, ...]) -> str:
    return ",".join(map(str, value)) if isinstance(value, (tuple, list)) else str(value)


def command_line(args: argparse.Namespace) -> str:
    parts = ["gepwb", "evolve-narx", "--data", str(args.data)]
    if args.validate:
        parts += ["--validate", str(args.validate)]
    parts += ["--input", args.input, "--output", args.output]
    parts += [x for k in ("na", "nb", "nk") if getattr(args, k) is not None
              for x in (f"--{k}", order_text(getattr(args, k)))]
    parts += ["--focus", args.focus, "--k-steps", str(args.k_steps)]
    if args.warm_start is not None:
        parts += ["--warm-start", order_text(args.warm_start)]
    if args.method != "evolve":
        parts += ["--method", args.method]
    parts += [*engine_flags(args), "--out", args.out]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    from gepwb.engine.narx import multigene_engine_values
    from gepwb.workflows.evolve_narx import evolve_narx

    console = Console.from_args(args)
    started = time.perf_counter()
    shown = {"n_runs": args.runs, "generations": args.generations}  # multigene: its genes'
    shown = multigene_engine_values(shown) if args.method == "multigene" else shown
    bar = console.run_bar(shown["n_runs"], shown["generations"])
    try:
        with console.warnings():
            result = evolve_narx(
                data=args.data, validate=args.validate, input_col=args.input,
                output_col=args.output, out=args.out,
                orders={"na": args.na, "nb": args.nb, "nk": args.nk, "focus": args.focus,
                        "k": args.k_steps, "method": args.method,
                        **({} if args.warm_start is None else {"warm_start": args.warm_start})},
                engine=engine_kwargs(args, args.functions), scheduler=args.scheduler,
                command=command_line(args), on_generation=bar.on_generation,
                on_start=lambda: compile_note(console, args.evaluator),
            )
            with console.stage("simplifying the formula for the summary"):
                text, size, digits = readable_formula(result.model.formula_,
                                                      *(result.train_rows or (None, None)))
    finally:
        console.close_bar(completed=False)
    model = result.model
    args.na, args.nb, args.nk = model.na, model.nb, model.nk  # as given or chosen
    inputs = ", ".join(c.strip() for c in args.input.split(","))
    losses = [r.get("loss") for r in getattr(model, "runs_", [])]
    best = int(min(range(len(losses)), key=lambda i: (losses[i] is None, losses[i] or 0.0))
               if losses else 0)
    evaluations = int(getattr(model, "n_evaluations_", 0))
    payload = {
        "command": "evolve-narx", "input": args.input, "output": args.output,
        "inputs": [c.strip() for c in args.input.split(",")],
        "orders": {"na": args.na, "nb": args.nb, "nk": args.nk},
        "formula": text, "formula_digits": digits, "size": size,
        "protected": protections(model.formula_),
        **dynamic_payload(result.metrics),
        "seconds": result.seconds, "wall_seconds": time.perf_counter() - started,
        "evaluations": evaluations, "best_run": best,
        "runs": len(losses) or args.runs, "run_losses": losses, "seed": args.seed,
        "folder": str(result.folder),
    }
    lines = [("formula", f"{args.output}(t) = {formula_line(text, str(result.folder))}"),
             ("size", f"{size} nodes" + (f" (constants to {digits} significant digits)"
                                         if digits else " (exact constants)"))]
    protected = protections(model.formula_)
    if protected:
        lines.append(("protected", "; ".join(protected) + " (the formula shows the plain form)"))
    lines += dynamic_lines(result.metrics)
    runs_text = runs_line(args, model, losses, best)
    lines += [("runs", runs_text),
              ("time", f"{secs(result.seconds)} fitting and scoring, {evaluations:,} "
                       f"evaluations; {secs(time.perf_counter() - started)} in all"),
              ("folder", str(result.folder))]
    emit(f"gepwb evolve-narx: {args.output} from {inputs} (na {args.na}, "
         f"nb {order_text(args.nb)}, nk {order_text(args.nk)})", lines, payload, args.json)
    return 0


def runs_line(args: argparse.Namespace, model: Any, losses: list[Any], best: int) -> str:
    """The summary's "runs" line: what evolved and what chose the formula."""
    chosen = getattr(model, "training_error_", None)
    if args.method == "multigene":
        row = next((r for r in getattr(model, "pareto_", []) if r["chosen"]), None)
        return (f"{len(losses)} evolving the candidate genes; {len(model.pareto_)} models "
                f"scored (pareto.csv), chosen on the carve-out (last quarter of the training "
                f"record): free-run NMSE {num(row['carve_free_run_nmse']) if row else '-'}")
    if args.focus == "prediction" or chosen is None:
        return (f"best of {len(losses)}: run {best} (loss {num(losses[best])})"
                if len(losses) > 1 else f"1 run (loss {num(losses[0] if losses else None)})")
    # the runs' own losses mix one-step and free-run errors: say what chose
    warm = model._warm_starts()
    return (f"{len(losses)}, one-step warm start "
            f"{', '.join(f'{warm[i % len(warm)]:g}' for i in range(len(losses)))}; "
            f"chosen by the training {args.focus} MSE {num(chosen)}")
