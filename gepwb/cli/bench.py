"""``gepwb bench ferreira|throughput``: benchmarks that print figures."""

from __future__ import annotations

import argparse

from gepwb.cli.common import nonneg_int, positive_int
from gepwb.cli.options import Formatter, add_shape_arg
from gepwb.data import write_json


def generation_list(text: str) -> tuple[int, ...]:
    """``"100,200,500"`` -> (100, 200, 500): positive generation counts."""
    try:
        out = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected generation counts G,G,..., got {text!r}") \
            from None
    if not out or min(out) <= 0:
        raise argparse.ArgumentTypeError(f"expected positive generation counts, got {text!r}")
    return out


def _ferreira(args: argparse.Namespace) -> int:
    from gepwb.workflows.bench import ferreira

    res = ferreira(runs=args.runs, jobs=args.jobs, seed=args.seed,
                   simplify=args.simplify)
    if args.json:
        write_json(args.json, res)
    print(f"ferreira: {res['successes']}/{res['runs']} successes, {res['seconds']:.3f} s "
          f"({1000 * res['seconds_per_run']:.2f} ms per run, {args.jobs} job(s)), "
          f"{res['evaluations']} evaluations, warm-up {res['warmup_seconds']:.2f} s")
    return 0


def _throughput(args: argparse.Namespace) -> int:
    from gepwb.workflows.bench import throughput

    data = names = None
    if args.data:
        from gepwb.bundled import resolve_data
        from gepwb.data import read_csv

        ds = read_csv(resolve_data(args.data), require=[args.target, *args.features])
        X, y = ds.matrix(args.features)[: args.rows], ds.column(args.target)[: args.rows]
        data, names = (X, y), args.features
    res = throughput(rows=args.rows, population=args.population, generations=args.generations,
                     jobs=args.jobs, runs=args.runs, seed=args.seed, data=data,
                     feature_names=names, threads=args.threads, linker=args.linker)
    if args.json:
        write_json(args.json, res)
    print(f"throughput: {res['runs']} run(s) x {res['population']} x {res['generations']} "
          f"generations ({res['linker']} linker) on {res['rows']} rows with {res['jobs']} job(s), "
          f"{res['threads']} row thread(s) per run: {res['seconds']:.2f} s "
          f"(CPU {res['cpu_seconds_main_process']:.2f} s), {res['evaluations']} evaluations "
          f"({res['evaluations'] / res['seconds']:.0f} per s)")
    return 0


def _map(args: argparse.Namespace) -> int:
    from gepwb.bundled import resolve_data
    from gepwb.workflows.bench import map_comparison

    given = {k: getattr(args, a) for k, a in (
        ("generations", "generations"), ("population", "population"), ("head", "head"),
        ("genes", "genes"), ("linker", "linker"), ("functions", "functions"),
        ("n_runs", "runs"))
        if getattr(args, a) is not None}
    if args.shape:
        given["shape"] = list(args.shape)
    res = map_comparison(str(resolve_data(args.data)), args.target, args.features, args.seeds,
                         split=args.split, first_seed=args.first_seed, n_jobs=args.jobs,
                         trace=args.trace, reach=args.reach, **given)
    if args.json:
        write_json(args.json, res)
    r2 = " ".join(f"{v:.4f}" for v in res["test_r2"])
    print(f"map: {args.target} from {','.join(args.features)}"
          + (f" ({args.split} split)" if args.split != "random" else "")
          + (f" with {', '.join(args.shape)}" if args.shape else "") + ": median test R2 "
          f"{res['median_test_r2']:.4f} (min {res['min_test_r2']:.4f}; per seed {r2}), "
          f"{res['seconds_per_fit']:.2f} s per fit (CPU {res['cpu_seconds_per_fit']:.2f} s), "
          f"sizes {' '.join(map(str, res['sizes']))} nodes")
    if "trace" in res:
        from gepwb.workflows.bench_trace import trace_text

        print("\n".join(trace_text(res["trace"])))
    return 0


