"""Option groups shared by several commands, each defined once.

- :func:`add_engine_args`: every GEP engine flag (``evolve`` and ``evolve-narx`` both call it,
  with their own defaults), and :func:`engine_kwargs` maps the parsed flags onto the
  ``GEPRegressor`` parameters of the same meaning;
- :func:`add_output_args`: ``--json`` (the summary as one JSON object on stdout), ``--quiet``,
  ``--verbose``;
- :class:`Formatter`: every command's ``--help`` shows each option's default.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from gepwb.cli.common import MAX_FLAG_MAGNITUDE, nonneg_int, positive_int
from gepwb.engine.fitness import fitness_names
from gepwb.engine.primitives import function_help

FITNESS_CHOICES = fitness_names()  # from the fitness records
SELECTION_CHOICES = ("tournament", "roulette", "nsga2")
EVALUATOR_CHOICES = ("auto", "numba", "numpy")
BACKEND_CHOICES = ("loky", "threading", "multiprocessing", "dask")
#: the operator rates of ``GEPRegressor`` that ``--rates`` may set (thesis Table 8.4)
RATE_NAMES = ("mutation", "inversion", "is_transposition", "ris_transposition",
              "gene_transposition", "one_point", "two_point", "gene_recombination",
              "dc_mutation", "dc_inversion", "dc_transposition", "constant_mutation")
FUNCTION_HELP = f"function set, names or aliases: {function_help()}"  # from the records


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)`` after each option's help; keeps the description's line breaks."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return "\n".join(indent + line for line in text.splitlines())

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or any(action.default is v for v in (None, False)) \
                or action.default == argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)


def jobs_count(text: str) -> int:
    """``--jobs``: a positive worker count, or negative in joblib's sense (-1: all cores)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v == 0:
        raise argparse.ArgumentTypeError("--jobs must be a positive count or negative (joblib)")
    return v


def add_engine_args(p: argparse.ArgumentParser, *, generations: int | None = None,
                    runs: int | None = None, functions: str | None = None,
                    genes: int | None = None, head: int | None = None,
                    linker: str | None = None, linkers: tuple[str, ...] | None = None) -> None:
    """The GEP engine's flags (thesis Table 8.4 settings), one group for every GEP command;
    the budget, genes and function set default to ``GEPRegressor``'s
    (:data:`gepwb.engine.regressor.DEFAULTS`) unless the command gives its own."""
    from gepwb.engine.regressor import DEFAULTS

    generations = DEFAULTS["generations"] if generations is None else generations
    runs = DEFAULTS["n_runs"] if runs is None else runs
    functions = ",".join(DEFAULTS["functions"]) if functions is None else functions
    genes = DEFAULTS["genes"] if genes is None else genes
    head = DEFAULTS["head"] if head is None else head
    linker = DEFAULTS["linker"] if linker is None else linker
    linkers = ("add", "mul", "weighted") if linkers is None else linkers
    g = p.add_argument_group("GEP engine (thesis Table 8.4)")
    _add_genome_args(g, generations=generations, head=head, genes=genes, linker=linker,
                     linkers=linkers, functions=functions)
    _add_run_args(g, runs=runs)
    _add_finer_args(p)


def _add_genome_args(g: argparse._ArgumentGroup, *, generations: int, head: int, genes: int,
                     linker: str, linkers: tuple[str, ...], functions: str) -> None:
    """The seed, the budget, the chromosome, the function set, the fitness and the
    selection."""
    g.add_argument("--seed", type=int, default=0,
                   help="seed of the evolution (and of the split unless --split-seed is given)")
    g.add_argument("--generations", type=positive_int, default=generations,
                   help="generations per run")
    g.add_argument("--population", type=positive_int, default=50,
                   help="chromosomes in the population")
    g.add_argument("--head", type=positive_int, default=head,
                   help="head length h of each gene (tail t = h (n_max - 1) + 1)")
    g.add_argument("--genes", type=positive_int, default=genes, help="genes per chromosome")
    g.add_argument("--linker", choices=linkers, default=linker,
                   help="linking function joining the genes (weighted: a + w1 g1 + ... + wG gG, "
                        "the weights by least squares)" if "weighted" in linkers else
                   "linking function joining the genes")
    g.add_argument("--functions", default=functions, help=FUNCTION_HELP)
    g.add_argument("--constants", action=argparse.BooleanOptionalAction, default=True,
                   help="random numerical constants in a Dc domain")
    g.add_argument("--n-constants", type=positive_int, default=10,
                   help="random numerical constants per gene")
    g.add_argument("--fitness", choices=FITNESS_CHOICES, default="rmse",
                   help="loss minimised on the training rows")
    g.add_argument("--selection", choices=SELECTION_CHOICES, default="tournament",
                   help="parent selection (nsga2: over loss and formula size)")
    g.add_argument("--no-linear-scaling", action="store_true",
                   help="fit the raw formula, without the least-squares intercept + slope * "
                   "formula map")


