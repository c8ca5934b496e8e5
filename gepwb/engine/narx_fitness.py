"""Simulation-focused fitness of GEP-NARX: free-run and k-step errors of evolved formulas.

The engine's evaluators score a chromosome over every regressor row at once, which only the
one-step (series-parallel) error allows: a free run (the thesis's parallel model, §5.7) feeds
each output back, so sample t waits for sample t-1. This module therefore works on decoded
formulas, with the formula's tree compiled once into numpy source whose *constants are
arguments* (:func:`compile_formula`). One call evaluates the formula for a whole batch of
constant vectors at once, so

- :func:`free_run_batch` simulates B parameter vectors of one formula together, time step by
  time step (one numpy call on (B,) arrays per sample); a member that turns non-finite or
  leaves the divergence bound (:func:`gepwb.dynamic.divergence_bound`) is NaN from there on;
- :func:`k_step_batch` is the multiple-shooting prediction y(t | t-k): every window of k
  samples, started from measured outputs, evaluated in parallel as rows (k numpy calls);
- :func:`optimise_constants` fits the formula's constants, intercept and slope to the
  simulation (or k-step) error by our Levenberg-Marquardt (:mod:`gepwb.levmar`); the columns
  (one perturbed parameter each) are simulated in the same batch as the residual.

The errors are mean squared errors over the samples from ``max_lag`` on (thesis Eq. 8.4); a
diverged candidate's error is ``inf``, so it never wins a comparison.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from gepwb import dynamic
from gepwb import portable as pm
from gepwb.dynamic import Lags
from gepwb.engine.karva import Formula, Tree
from gepwb.engine.primitives import EPS, PRIMITIVES
from gepwb.portable import lstsq, matmul

if TYPE_CHECKING:
    from gepwb.engine.regressor import GEPRegressor

#: the training-error measures a GEP-NARX can be selected and refined on
FOCUS_CHOICES = ("simulation", "prediction", "k-step")

#: f(theta, *columns) with theta a list of arrays (constants, then intercept and slope)
BatchMap = Callable[..., np.ndarray]


@dataclass(frozen=True)
class CompiledFormula:
    """A formula with its constants lifted out: ``fn(theta, *regressors)``."""

    fn: BatchMap
    theta: np.ndarray  # the formula's own constants (tree order), intercept, slope
    source: str


def _constants(tree: Tree) -> list[float]:
    if tree[0] == "c":
        return [float(tree[1])]
    if tree[0] == "x":
        return []
    return [v for child in tree[2] for v in _constants(child)]


def _render(tree: Tree, counter: list[int], used: set[str]) -> str:
    if tree[0] == "x":
        return f"_x[{int(tree[1])}]"
    if tree[0] == "c":
        counter[0] += 1
        return f"_th[{counter[0] - 1}]"
    used.add(tree[1])
    return "(" + PRIMITIVES[tree[1]].py.format(*(_render(c, counter, used)
                                                 for c in tree[2])) + ")"


class _PortableNumpy:
    """``np`` for the rendered export templates: numpy, but its exp, log, log10, power, sin,
    cos and tanh are :mod:`gepwb.portable`'s (the engine's own, the same bits on every CPU;
    numpy picks its loops per CPU)."""

    exp, log, log10 = staticmethod(pm.exp), staticmethod(pm.log), staticmethod(pm.log10)
    power, sin, cos = staticmethod(pm.power), staticmethod(pm.sin), staticmethod(pm.cos)
    tanh = staticmethod(pm.tanh)

    def __getattr__(self, name: str) -> Any:
        return getattr(np, name)


def compile_formula(formula: Formula) -> CompiledFormula:
    """numpy source of ``formula`` with every constant, the intercept and the slope read from
    ``theta`` (so one call serves a batch of parameter vectors), in the evaluator's order, its
    elementary functions :mod:`gepwb.portable`'s (:class:`_PortableNumpy`)."""
    counter, used = [0], set()
    genes = [_render(g, counter, used) for g in formula.genes]
    op = " + " if formula.linker == "add" else " * "
    linked = genes[0]
    for g in genes[1:]:
        linked = f"({linked}{op}{g})"
    n = counter[0]
    src = f"def _f(_th, *_x):\n    return _th[{n}] + _th[{n + 1}] * ({linked})\n"
    ns: dict[str, object] = {"np": _PortableNumpy(), "EPS": EPS}
    for name in sorted(used):
        if PRIMITIVES[name].py_helper:
            exec(PRIMITIVES[name].py_helper, ns)  # noqa: S102 - our own records' helper source
    exec(compile(src, "<gepwb narx formula>", "exec"), ns)  # noqa: S102
    theta = np.array([v for g in formula.genes for v in _constants(g)]
                     + [formula.intercept, formula.slope], dtype=float)
    return CompiledFormula(ns["_f"], theta, src)  # type: ignore[arg-type]


