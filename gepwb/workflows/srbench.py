"""``gepwb bench srbench``: solution and exact-recovery rates on the Nguyen and Keijzer suites.

For every problem of :mod:`gepwb.workflows.srbench_problems` and every seed, the estimator is
fitted on the training set and scored on the test set, as users of symbolic-regression
benchmarks report it (e.g. La Cava et al. 2021, SRBench):

- **solved**: test R^2 > 0.999;
- **recovered** (exact symbolic recovery): the model, with every constant replaced by the
  simplest rational (or rational multiple of pi) within a relative 1e-6 of it and constants
  below 1e-9 in magnitude dropped (:func:`round_constants`), satisfies
  ``sympy.simplify(model - truth) == 0``. Variables whose training range is non-negative are
  declared so, so that ``sqrt(|x|)`` and ``sqrt(x)`` agree where the problem lives. A numerical
  screen runs first (the rounded model must match the truth on the test set to 1e-9), so
  SymPy only simplifies candidates that can be equal; expressions of more than
  :data:`MAX_OPS` operations are not simplified (a bound by size, never by wall time);
- **seconds**: wall time of the fit (GEP's evaluator is compiled by a throw-away fit first).

The scoring (:func:`score_model`) needs only numpy and SymPy, so a peer (pyoperon, say) can be
measured the same way from its own environment.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import sympy as sp

from gepwb.engine.regressor import GEPRegressor
from gepwb.workflows.srbench_problems import Problem, suite

SOLVED_R2 = 0.999
_WARM: list[bool] = []
MAX_OPS = 400
REL_TOL = 1e-6


def _r2(y: np.ndarray, p: np.ndarray) -> float:
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    with np.errstate(all="ignore"):
        ss_res = float(np.sum((y - p) ** 2))
    if not np.isfinite(ss_res):
        return -np.inf
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else -np.inf)


def round_constants(expr: sp.Expr, rel_tol: float = REL_TOL, zero: float = 1e-9) -> sp.Expr:
    """Each float of ``expr`` as the simplest rational (or rational multiple of pi) near it."""
    subs: dict[sp.Expr, sp.Expr] = {}
    for c in expr.atoms(sp.Float):
        v = float(c)
        if abs(v) < zero:
            subs[c] = sp.Integer(0)
        else:
            subs[c] = sp.nsimplify(v, [sp.pi], tolerance=rel_tol * abs(v))
    return expr.xreplace(subs)


def _domain_symbols(problem: Problem, X: np.ndarray) -> dict[sp.Symbol, sp.Symbol]:
    """Each variable with its sign assumption from the training range."""
    out = {}
    for j, v in enumerate(problem.variables):
        lo = float(X[:, j].min())
        if lo > 0:
            out[v] = sp.Symbol(v.name, positive=True)
        elif lo >= 0:
            out[v] = sp.Symbol(v.name, nonnegative=True)
        else:
            out[v] = v
    return out


def recovered(problem: Problem, expr: sp.Expr, X_train: np.ndarray, X_test: np.ndarray,
              y_test: np.ndarray) -> bool:
    """Exact symbolic recovery of the problem's truth by ``expr`` (see the module docstring)."""
    rounded = round_constants(sp.sympify(expr))
    by_name = {v.name: v for v in problem.variables}
    if any(s.name not in by_name for s in rounded.free_symbols):
        return False
    # the model's symbols may carry other assumptions than the truth's: match them by name
    rounded = rounded.xreplace({s: by_name[s.name] for s in rounded.free_symbols})
    fn = sp.lambdify(problem.variables, rounded, "numpy")
    with np.errstate(all="ignore"):
        pred = np.broadcast_to(np.asarray(fn(*X_test.T), dtype=float), y_test.shape)
    scale = 1.0 + np.abs(y_test)
    if not np.all(np.abs(pred - y_test) <= 1e-9 * scale):
        return False
    if sp.count_ops(rounded) > MAX_OPS:
        return False
    dom = _domain_symbols(problem, X_train)
    diff = (rounded - problem.truth).xreplace(dom)
    return bool(sp.simplify(diff) == 0 or sp.simplify(diff.rewrite(sp.log)) == 0)