def _add_run_args(g: argparse._ArgumentGroup, *, runs: int) -> None:
    """The independent runs, their workers and evaluator, and the checkpoint."""
    g.add_argument("--runs", type=positive_int, default=runs,
                   help="independent runs (seeds spawned from --seed); the best is kept")
    g.add_argument("--compact-runs", type=nonneg_int, default=None,
                   help="more runs on compact chromosomes (4 genes of head 4) whose short "
                   "formulas join the accuracy/size front and the final choice; 0: none "
                   "(default: the engine's, 2)")
    g.add_argument("--jobs", type=jobs_count, default=1,
                   help="workers for the independent runs: parallelises across --runs "
                   "(one run uses several cores only on large data, see --threads); -1 uses "
                   "every core")
    g.add_argument("--backend", choices=BACKEND_CHOICES, default=None,
                   help="joblib backend for --jobs other than 1 (default: loky); dask needs "
                   "gepwb[dask]")
    g.add_argument("--scheduler", default=None,
                   help="with --backend dask: address of a running Dask scheduler "
                   "(default: a local cluster for this run)")
    g.add_argument("--evaluator", choices=EVALUATOR_CHOICES, default="auto",
                   help="formula evaluator: compiled numba, plain numpy, or auto (numba when "
                   "installed)")
    g.add_argument("--threads", type=nonneg_int, default=0,
                   help="threads one run evaluates its rows on: 0 (auto) uses every core from "
                   "4000 rows on, shared out between --jobs workers; the result is the same "
                   "for any number")
    g.add_argument("--checkpoint", default=None,
                   help="checkpoint file, written during the run and resumed from when present; "
                   "with several --runs one file per run, FILE.run0, FILE.run1, ... "
                   "(default: none)")


def _add_finer_args(p: argparse.ArgumentParser) -> None:
    """The finer settings, in their own group (each defaults to the engine's)."""
    a = p.add_argument_group("GEP engine, finer settings (default: the engine's, thesis "
                             "Table 8.4)")
    a.add_argument("--tournament-size", type=positive_int, default=None,
                   help="contestants per tournament (default: the engine's, 3)")
    a.add_argument("--target-fitness", type=float, default=None,
                   help="stop a run once its best loss reaches this (selection-range: once its "
                   "score does) (default: run every generation)")
    a.add_argument("--checkpoint-every", type=positive_int, default=None,
                   help="generations between checkpoint writes (default: the engine's, 100)")
    a.add_argument("--constant-range", type=float_pair, default=None, metavar="LO,HI",
                   help="range the random numerical constants are drawn from; write "
                   "--constant-range=-2,3 when LO is negative (default: the engine's, -10,10)")
    a.add_argument("--envelope", choices=("gate", "final", "off"), default=None,
                   help="envelope check over the training inputs' box (or --bounds): final = "
                   "the final formula never blows up there, gate = evolution also drops "
                   "individuals with unbounded interval bounds, off (default: the engine's, "
                   "gate)")
    a.add_argument("--bounds", default=None, metavar="NAME=LO:HI,...",
                   help="the envelope box, every feature named (default: the training inputs' "
                   "bounding box)")
    a.add_argument("--constant-opt", action=argparse.BooleanOptionalAction, default=None,
                   help="Levenberg-Marquardt on the constants of the best individuals "
                   "(default: the engine's, on)")
    a.add_argument("--select-final", choices=("accurate", "knee", "best", "validation"),
                   default=None,
                   help="final model, both of the first two evolving on the training rows less "
                   "a validation carve-out: accurate (also called validation) = the simplest "
                   "model within 2%% of the best loss on all training rows, large; knee = where "
                   "more size stops buying accuracy (the least fitted MSE plus the carve-out's "
                   "measured price of a node times the size), compact; best = evolve on every "
                   "row, keep the lowest training loss (default: the engine's, accurate)")
    a.add_argument("--rates", type=rate_list, default=None, metavar="NAME=P,...",
                   help="operator rates, e.g. mutation=0.05,inversion=0.1; names: "
                   f"{', '.join(RATE_NAMES)} (default: the thesis's Table 8.4 rates)")


def float_pair(text: str) -> tuple[float, float]:
    """``"-10,10"`` -> (-10.0, 10.0), LO < HI, both finite and at most 1e100 in magnitude
    (the engine draws from the range: an infinite or astronomic one overflows)."""
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI, got {text!r}") from None
    if not all(math.isfinite(v) and abs(v) <= MAX_FLAG_MAGNITUDE for v in (lo, hi)):
        raise argparse.ArgumentTypeError(f"expected finite LO,HI of magnitude at most "
                                         f"{MAX_FLAG_MAGNITUDE:g}, got {text!r}")
    if not lo < hi:
        raise argparse.ArgumentTypeError(f"expected LO < HI, got {text!r}")
    return lo, hi


