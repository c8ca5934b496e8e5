"""Levenberg-Marquardt on the numerical constants of GEP chromosomes (Lamarckian).

GEP-RNC (Ferreira 2006) evolves constants only through mutation of the Dc arrays; peers such
as Operon optimise them by Levenberg-Marquardt instead. Here the parameters of one chromosome
are the entries of its constant arrays that its *expressed* genes actually read (the ``?``
leaves of the ORFs, through the Dc domain; two leaves pointing at one entry share it). They are
fitted by Levenberg-Marquardt (:func:`gepwb.levmar.levenberg_marquardt`, which repeats to the bit
in any process; scipy's MINPACK does not, see :mod:`gepwb.levmar`) to the residuals
``a + b f(x; c) - y``, where with linear scaling on (Keijzer 2003) ``a, b`` are refitted by
least squares for every trial ``c`` (variable projection), and ``a = 0, b = 1`` otherwise;
for the weighted linker (:mod:`gepwb.engine.multigene`) the intercept and every gene's weight
are refitted so for every trial.
The optimised values are written back into the chromosome's constant arrays (Lamarckian
learning: offspring inherit them).

Residuals come from the engine's own evaluator (:func:`gepwb.engine.evaluate.
individual_outputs` and ``population_outputs``, compiled when numba is present). The Jacobian
is by forward differences, but all of its columns are evaluated in one population call: the
perturbed chromosomes differ in one constant each, so the evaluator's de-duplication
re-evaluates only the genes that read it. Every chromosome evaluated (residual or Jacobian
column) counts as one evaluation.

LM needs at least as many residuals as parameters; a chromosome with more parameters than rows
(plus 2 with scaling) is left unchanged and reported as skipped.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gepwb.engine.evaluate import (
    expressed_lengths,
    individual_outputs,
    population_outputs,
    resolve_backend,
    row_threads,
    unique_gene_outputs,
)
from gepwb.engine.fitness import seq_sum
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.multigene import WEIGHTED, fit_indexed, predict_indexed
from gepwb.levmar import levenberg_marquardt


@dataclass(frozen=True)
class ConstantOptConfig:
    """Budget of constant optimisation.

    ``n_best``: how many of the best chromosomes of a generation are optimised; ``every``: every
    how many generations; ``max_iterations``: LM iterations per chromosome (each costs about
    ``1 + n_parameters`` evaluations); ``linear_scaling``: refit ``a + b f`` per trial.
    """

    n_best: int = 5
    every: int = 1
    max_iterations: int = 10
    linear_scaling: bool = True

    def __post_init__(self) -> None:
        if self.n_best < 0 or self.every < 1 or self.max_iterations < 1:
            raise ValueError("constant optimisation needs n_best >= 0, every >= 1 and "
                             "max_iterations >= 1")


@dataclass(frozen=True)
class OptResult:
    """What one LM run did: the new constants, losses before and after, evaluations spent."""

    consts: np.ndarray
    rmse_before: float
    rmse_after: float
    intercept: float
    slope: float | np.ndarray  # (G,) weights for the weighted linker
    n_parameters: int
    n_evaluations: int
    skipped: str = ""


def used_constants(spec: GenomeSpec, genes: np.ndarray) -> list[tuple[int, int]]:
    """The (gene, constant index) pairs a chromosome's expressed ``?`` leaves read, in order.

    ``genes`` is one chromosome (G, L). Each pair appears once even when several leaves read it.
    """
    if not spec.uses_constants:
        return []
    coding = genes[:, : spec.coding_length]
    length = expressed_lengths(spec, coding)
    pairs: list[tuple[int, int]] = []
    seen: set[tuple[int, int]] = set()
    for g in range(spec.n_genes):
        n_q = int(np.sum(coding[g, : length[g]] == spec.const_symbol))
        for r in range(n_q):
            key = (g, int(genes[g, spec.coding_length + r]))
            if key not in seen:
                seen.add(key)
                pairs.append(key)
    return pairs


class _Problem:
    """Residuals of one chromosome as a function of its used constants, counting evaluations."""

    def __init__(self, spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray,
                 XT: np.ndarray, y: np.ndarray, linker: str, scaling: bool, backend: str,
                 pairs: list[tuple[int, int]], threads: int = 1) -> None:
        self.spec, self.genes, self.consts = spec, genes, consts
        self.XT, self.y, self.linker, self.scaling, self.backend = XT, y, linker, scaling, backend
        self.g = np.array([p[0] for p in pairs], dtype=np.int64)
        self.k = np.array([p[1] for p in pairs], dtype=np.int64)
        self.n_evaluations = 0
        self.threads = threads  # the weighted linker's row threads (the same bits for any)
        self.weighted = linker == WEIGHTED
        self.kernel = None  # the compiled residuals, when the backend is numba
        if resolve_backend(backend, spec) == "numba" and not self.weighted:
            from gepwb.engine import kernel_numba as kernel

            self.kernel = kernel
        self.y_mean = float(seq_sum(y)) / y.size  # sequential sums
        self.y_c = y - self.y_mean

    def with_params(self, theta: np.ndarray) -> np.ndarray:
        """Constant arrays (m, G, C) for parameter vectors ``theta`` (m, n)."""
        c = np.repeat(self.consts[None], theta.shape[0], axis=0)
        c[:, self.g, self.k] = theta
        return c

    def _residuals(self, out: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = out.shape[0]
        self.n_evaluations += m
        if self.kernel is not None:  # the same sums in the same order, without numpy's cost
            return self.kernel.scaled_residuals(out, self.y, self.y_mean, self.y_c,
                                                self.scaling)
        if self.scaling:
            a, b = _scale(out, self.y, self.y_mean, self.y_c)
        else:
            a, b = np.zeros(m), np.ones(m)
        with np.errstate(all="ignore"):
            r = a[:, None] + b[:, None] * out - self.y
        return np.where(np.isfinite(r), r, 1e150), a, b  # LM must see finite numbers

    def _weighted(self, genes: np.ndarray, consts: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals and (intercept, weights) of the weighted linker: the weights refitted
        by least squares for every trial (variable projection, as the scaling above)."""
        uout, index = unique_gene_outputs(self.spec, genes, consts, self.XT, self.backend,
                                          self.threads)
        uout, index = np.ascontiguousarray(uout), np.ascontiguousarray(index, dtype=np.int64)
        self.n_evaluations += index.shape[0]
        a, w = fit_indexed(uout, index, self.y, threads=self.threads)
        r = predict_indexed(uout, index, a, w, threads=self.threads)
        with np.errstate(all="ignore"):
            r -= self.y  # in place: on a million rows each (trials, rows) copy is tens of MB
        r[~np.isfinite(r)] = 1e150
        return r, a, w

    def residuals_many(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals (m, rows) and scaling (a, b) for parameter vectors (m, n)."""
        genes = np.broadcast_to(self.genes, (theta.shape[0], *self.genes.shape))
        if self.weighted:
            return self._weighted(np.ascontiguousarray(genes), self.with_params(theta))
        out = population_outputs(self.spec, np.ascontiguousarray(genes), self.with_params(theta),
                                 self.XT, self.linker, self.backend)
        return self._residuals(out)

    def fun(self, theta: np.ndarray) -> np.ndarray:
        if self.weighted:
            return self.residuals_many(theta[None])[0][0]
        c = self.consts.copy()
        c[self.g, self.k] = theta
        out = individual_outputs(self.spec, self.genes, c, self.XT, self.linker, self.backend)
        return self._residuals(out[None])[0][0]

    def jac(self, theta: np.ndarray) -> np.ndarray:
        n = theta.size
        h = 1.4901161193847656e-08 * np.maximum(1.0, np.abs(theta))  # sqrt(machine eps)
        trial = np.repeat(theta[None], n + 1, axis=0)
        trial[1 + np.arange(n), np.arange(n)] += h
        r, _, _ = self.residuals_many(trial)
        return ((r[1:] - r[0]) / h[:, None]).T


def _scale(out: np.ndarray, y: np.ndarray, y_mean: float,
           y_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares a, b of y ~ a + b f per row of ``out`` (the LM's inner problem; the
    engine re-scores the result with its own scaling)."""
    with np.errstate(all="ignore"):
        fm = seq_sum(out) / out.shape[1]
        fc = out - fm[:, None]
        # sequential sums, not BLAS: a threaded dot product need not give the same bits twice
        var = seq_sum(fc * fc)
        ok = np.isfinite(var) & (var > 1e-300)
        b = np.where(ok, seq_sum(fc * y_c[None, :]) / np.where(ok, var, 1.0), 0.0)
        a = np.where(np.isfinite(fm), y_mean - b * fm, 0.0)
    return a, b


def _slope(b: np.ndarray) -> float | np.ndarray:
    """The first trial's slope, or its weights for the weighted linker."""
    return b[0].copy() if b.ndim > 1 else float(b[0])


def _rmse(r: np.ndarray) -> float:
    return float(np.sqrt(seq_sum(r * r) / r.size))


def optimise_constants(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, XT: np.ndarray, y: np.ndarray,
    linker: str = "add", max_iterations: int = 10, linear_scaling: bool = True,
    backend: str = "auto", threads: int = 1,
) -> OptResult:
    """LM on one chromosome's used constants (genes (G, L), consts (G, C), XT (features, rows)).

    Returns the new constant arrays (a copy; unchanged if LM did not improve the RMSE or the
    problem was skipped), the RMSE before and after, the scaling and the evaluations spent.
    """
    consts = np.array(consts, dtype=float, copy=True).reshape(spec.n_genes, spec.n_constants)
    y = np.asarray(y, dtype=float)
    pairs = used_constants(spec, genes)
    prob = _Problem(spec, genes, consts, XT, y, linker, linear_scaling, backend, pairs,
                    threads)
    n = len(pairs)
    theta0 = consts[prob.g, prob.k] if n else np.zeros(0)
    r0, a0, b0 = prob.residuals_many(theta0[None])
    before = _rmse(r0[0])
    base = dict(rmse_before=before, n_parameters=n)
    need = n + (spec.n_genes + 1 if linker == WEIGHTED else 2 if linear_scaling else 0)
    if n == 0 or y.size < need:
        why = "no constants expressed" if n == 0 else f"{y.size} rows for {need} parameters"
        return OptResult(consts, rmse_after=before, intercept=float(a0[0]), slope=_slope(b0),
                         n_evaluations=prob.n_evaluations, skipped=why, **base)
    # max_nfev counts residual calls (the start and one per trial step)
    sol = levenberg_marquardt(prob.fun, prob.jac, theta0, max_nfev=max_iterations + 1,
                              xtol=1e-15, ftol=1e-15, gtol=1e-15)
    r1, a1, b1 = prob.residuals_many(sol.x[None])
    after = _rmse(r1[0])
    if not (np.all(np.isfinite(sol.x)) and after < before):
        return OptResult(consts, rmse_after=before, intercept=float(a0[0]), slope=_slope(b0),
                         n_evaluations=prob.n_evaluations, **base)
    return OptResult(prob.with_params(sol.x[None])[0], rmse_after=after,
                     intercept=float(a1[0]), slope=_slope(b1),
                     n_evaluations=prob.n_evaluations, **base)


def optimise_population(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, loss: np.ndarray,
    XT: np.ndarray, y: np.ndarray, linker: str, config: ConstantOptConfig,
    generation: int = 0, backend: str = "auto", threads: int = 1,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Optimise the ``config.n_best`` best chromosomes of a population (P, G, L), in place.

    Returns (indices optimised, their new RMSE, evaluations spent). Ties in ``loss`` go to the
    lower index, so the choice does not depend on anything but the population.
    """
    if config.n_best == 0 or generation % config.every:
        return np.zeros(0, dtype=np.int64), np.zeros(0), 0
    order = np.lexsort((np.arange(loss.size), np.where(np.isfinite(loss), loss, np.inf)))
    chosen = order[: config.n_best]
    new_rmse = np.empty(chosen.size)
    spent = 0
    for j, i in enumerate(chosen):
        res = optimise_constants(spec, genes[i], consts[i], XT, y, linker,
                                 config.max_iterations, config.linear_scaling, backend,
                                 threads)
        consts[i] = res.consts
        new_rmse[j] = res.rmse_after
        spent += res.n_evaluations
    return chosen, new_rmse, spent


class LamarckianStep:
    """A per-generation callback (``callback(state)`` of the GEP loop): LM on the constants of
    the ``config.n_best`` best individuals, every ``config.every`` generations.

    The optimised individuals are re-scored by the run's own ``evaluate`` (so fitness, loss and
    scaling stay the engine's); an individual whose loss did not improve keeps its old
    constants. Every evaluation spent (LM's and the re-scoring) is added to ``state.n_evals``;
    ``state.extra["best"]`` is refreshed, so elitism keeps an individual that LM made the best.
    """

    def __init__(self, spec: GenomeSpec, config: ConstantOptConfig, XT: np.ndarray,
                 y: np.ndarray, linker: str, evaluate: Callable[..., tuple],
                 backend: str = "auto") -> None:
        self.spec, self.config, self.linker, self.backend = spec, config, linker, backend
        self.XT = np.ascontiguousarray(XT, dtype=float)
        self.y = np.ascontiguousarray(y, dtype=float)
        self.evaluate = evaluate
        self.n_evaluations = 0
        # the weighted linker's sums on the row threads of a run in the main process (a
        # worker of --jobs shares the cores with the others: one thread there)
        in_worker = multiprocessing.parent_process() is not None
        self.threads = 1 if in_worker else row_threads(self.XT.shape[1])

    def __call__(self, state: Any) -> None:
        pop = state.pop
        old = pop.consts.copy()
        idx, _, spent = optimise_population(self.spec, pop.genes, pop.consts, pop.loss,
                                            self.XT, self.y, self.linker, self.config,
                                            state.gen, self.backend, self.threads)
        if idx.size == 0:
            return
        scores = self.evaluate(pop.genes[idx], pop.consts[idx])
        better = scores[1] < pop.loss[idx]
        keep = idx[better]
        pop.consts[idx[~better]] = old[idx[~better]]
        pop.assign(keep, tuple(s[better] for s in scores))
        spent += idx.size
        self.n_evaluations += spent
        state.n_evals += spent
        state.extra["best"] = pop.best()