def score_model(problem: Problem, predict: Callable[[np.ndarray], np.ndarray], expr: Any,
                data: tuple[np.ndarray, ...], seconds: float) -> dict[str, Any]:
    """Test R^2, solved, recovered and time of one fitted model on one problem's data
    (``expr`` None: no symbolic form, so not recovered)."""
    X_train, _, X_test, y_test = data
    with np.errstate(all="ignore"):
        r2 = _r2(y_test, np.asarray(predict(X_test), dtype=float).ravel())
    solved = bool(np.isfinite(r2) and r2 > SOLVED_R2)
    rec = bool(solved and expr is not None
               and recovered(problem, expr, X_train, X_test, y_test))
    return {"test_r2": float(r2), "solved": solved, "recovered": rec,
            "seconds": float(seconds), "formula": "" if expr is None else str(expr)}


def fit_gep(problem: Problem, data: tuple[np.ndarray, ...], seed: int,
            params: dict[str, Any]) -> dict[str, Any]:
    """Fit :class:`gepwb.GEPRegressor` (its defaults, updated by ``params``) and score it."""
    X_train, y_train = data[0], data[1]
    if not _WARM:  # compile the evaluator (numba) outside the timed fit
        GEPRegressor(**{**params, "generations": 1}).fit(X_train, y_train)
        _WARM.append(True)
    model = GEPRegressor(random_state=seed, **params)
    t0 = time.perf_counter()
    model.fit(X_train, y_train, feature_names=problem.feature_names)
    seconds = time.perf_counter() - t0
    res = score_model(problem, model.predict, _model_expr(model), data, seconds)
    res["n_evaluations"] = int(model.n_evaluations_)
    return res


def _model_expr(model: Any) -> sp.Expr | None:
    """The plain SymPy form, else the exact one, else None (a SymPy form can fail to build,
    e.g. on a constant divided by a constant 0)."""
    for exact in (False, True):
        try:
            return model.sympy(exact=exact)
        except (ZeroDivisionError, ValueError, TypeError):
            continue
    return None


def run_suite(
    suite_name: str, problems: Sequence[str] | None = None, seeds: int = 1,
    params: dict[str, Any] | None = None,
    fit: Callable[[Problem, tuple, int, dict], dict] = fit_gep,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every (problem, seed) of a suite: per-run results and the per-problem and suite rates.

    ``problems`` picks by name (``Nguyen-7``) or number (``7``); seeds are 0..seeds-1.
    """
    if seeds < 1:
        raise ValueError("seeds must be at least 1")
    chosen = select(suite(suite_name), problems)
    params = dict(params or {})
    rows: list[dict[str, Any]] = []
    for prob in chosen:
        runs = []
        for seed in range(seeds):
            data = prob.sample(seed)
            res = fit(prob, data, seed, params)
            res["seed"] = seed
            runs.append(res)
            if progress is not None:
                progress(f"{prob.name} seed {seed}: test R2 {res['test_r2']:.6f}"
                         f"{' solved' if res['solved'] else ''}"
                         f"{' recovered' if res['recovered'] else ''} ({res['seconds']:.1f} s)")
        rows.append({"problem": prob.name, "truth": str(prob.truth),
                     "solution_rate": float(np.mean([r["solved"] for r in runs])),
                     "recovery_rate": float(np.mean([r["recovered"] for r in runs])),
                     "median_test_r2": float(np.median([r["test_r2"] for r in runs])),
                     "seconds_per_run": float(np.mean([r["seconds"] for r in runs])),
                     "runs": runs})
    n = len(rows) * seeds
    return {"suite": suite_name, "seeds": seeds, "params": params, "problems": rows,
            "solved": int(sum(r["solved"] for p in rows for r in p["runs"])),
            "recovered": int(sum(r["recovered"] for p in rows for r in p["runs"])),
            "runs": n,
            "solution_rate": float(np.mean([p["solution_rate"] for p in rows])),
            "recovery_rate": float(np.mean([p["recovery_rate"] for p in rows])),
            "seconds_per_problem": float(np.mean([p["seconds_per_run"] for p in rows]))}


def select(problems: list[Problem], wanted: Sequence[str] | None) -> list[Problem]:
    """The problems named (``Keijzer-5``, ``keijzer-5`` or ``5``), in suite order."""
    if not wanted:
        return problems
    by_key: dict[str, Problem] = {}
    for p in problems:
        by_key[p.name.lower()] = p
        by_key[p.name.split("-")[1]] = p
    picked = []
    for w in wanted:
        key = str(w).strip().lower()
        if key not in by_key:
            names = ", ".join(p.name for p in problems)
            raise ValueError(f"unknown problem {w!r}; choose from {names}")
        if by_key[key] not in picked:
            picked.append(by_key[key])
    return [p for p in problems if p in picked]
