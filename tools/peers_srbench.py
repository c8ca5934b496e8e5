"""pyoperon on the Nguyen / Keijzer suites, scored exactly as ``gepwb bench srbench`` scores GEP.

Run it from a scratch environment that has pyoperon (never a project dependency), with this
checkout on ``PYTHONPATH`` so that the problems, the samples and the scoring are gepwb's own
(:mod:`gepwb.workflows.srbench`: solved = test R^2 > 0.999, exact recovery after rounding the
constants)::

    python3 -m venv /tmp/peers && /tmp/peers/bin/pip install pyoperon scikit-learn sympy numpy
    PYTHONPATH=. /tmp/peers/bin/python tools/peers_srbench.py nguyen --seeds 3 --json op.json

Each (problem, seed) fits ``pyoperon.sklearn.SymbolicRegressor(random_state=seed,
n_threads=THREADS, max_evaluations=BUDGET)`` (pyoperon's defaults otherwise) on the training
sample, parses its model string (17 significant digits) with SymPy in the problem's variables
and scores it with :func:`gepwb.workflows.srbench.score_model`. The last line has the same
shape as ``gepwb bench srbench``'s.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("suite", choices=("nguyen", "keijzer"))
    p.add_argument("--seeds", type=int, default=3, help="runs per problem (seeds 0..N-1)")
    p.add_argument("--problems", default=None, help="comma-separated names or numbers")
    p.add_argument("--max-evaluations", type=int, default=100_000,
                   help="pyoperon's evaluation budget per fit")
    p.add_argument("--threads", type=int, default=1, help="pyoperon's n_threads")
    p.add_argument("--json", default=None, help="write the per-run results to this file")
    args = p.parse_args(argv)

    import sympy as sp
    from pyoperon.sklearn import SymbolicRegressor

    from gepwb.workflows.srbench import run_suite, score_model

    def fit_operon(problem: Any, data: tuple, seed: int, params: dict) -> dict[str, Any]:
        X_train, y_train = data[0], data[1]
        est = SymbolicRegressor(random_state=seed, n_threads=args.threads,
                                max_evaluations=args.max_evaluations)
        t0 = time.perf_counter()
        est.fit(X_train, y_train)
        seconds = time.perf_counter() - t0
        text = est.get_model_string(est.model_, 17, problem.feature_names)
        expr = sp.sympify(text, locals={v.name: v for v in problem.variables})
        return score_model(problem, est.predict, expr, data, seconds)

    problems = args.problems.split(",") if args.problems else None
    res = run_suite(args.suite, problems, args.seeds,
                    {"max_evaluations": args.max_evaluations, "n_threads": args.threads},
                    fit=fit_operon, progress=lambda line: print(line, file=sys.stderr,
                                                                flush=True))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=1)
    for row in res["problems"]:
        print(f"{row['problem']:11s} solved {row['solution_rate']:.2f} recovered "
              f"{row['recovery_rate']:.2f} median test R2 {row['median_test_r2']:.6f} "
              f"{row['seconds_per_run']:.2f} s")
    print(f"pyoperon srbench {res['suite']}: solved {res['solved']}/{res['runs']}, recovered "
          f"{res['recovered']}/{res['runs']}, {res['seconds_per_problem']:.2f} s per problem")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
