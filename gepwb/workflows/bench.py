"""Benchmarks that print figures (never timed tests).

- :func:`ferreira`: Ferreira's (2001) symbolic regression, y = a^4 + a^3 + a^2 + a on her ten
  fitness cases, with her settings (Table 2 of the paper): F = {+, -, *, /}, P = 30, G = 50,
  h = 6, three genes linked by +, mutation 0.051, one-point 0.2, two-point 0.5, gene
  recombination 0.1, IS/RIS/gene transposition 0.1 with IS/RIS lengths {1, 2, 3}, roulette
  selection with the best cloned, selection-range fitness with M = 100 and precision 0.01. A run
  succeeds when every case is within 0.01 (fitness 1000).
- :func:`throughput`: one long run (default: population 50, 20,000 generations = 1,000,000
  individual-generations) on a table of rows, for wall and CPU time per evaluation, on a
  given number of row threads (``--threads 1`` against ``--threads 2``: one run on both
  cores).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from gepwb.engine.algorithm import Data, GEPConfig, OperatorRates
from gepwb.engine.fitness import FitnessSpec
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import decode
from gepwb.engine.parallel import run_many

FERREIRA_CASES = np.array([2.81, 6.0, 7.043, 8.0, 10.0, 11.38, 12.0, 14.0, 15.0, 20.0])


def ferreira_problem() -> tuple[GenomeSpec, GEPConfig, Data]:
    spec = GenomeSpec.build(head=6, n_genes=3, feature_names=["a"], functions="+,-,*,/")
    rates = OperatorRates(
        mutation=0.051, inversion=0.0, is_transposition=0.1, ris_transposition=0.1,
        gene_transposition=0.1, one_point=0.2, two_point=0.5, gene_recombination=0.1,
        dc_mutation=0.0, dc_inversion=0.0, dc_transposition=0.0, constant_mutation=0.0,
        transposon_lengths=(1, 2, 3),
    )
    config = GEPConfig(
        population=30, generations=50, linker="add", rates=rates, selection="roulette",
        fitness=FitnessSpec("selection-range", linear_scaling=False, selection_range=100.0,
                            precision=0.01),
    )
    a = FERREIRA_CASES
    return spec, config, Data(a[None, :].copy(), a**4 + a**3 + a**2 + a)


def ferreira(runs: int = 100, jobs: int = 1, seed: int = 2001,
             simplify: bool = False) -> dict[str, Any]:
    """Run the benchmark; the JSON-able result has runs, successes, seconds, evaluations and
    formulas (each run's best as an exact SymPy string in ``a``; ``simplify`` passes it through
    ``sympy.simplify`` first, which can take long on unlucky formulas)."""
    import sympy as sp

    from gepwb.export import to_sympy

    spec, config, data = ferreira_problem()
    t0 = time.perf_counter()
    run_many(spec, config, data, seed + 1, n_runs=1)  # warm-up: numba compilation / caches
    warmup = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    results = run_many(spec, config, data, seed, n_runs=runs, n_jobs=jobs)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    best = config.fitness.max_fitness(data.y.size)
    successes = sum(r.fitness >= best - 1e-9 for r in results)
    formulas = []
    for r in results:
        expr = to_sympy(decode(spec, r.genes, r.consts, "add"), exact=True)
        if simplify:
            expr = sp.simplify(expr)
        formulas.append(str(expr))
    return {
        "problem": "Ferreira (2001) symbolic regression: a**4 + a**3 + a**2 + a",
        "runs": runs,
        "jobs": jobs,
        "seed": seed,
        "successes": int(successes),
        "seconds": seconds,
        "seconds_per_run": seconds / runs,
        "cpu_seconds_main_process": cpu,
        "warmup_seconds": warmup,
        "evaluations": int(sum(r.n_evaluations for r in results)),
        "formulas": formulas,
    }


def throughput(rows: int = 63, population: int = 50, generations: int = 20000, jobs: int = 1,
               runs: int = 1, seed: int = 0, data: tuple[np.ndarray, np.ndarray] | None = None,
               feature_names: list[str] | None = None, threads: int = 0,
               linker: str = "add") -> dict[str, Any]:
    """Wall and CPU time of ``runs`` runs of ``population * generations``
    individual-generations.

    ``data`` is (X, y); by default a fixed smooth 3-input function on ``rows`` random rows.
    The GEP settings are the thesis's Table 8.4 defaults (head 8, 3 genes, +, 10 RNCs) on the
    bare loop (no GEP+ guards); ``linker="weighted"`` takes GEPRegressor's genes instead (12 of
    head 3, linked by least-squares weights). ``threads`` is the threads each run evaluates its
    rows on (0: automatic, :func:`gepwb.engine.evaluate.row_threads`); the best losses do not
    depend on it. CPU time counts every thread of this process (not the workers of ``jobs`` > 1).
    """
    from gepwb.engine.evaluate import row_threads, worker_threads

    if data is None:
        rng = np.random.default_rng(seed)
        X = rng.uniform(0.5, 2.0, (rows, 3))
        y = X[:, 0] * np.exp(0.3 * X[:, 1]) + X[:, 2] ** 2
    else:
        X, y = data
    names = feature_names or [f"x{i}" for i in range(X.shape[1])]
    head, genes = (3, 12) if linker == "weighted" else (8, 3)
    spec = GenomeSpec.build(head=head, n_genes=genes, feature_names=names,
                            functions="+,-,*,/,sqrt,exp,ln,sq", n_constants=10)
    config = GEPConfig(population=population, generations=generations, threads=threads,
                       linker=linker)
    d = Data(np.ascontiguousarray(X.T), np.asarray(y, dtype=float))
    run_many(spec, GEPConfig(population=population, generations=5, threads=threads,
                             linker=linker), d, seed, n_runs=1)  # warm-up: compilation, threads
    t0, c0 = time.perf_counter(), time.process_time()
    results = run_many(spec, config, d, seed, n_runs=runs, n_jobs=jobs)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = X.shape[0]
    used = (worker_threads(jobs, runs, n) if threads == 0 and jobs > 1 and runs > 1
            else row_threads(n, threads))
    return {
        "rows": int(n),
        "population": population,
        "generations": generations,
        "runs": runs,
        "jobs": jobs,
        "threads": int(used),
        "linker": linker,
        "individual_generations": population * generations * runs,
        "evaluations": int(sum(r.n_evaluations for r in results)),
        "seconds": seconds,
        "cpu_seconds_main_process": cpu,
        "best_losses": [r.loss for r in results],
    }


def sklearn_split(n_rows: int, seed: int, test_size: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """The split of ``sklearn.model_selection.train_test_split(test_size=0.2,
    random_state=seed)`` (a ``RandomState(seed)`` permutation; the first ceil(0.2 n) rows are
    the test set), so gepwb and peer scripts that use scikit-learn see the same rows."""
    n_test = int(np.ceil(test_size * n_rows))
    perm = np.random.RandomState(seed).permutation(n_rows)
    return perm[n_test:], perm[:n_test]


def extrapolation_split(X: np.ndarray, features: list[str], split: str
                        ) -> tuple[np.ndarray, np.ndarray]:
    """``"extrapolate:FEATURE[:Q]"``: train on the rows whose FEATURE lies below its
    Q-quantile (default 0.8, numpy's linear quantile), test on the rest (beyond the box the
    model was fitted on)."""
    from gepwb.data import DataError

    parts = split.split(":")
    if len(parts) not in (2, 3) or parts[0] != "extrapolate" or parts[1] not in features:
        raise DataError(f"bad split {split!r}: expected random or extrapolate:FEATURE[:Q] with "
                        f"FEATURE in {', '.join(features)}")
    try:
        q = float(parts[2]) if len(parts) == 3 else 0.8
    except ValueError:
        raise DataError(f"bad split {split!r}: Q must be a number in (0, 1)") from None
    if not 0.0 < q < 1.0:
        raise DataError(f"bad split {split!r}: Q must be in (0, 1)")
    x = X[:, features.index(parts[1])]
    inner = x < np.quantile(x, q)
    if inner.sum() < 2 or inner.all():
        raise DataError(f"split {split!r} leaves no training or no test rows")
    return np.flatnonzero(inner), np.flatnonzero(~inner)


def map_comparison(csv: str, target: str, features: list[str], seeds: int = 5,
                   split: str = "random", first_seed: int = 0,
                   trace: Sequence[int] | None = None, reach: float | None = None,
                   **gep_params: Any) -> dict[str, Any]:
    """Median test R^2 of GEPRegressor over ``seeds`` fits of an engine map: seeded 80/20
    splits (``split="random"``), or one extrapolation split (:func:`extrapolation_split`)
    with the seed varying the evolution only; seeds ``first_seed``, ``first_seed + 1``, ...

    With ``trace`` (generation counts; empty: the defaults of
    :func:`gepwb.workflows.bench_trace.checkpoints`) each fit is run in segments on one worker
    and test R^2 is recorded against CPU seconds at each count (``"trace"`` in the result,
    with the first count whose median reaches ``reach``)."""
    from gepwb import GEPRegressor, metrics
    from gepwb.data import read_csv
    from gepwb.engine.pareto import formula_complexity
    from gepwb.workflows import bench_trace

    ds = read_csv(csv, require=[target, *features])
    X, y = ds.matrix(features), ds.column(target)
    points = None
    if trace is not None:
        points = bench_trace.checkpoints(int(gep_params.get("generations")
                                             or GEPRegressor().generations), trace)
        bench_trace.warm_up(X, y, features, gep_params)
    r2s, secs, cpus, sizes, formulas, traces = [], [], [], [], [], []
    for seed in range(first_seed, first_seed + seeds):
        tr, te = (sklearn_split(len(y), seed) if split == "random"
                  else extrapolation_split(X, features, split))
        t0, c0 = time.perf_counter(), time.process_time()
        if points is None:
            model = GEPRegressor(random_state=seed, **gep_params).fit(X[tr], y[tr],
                                                                       feature_names=features)
        else:
            rows, model = bench_trace.traced_fit(X[tr], y[tr], X[te], y[te], features, seed,
                                                 points, gep_params)
            traces.append(rows)
        secs.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)  # this process only (workers not counted)
        r2s.append(metrics.r2(y[te], model.predict(X[te])))
        sizes.append(formula_complexity(model.best_))
        formulas.append(str(model.sympy(exact=False)))
    out = {"data": csv, "target": target, "features": features, "seeds": seeds,
           "first_seed": first_seed, "split": split, "parameters": gep_params,
           "test_r2": r2s, "median_test_r2": float(np.median(r2s)),
           "min_test_r2": float(np.min(r2s)), "seconds_per_fit": float(np.mean(secs)),
           "cpu_seconds_per_fit": float(np.mean(cpus)), "sizes": sizes,
           "formulas": formulas}
    if points is not None:
        out["trace"] = {"per_seed": traces, **bench_trace.summarise(traces, reach)}
    return out