def _srbench(args: argparse.Namespace) -> int:
    import sys

    from gepwb.errors import GepwbError
    from gepwb.workflows.srbench import run_suite

    params = {k: v for k, v in (("generations", args.generations),
                                ("population", args.population),
                                ("functions", args.functions)) if v is not None}
    try:
        res = run_suite(args.suite, args.problems, args.seeds, params,
                        progress=lambda line: print(line, file=sys.stderr, flush=True))
    except ValueError as exc:
        raise GepwbError(str(exc)) from None
    if args.json:
        write_json(args.json, res)
    for p in res["problems"]:
        print(f"{p['problem']:11s} solved {p['solution_rate']:.2f} recovered "
              f"{p['recovery_rate']:.2f} median test R2 {p['median_test_r2']:.6f} "
              f"{p['seconds_per_run']:.2f} s")
    print(f"srbench {res['suite']}: solved {res['solved']}/{res['runs']}, recovered "
          f"{res['recovered']}/{res['runs']}, {res['seconds_per_problem']:.2f} s per problem")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks (Ferreira's symbolic regression, throughput)",
                       formatter_class=Formatter)
    inner = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    _register_ferreira(inner)
    _register_throughput(inner)
    _register_map(inner)
    _register_srbench(inner)


def _register_ferreira(inner: argparse._SubParsersAction) -> None:
    """``bench ferreira``: Ferreira's (2001) symbolic regression benchmark."""
    f = inner.add_parser("ferreira", help="Ferreira (2001) symbolic regression a^4+a^3+a^2+a",
                         formatter_class=Formatter)
    f.add_argument("--runs", type=positive_int, default=100, help="independent runs")
    f.add_argument("--jobs", type=positive_int, default=1,
                   help="workers for the independent runs (parallelises across --runs)")
    f.add_argument("--seed", type=int, default=2001, help="seed the run seeds are spawned from")
    f.add_argument("--json", default=None, help="write the result as JSON to this file")
    f.add_argument("--simplify", action="store_true",
                   help="simplify each formula with SymPy (slow on some formulas)")
    f.set_defaults(func=_ferreira)


def _register_throughput(inner: argparse._SubParsersAction) -> None:
    """``bench throughput``: one long run, P x G individual-generations."""
    t = inner.add_parser("throughput", help="one long run: P x G individual-generations",
                         formatter_class=Formatter)
    t.add_argument("--rows", type=positive_int, default=63, help="fitness cases")
    t.add_argument("--population", type=positive_int, default=50, help="chromosomes")
    t.add_argument("--generations", type=positive_int, default=20000, help="generations per run")
    t.add_argument("--runs", type=positive_int, default=1, help="independent runs")
    t.add_argument("--jobs", type=positive_int, default=1,
                   help="workers for the independent runs (parallelises across --runs)")
    t.add_argument("--seed", type=int, default=0, help="random seed")
    t.add_argument("--threads", type=nonneg_int, default=0,
                   help="threads each run evaluates its rows on (0: automatic, several only "
                   "from 4000 rows on; the result is the same for any number)")
    t.add_argument("--linker", choices=("add", "mul", "weighted"), default="add",
                   help="linking function (add: the thesis's 3 genes of head 8; weighted: "
                   "GEPRegressor's 12 genes of head 3 with least-squares weights)")
    t.add_argument("--data", default=None,
                   help="CSV or bundled dataset to take the rows from (default: random rows)")
    t.add_argument("--target", default="torque_nm", help="column to model (with --data)")
    t.add_argument("--features", type=lambda s: s.split(","),
                   default=["spark_advance_deg", "throttle_pct", "speed_rpm"],
                   help="input columns (with --data)")
    t.add_argument("--json", default=None, metavar="FILE", help="also write the result to FILE")
    t.set_defaults(func=_throughput)