def rate_list(text: str) -> dict[str, float]:
    """``"mutation=0.05,inversion=0.1"`` -> {"mutation": 0.05, "inversion": 0.1}, each in
    [0, 1] and named as a ``GEPRegressor`` rate."""
    rates: dict[str, float] = {}
    for item in (s.strip() for s in text.split(",") if s.strip()):
        name, _, value = item.partition("=")
        name = name.strip().replace("-", "_")
        if name not in RATE_NAMES:
            raise argparse.ArgumentTypeError(
                f"unknown rate {name!r}; choose from {', '.join(RATE_NAMES)}")
        try:
            rates[name] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"rate {name} needs a number, got {value!r}") \
                from None
        if not 0.0 <= rates[name] <= 1.0:
            raise argparse.ArgumentTypeError(f"rate {name} must be in [0, 1], got {value}")
    if not rates:
        raise argparse.ArgumentTypeError("expected NAME=P,...")
    return rates


def add_output_args(p: argparse.ArgumentParser, *, progress: bool = True) -> None:
    """``--json``, ``--quiet``, ``--verbose`` (and ``--no-progress`` for commands with a bar)."""
    g = p.add_argument_group("output")
    g.add_argument("--json", action="store_true",
                   help="print the summary as one JSON object on stdout (nothing else there)")
    level = g.add_mutually_exclusive_group()
    level.add_argument("--quiet", "-q", action="store_true",
                       help="no progress bar, stage lines or notes on stderr")
    level.add_argument("--verbose", "-v", action="store_true",
                       help="more detail: stage timings, every run's loss, library warnings in "
                       "full")
    if progress:
        g.add_argument("--no-progress", action="store_true",
                       help="no progress bar on stderr (stage lines and notes stay)")


def engine_kwargs(args: argparse.Namespace, functions: tuple[str, ...] | str) -> dict[str, Any]:
    """The ``GEPRegressor`` parameters that the engine flags set (the finer settings only when
    given, so the engine's own defaults stay the one source)."""
    finer = {k: getattr(args, k, None) for k in ("tournament_size", "target_fitness",
                                                 "checkpoint_every", "constant_range",
                                                 "envelope", "bounds", "select_final",
                                                 "compact_runs", "shape")}
    if getattr(args, "constant_opt", None) is not None:
        finer["constant_optimisation"] = args.constant_opt
    return {
        **{k: v for k, v in finer.items() if v is not None},
        **(getattr(args, "rates", None) or {}),
        "population": args.population,
        "generations": args.generations,
        "head": args.head,
        "genes": args.genes,
        "linker": args.linker,
        "functions": functions,
        "n_constants": args.n_constants if args.constants else 0,
        "selection": args.selection,
        "fitness": args.fitness,
        "linear_scaling": not args.no_linear_scaling,
        "n_runs": args.runs,
        "n_jobs": args.jobs,
        "backend": args.backend,
        "eval_backend": args.evaluator,
        "threads": getattr(args, "threads", 0),
        "random_state": args.seed,
        "checkpoint": args.checkpoint,
    }


def engine_flags(args: argparse.Namespace) -> list[str]:
    """The engine flags as a command line (for ``manifest.json``), every value explicit."""
    parts: list[str] = []
    for flag in ("seed", "generations", "population", "head", "genes", "linker", "functions"):
        parts += [f"--{flag}", str(getattr(args, flag))]
    parts += ["--constants" if args.constants else "--no-constants"]
    parts += ["--n-constants", str(args.n_constants), "--fitness", args.fitness]
    parts += ["--selection", args.selection, "--runs", str(args.runs), "--jobs", str(args.jobs)]
    if args.no_linear_scaling:
        parts.append("--no-linear-scaling")
    if args.backend:
        parts += ["--backend", args.backend]
    if args.evaluator != "auto":
        parts += ["--evaluator", args.evaluator]
    if getattr(args, "threads", 0):
        parts += ["--threads", str(args.threads)]
    if args.checkpoint:
        parts += ["--checkpoint", args.checkpoint]
    for flag in ("tournament_size", "target_fitness", "checkpoint_every", "envelope", "bounds",
                 "select_final"):
        if getattr(args, flag, None) is not None:
            parts += ["--" + flag.replace("_", "-"), str(getattr(args, flag))]
    if getattr(args, "constant_opt", None) is not None:
        parts.append("--constant-opt" if args.constant_opt else "--no-constant-opt")
    if getattr(args, "constant_range", None) is not None:
        parts += ["--constant-range", ",".join(repr(v) for v in args.constant_range)]
    if getattr(args, "rates", None):
        parts += ["--rates", ",".join(f"{k}={v!r}" for k, v in args.rates.items())]
    for constraint in getattr(args, "shape", None) or ():
        parts += ["--shape", constraint]
    return parts


def add_shape_arg(g: argparse._ArgumentGroup) -> None:
    """``--shape``, repeatable: the shape constraints of :mod:`gepwb.engine.shape`."""
    g.add_argument("--shape", action="append", default=None, metavar="CONSTRAINT",
                   help="shape constraint kept over the envelope box, repeatable: "
                   "increasing:X, decreasing:X, convex:X, concave:X (X a feature), positive, "
                   "bounds:LO,HI (certified by interval bounds of the derivative, else "
                   "checked on a dense sample; envelope.json's 'shape')")