def with_theta(formula: Formula, theta: np.ndarray) -> Formula:
    """The formula with its constants, intercept and slope replaced by ``theta``."""
    it = iter(float(v) for v in theta[:-2])

    def rebuild(t: Tree) -> Tree:
        if t[0] == "c":
            return ("c", next(it))
        if t[0] == "x":
            return t
        return ("f", t[1], tuple(rebuild(c) for c in t[2]))

    genes = tuple(rebuild(g) for g in formula.genes)
    return Formula(genes, formula.linker, formula.feature_names, float(theta[-2]),
                   float(theta[-1]))


def free_run_batch(fn: BatchMap, thetas: np.ndarray, U: np.ndarray, y_init: np.ndarray,
                   lags: Lags, bound: float, window: int = 0) -> np.ndarray:
    """Free runs of B parameter vectors (rows of ``thetas``), shape (B, samples); the first
    ``max_lag`` samples are ``y_init``, a diverged member NaN from where it left ``bound``.
    ``window`` k > 0: multiple shooting instead, every window of k samples from ``max_lag`` on
    started from the measured outputs (``y_init`` then holds the whole measured record)."""
    thetas = np.atleast_2d(thetas)
    B, m, na = thetas.shape[0], lags.max_lag, int(lags.na)
    u_part = dynamic.input_regressors(U, lags)
    ys = np.full((B, u_part.shape[0] + m), np.nan)
    measured = np.asarray(y_init, dtype=float)
    ys[:, :m] = measured[:m]
    th = list(thetas.T)
    alive = np.ones(B, dtype=bool)
    with np.errstate(all="ignore"):
        for t in range(m, ys.shape[1]):
            t0 = m if window == 0 else m + ((t - m) // window) * window
            cols = [ys[:, t - i] if t - i >= t0 else np.full(B, measured[t - i])
                    for i in range(1, na + 1)]
            cols += [np.full(B, v) for v in u_part[t - m]]
            v = np.broadcast_to(fn(th, *cols), (B,))
            alive &= np.isfinite(v) & (np.abs(v) <= bound)
            ys[:, t] = np.where(alive, v, np.nan)
            if not alive.any():
                break
    return ys


def k_step_batch(fn: BatchMap, thetas: np.ndarray, U: np.ndarray, y: np.ndarray, lags: Lags,
                 k: int) -> np.ndarray:
    """y(t | t-k) for B parameter vectors, shape (B, samples) (:func:`gepwb.dynamic.k_step`
    with every window of k samples evaluated in parallel as rows)."""
    thetas = np.atleast_2d(thetas)
    th = [c[:, None] for c in thetas.T]
    m, n, na = lags.max_lag, y.size, int(lags.na)
    u_part = dynamic.input_regressors(U, lags).T
    rows = np.arange(m, n)
    B = thetas.shape[0]
    horizons = [np.broadcast_to(y, (B, n))]
    with np.errstate(all="ignore"):
        for j in range(1, min(int(k), n) + 1):
            cols = [horizons[max(j - i, 0)][:, rows - i] for i in range(1, na + 1)]
            pred = np.array(horizons[0], dtype=float)
            pred[:, m:] = np.broadcast_to(fn(th, *cols, *u_part), (B, rows.size))
            horizons.append(pred)
    return horizons[-1]


def predictions(focus: str, fn: BatchMap, thetas: np.ndarray, U: np.ndarray, y: np.ndarray,
                lags: Lags, bound: float, k: int) -> np.ndarray:
    """The training-record predictions a focus scores: free run, k-step or one-step."""
    if focus == "simulation":
        return free_run_batch(fn, thetas, U, y, lags, bound)
    return k_step_batch(fn, thetas, U, y, lags, 1 if focus == "prediction" else k)


def errors(pred: np.ndarray, y: np.ndarray, lags: Lags, bound: float) -> np.ndarray:
    """MSE of each row of ``pred`` from ``max_lag`` on; inf where a row is non-finite or
    leaves ``bound`` (a diverged candidate)."""
    r = np.atleast_2d(pred)[:, lags.max_lag:] - y[lags.max_lag:]
    with np.errstate(all="ignore"):
        ok = np.all(np.isfinite(r), axis=1) & np.all(np.abs(pred) <= bound, axis=1)
        mse = np.mean(np.where(np.isfinite(r), r, 0.0) ** 2, axis=1)
    return np.where(ok, mse, np.inf)


def formula_error(formula: Formula, focus: str, U: np.ndarray, y: np.ndarray, lags: Lags,
                  bound: float, k: int = 10) -> float:
    """The training error of one formula under ``focus`` (inf when it diverges)."""
    c = compile_formula(formula)
    pred = predictions(focus, c.fn, c.theta[None, :], U, y, lags, bound, k)
    return float(errors(pred, y, lags, bound)[0])


def optimise_constants(formula: Formula, focus: str, U: np.ndarray, y: np.ndarray, lags: Lags,
                       bound: float, *, k: int = 10, max_iterations: int = 30
                       ) -> tuple[Formula, float]:
    """Fit the constants, intercept and slope of ``formula`` to its ``focus`` error on the
    training record (Levenberg-Marquardt, :func:`gepwb.levmar.levenberg_marquardt`, which gives
    the same bits in every process and on every CPU; Jacobian by forward differences simulated
    in one batch). Returns the better of the result and the formula as given, with its error."""
    from gepwb.levmar import levenberg_marquardt

    c = compile_formula(formula)
    m = lags.max_lag
    penalty = float(bound)

    def resid_batch(thetas: np.ndarray) -> np.ndarray:
        r = predictions(focus, c.fn, thetas, U, y, lags, bound, k)[:, m:] - y[m:]
        return np.where(np.isfinite(r), r, penalty)

    def jac(theta: np.ndarray) -> np.ndarray:
        h = 1e-7 * np.maximum(np.abs(theta), 1.0)
        batch = np.vstack([theta, theta + np.diag(h)])
        r = resid_batch(batch)
        return ((r[1:] - r[0]) / h[:, None]).T

    start = float(errors(predictions(focus, c.fn, c.theta[None, :], U, y, lags, bound, k),
                         y, lags, bound)[0])
    try:
        with np.errstate(all="ignore"):  # overflowing trials are rejected
            sol = levenberg_marquardt(lambda th: resid_batch(th[None, :])[0], jac, c.theta,
                                      max_nfev=max_iterations)
        theta = sol.x
    except (ValueError, FloatingPointError):
        return formula, start
    err = float(errors(predictions(focus, c.fn, theta[None, :], U, y, lags, bound, k),
                       y, lags, bound)[0])
    if err < start:
        return with_theta(formula, theta), err
    return formula, start


def evolve_archive(engine: GEPRegressor, phi: np.ndarray, target: np.ndarray,
                   names: list[str], every: int, size: int, evaluator_for: Any = None,
                   evaluator_from: Sequence[int | None] = (None,)
                   ) -> tuple[list[Formula], list[dict[str, Any]]]:
    """``engine``'s runs on the regressor table (seeds as
    :func:`gepwb.engine.parallel.run_seeds`, so the same seed gives the same archive), with
    the ``size`` best distinct formulas of each run's population archived every ``every``
    generations and at the end. Run i evolves on the one-step fitness, and from generation
    ``evaluator_from[i % len(evaluator_from)]`` on (None: never) on the fitness of
    ``evaluator_for(spec, config)`` (:func:`gepwb.engine.narx_kernel.simulation_evaluator`).
    Returns the archive (first-seen order) and one row per run. The runs are done one after
    the other here (``n_jobs`` is not used): the archive is collected by a per-generation
    callback in this process."""
    from gepwb.engine.algorithm import Data, run_gep
    from gepwb.engine.karva import decode
    from gepwb.engine.parallel import run_seeds

    spec = engine._spec(names)
    config = engine._config(target.size)
    data = Data(np.ascontiguousarray(phi.T), np.ascontiguousarray(target))
    archive: dict[Formula, None] = {}
    evaluator = None if evaluator_for is None else evaluator_for(spec, config)

    def keep(state: Any) -> None:
        if not (state.done or state.gen % every == 0):
            return
        pop = state.pop
        order = np.argsort(-pop.fit, kind="stable")
        taken = 0
        for i in order:
            if taken >= size or not np.isfinite(pop.fit[i]):
                break
            f = decode(spec, pop.genes[i], pop.consts[i], config.linker, pop.a[i], pop.b[i])
            if f not in archive:
                archive[f] = None
                taken += 1

    runs = []
    n_runs = int(engine.n_runs)
    for i, seed in enumerate(run_seeds(engine.random_state, n_runs)):
        cfg = config  # one checkpoint file per run, named as run_many names them
        if config.checkpoint and n_runs > 1:
            cfg = replace(config, checkpoint=f"{config.checkpoint}.run{i}")
        switch = evaluator_from[i % len(evaluator_from)]
        res = run_gep(spec, cfg, data, seed, on_generation=engine.on_generation,
                      run_index=i, callbacks=[keep],
                      evaluator=None if switch is None else evaluator,
                      evaluator_from=0 if switch is None else int(switch))
        archive.setdefault(decode(spec, res.genes, res.consts, config.linker, res.intercept,
                                  res.slope), None)
        runs.append({"run": i, "loss": res.loss, "fitness": res.fitness,
                     "generations": res.generations, "n_evaluations": res.n_evaluations})
    return list(archive), runs


#: the orders GEP-NARX's order selection tries: na, nb in 1..3, delay nk 0 or 1
ORDER_GRID = tuple({"na": na, "nb": nb, "nk": nk}
                   for nk in (1, 0) for na in (1, 2, 3) for nb in (1, 2, 3))


def _poly_features(phi: np.ndarray) -> np.ndarray:
    """1, every regressor and every product of two (degree-2 polynomial NARX terms)."""
    phi = np.atleast_2d(phi)
    n = phi.shape[1]
    cols = [np.ones(phi.shape[0]), *phi.T]
    cols += [phi[:, i] * phi[:, j] for i in range(n) for j in range(i, n)]
    return np.column_stack(cols)


def surrogate_error(U: np.ndarray, y: np.ndarray, lags: Lags, cut: int) -> float:
    """Free-run MSE on ``y[cut:]`` of a degree-2 polynomial NARX with ``lags``, fitted by
    least squares (one step) on ``y[:cut]``; inf when it diverges or cannot be fitted."""
    try:
        U_fit, y_fit = dynamic.check_record(U[:cut], y[:cut], lags)
        U_tail, y_tail = dynamic.check_record(U[cut:], y[cut:], lags)
    except Exception:  # noqa: BLE001 - a record too short for these orders: not a candidate
        return float("inf")
    phi, target = dynamic.regressors(U_fit, y_fit, lags)
    mu, sd = phi.mean(axis=0), phi.std(axis=0) + 1e-12
    theta = lstsq(_poly_features((phi - mu) / sd), target)
    bound = dynamic.divergence_bound(y_fit)
    ys, at = dynamic.free_run(lambda row: float(matmul(_poly_features((row - mu) / sd), theta)[0]),
                              U_tail, y_tail, lags, bound=bound)
    if at is not None:
        return float("inf")
    m = lags.max_lag
    return float(np.mean((ys[m:] - y_tail[m:]) ** 2))


def select_orders(U: np.ndarray, y: np.ndarray, holdout: float = 0.25,
                  grid: tuple[dict[str, int], ...] = ORDER_GRID) -> tuple[dict[str, int],
                                                                        list[dict]]:
    """The grid entry whose degree-2 polynomial NARX surrogate, fitted on the training record
    less its last ``holdout`` share, simulates that tail best (the training record only).
    A cheap stand-in for fitting GEP once per entry; ties go to the earlier (smaller) entry."""
    U = dynamic.as_inputs(U)
    y = np.asarray(y, dtype=float).ravel()
    cut = int(round(y.size * (1.0 - holdout)))
    rows = [{**g, "tail_free_run_MSE": surrogate_error(
        U, y, Lags(g["na"], g["nb"], g["nk"], U.shape[1]), cut)} for g in grid]
    best = min(range(len(rows)), key=lambda i: (rows[i]["tail_free_run_MSE"], i))
    return dict(grid[best]), rows


def select_per_input(U: np.ndarray, y: np.ndarray, holdout: float, chosen: dict[str, Any],
                     free: list[str]) -> tuple[dict[str, Any], list[dict]]:
    """Each input's own ``nb`` and ``nk`` (those in ``free``), one input after the other, from
    nb in 1..3 and nk in 0, 1 with the other inputs held at their current values, by the
    surrogate's free-run error on the tail (:func:`select_orders`). Returns the orders (per
    input tuples) and the rows tried."""
    U = dynamic.as_inputs(U)
    y = np.asarray(y, dtype=float).ravel()
    n = U.shape[1]
    cut = int(round(y.size * (1.0 - holdout)))
    best = {"na": chosen["na"], **{k: list(_per(chosen[k], n)) for k in ("nb", "nk")}}

    def error(o: dict[str, Any]) -> float:
        return surrogate_error(U, y, Lags(o["na"], tuple(o["nb"]), tuple(o["nk"]), n), cut)

    best_err, rows = error(best), []
    for i in range(n):
        for nb in ((1, 2, 3) if "nb" in free else (best["nb"][i],)):
            for nk in ((1, 0) if "nk" in free else (best["nk"][i],)):
                trial = {"na": best["na"], "nb": list(best["nb"]), "nk": list(best["nk"])}
                trial["nb"][i], trial["nk"][i] = nb, nk
                err = error(trial)
                rows.append({"na": trial["na"], "nb": tuple(trial["nb"]),
                             "nk": tuple(trial["nk"]), "tail_free_run_MSE": err})
                if err < best_err:
                    best, best_err = trial, err
    return {"na": best["na"], "nb": tuple(best["nb"]), "nk": tuple(best["nk"])}, rows


def _per(value: Any, n: int) -> tuple[int, ...]:
    return tuple(int(v) for v in value) if np.ndim(value) else (int(value),) * n