def _register_map(inner: argparse._SubParsersAction) -> None:
    """``bench map``: median test R2 over seeded splits of an engine map."""
    m = inner.add_parser("map", help="median test R2 over seeded 80/20 splits of an engine map "
                         "(the splits of sklearn's train_test_split, as peer scripts use)",
                         formatter_class=Formatter)
    m.add_argument("--data", required=True, help="engine map: a CSV or a bundled dataset name")
    m.add_argument("--target", required=True, help="column to model")
    m.add_argument("--features", required=True, type=lambda s: s.split(","),
                   help="input columns, A,B,C")
    m.add_argument("--seeds", type=positive_int, default=5, help="seeded splits (one fit each)")
    m.add_argument("--first-seed", type=int, default=0,
                   help="the first seed (the seeds are FIRST, FIRST+1, ...)")
    m.add_argument("--split", default="random", metavar="random|extrapolate:FEATURE[:Q]",
                   help="random: seeded 80/20 splits; extrapolate:FEATURE[:Q]: fit on the rows "
                   "with FEATURE below its Q-quantile (default 0.8), test on the rest, the "
                   "seed varying the evolution only")
    add_shape_arg(m)
    # every engine setting defaults to GEPRegressor's (gepwb evolve's): the map is measured
    # with the defaults a user gets
    m.add_argument("--generations", type=positive_int, default=None,
                   help="generations per run (default: GEPRegressor's)")
    m.add_argument("--population", type=positive_int, default=None,
                   help="chromosomes (default: GEPRegressor's)")
    m.add_argument("--head", type=positive_int, default=None,
                   help="head length (default: GEPRegressor's)")
    m.add_argument("--genes", type=positive_int, default=None,
                   help="genes per chromosome (default: GEPRegressor's)")
    m.add_argument("--linker", choices=("weighted", "add", "mul"), default=None,
                   help="linking function (default: GEPRegressor's)")
    m.add_argument("--functions", default=None, help="function set (default: GEPRegressor's)")
    m.add_argument("--runs", type=positive_int, default=None,
                   help="independent runs per fit (default: GEPRegressor's)")
    m.add_argument("--jobs", type=positive_int, default=1,
                   help="workers for the independent runs (parallelises across --runs)")
    m.add_argument("--trace", type=generation_list, nargs="?", const=(), default=None,
                   metavar="G,G,...",
                   help="record test R2 against CPU seconds at these generation counts (given "
                   "alone: 25,50,100,200,300,500,750,1000,... up to --generations), each fit run "
                   "in segments on one worker through a checkpoint (the budget stays in "
                   "generations; the last count is the plain fit)")
    m.add_argument("--reach", type=float, default=None, metavar="R2",
                   help="with --trace: report the first count whose median test R2 reaches "
                   "R2 (e.g. a peer's)")
    m.add_argument("--json", default=None, metavar="FILE", help="also write the result to FILE")
    m.set_defaults(func=_map)


def _register_srbench(inner: argparse._SubParsersAction) -> None:
    """``bench srbench``: the Nguyen or Keijzer suite."""
    s = inner.add_parser("srbench", help="Nguyen or Keijzer suite: solution rate (test R2 > "
                         "0.999), exact symbolic recovery, time per problem",
                         formatter_class=Formatter)
    s.add_argument("--suite", required=True, choices=("nguyen", "keijzer"),
                   help="the problem suite")
    s.add_argument("--problems", type=lambda t: t.split(","), default=None,
                   help="comma-separated names or numbers (default: the whole suite)")
    s.add_argument("--seeds", type=positive_int, default=1, help="runs per problem")
    s.add_argument("--generations", type=positive_int, default=None,
                   help="default: GEPRegressor's")
    s.add_argument("--population", type=positive_int, default=None,
                   help="default: GEPRegressor's")
    s.add_argument("--functions", default=None, help="default: GEPRegressor's")
    s.add_argument("--json", default=None, metavar="FILE", help="also write the result to FILE")
    s.set_defaults(func=_srbench)
