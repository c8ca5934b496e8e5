"""Multigene linking: the genes weighted by least squares, ``a + w_1 g_1 + ... + w_G g_G``.

Ferreira's linking functions join the genes of a chromosome by a fixed ``+`` or ``*``; with
linear scaling (Keijzer 2003) the linked output gets one intercept and one slope. Multigene
regression (Searson, Leahy and Willis 2010, GPTIPS; the thesis's GEP formulas, Eq. 8.1, are
sums of such terms too) gives every gene its own weight, fitted by ordinary least squares to
the target for every chromosome evaluated: the genes become an evolved basis and the weights
its linear coefficients. On smooth engine maps this is what makes short genes enough (README,
"How the defaults were chosen").

The linker is called ``"weighted"``. A population's scores then carry the intercept ``a`` (P,)
and the weights ``W`` (P, G) where the other linkers carry ``a`` and ``b`` (P,). Everything here
is numpy on the gene outputs of :func:`gepwb.engine.evaluate.unique_gene_outputs`, whose bits
are the same with and without numba, so a run's result is the same on both evaluators:

- :func:`fit_weights`: the least-squares ``a, W`` of each chromosome: the genes centred and
  divided by their norms, sums taken strictly left to right (:func:`gepwb.engine.fitness.
  seq_sum`, never a threaded BLAS dot product); genes whose outputs are equal (or exactly
  collinear) merged into one regressor whose weight they share equally, then the normal
  equations solved by a Cholesky in gene order with a rank rule (:data:`RANK_TOL`), our own
  loop (LAPACK's kernels round differently on different CPUs): a gene that the genes before it
  already span, or whose output does not vary, gets weight 0;
- :func:`combine`: ``a + (((w_1 g_1) + w_2 g_2) + ...)``, the order in which the decoded formula
  (:func:`fold`) evaluates, so the formula reproduces the engine's prediction to the bit;
- :func:`weighted_bounds`: the output interval over a box from the genes' intervals.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gepwb import portable as pm
from gepwb.engine.evaluate import unique_gene_outputs
from gepwb.engine.fitness import FitnessSpec, losses, selection_fitness, seq_sum
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.jit import HAVE_NUMBA

WEIGHTED = "weighted"
#: a gene whose unit column lies within this squared distance of the span of the genes before
#: it is dropped (weight 0): the rank rule of the Cholesky solve (:func:`gepwb.portable.
#: gram_solve_rank`)
RANK_TOL = 1e-10
#: two genes whose unit columns have a correlation of at least 1 - COLLINEAR in magnitude are
#: one regressor: they are solved for once and share its weight equally
COLLINEAR = 1e-12
#: a gene whose centred norm is below this share of the largest gets weight 0
FLAT = 1e-9


def fit_weights(parts: np.ndarray, y: np.ndarray, compiled: bool = True, threads: int = 1
                ) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares intercept (P,) and weights (P, G) of ``y ~ a + sum_g w_g parts_g``.

    ``compiled`` takes the sums in numba (the same operations in the same order as the numpy
    lines, so the same bits; a test holds them equal), on ``threads`` threads when above 1
    (individuals shared out; each sum still runs over one individual's rows in order).
    A chromosome with a non-finite gene output gets ``a = 0`` and every weight 1 (its
    prediction stays non-finite, so it scores as NaN outputs do).
    """
    P, G, n = parts.shape
    uout = np.ascontiguousarray(parts.reshape(P * G, n), dtype=float)
    index = np.arange(P * G, dtype=np.int64).reshape(P, G)
    return fit_indexed(uout, index, y, compiled, threads)


def fit_indexed(uout: np.ndarray, index: np.ndarray, y: np.ndarray, compiled: bool = True,
                threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fit_weights` of the chromosomes whose gene g is row ``index[i, g]`` of the
    distinct gene outputs ``uout`` (what :func:`gepwb.engine.evaluate.unique_gene_outputs`
    returns), without building the (P, G, rows) array."""
    P, G = index.shape
    n = uout.shape[1]
    ym = float(seq_sum(y)) / n
    yc = np.ascontiguousarray(y - ym, dtype=float)
    kernel = _Kernel(threads) if compiled and HAVE_NUMBA else None
    with np.errstate(all="ignore"):
        if kernel is not None:
            finite, fm, norm2 = kernel.moments(uout, index)
        else:
            parts = uout[index]
            finite = np.all(np.isfinite(parts), axis=(1, 2))
            f = np.where(finite[:, None, None], parts, 0.0)
            fm = seq_sum(f) / n  # (P, G)
            fc = f - fm[..., None]
            norm2 = seq_sum(fc * fc)  # (P, G)
        big = np.max(norm2, axis=1, keepdims=True)
        live = finite[:, None] & np.isfinite(norm2) & (norm2 > 1e-300) & (norm2 > FLAT**2 * big)
        scale = np.where(live, np.sqrt(np.where(live, norm2, 1.0)), 1.0)
        if kernel is not None:
            gram, rhs = kernel.normal_equations(uout, index, fm, scale, live, yc)
        else:
            u = np.where(live[..., None], fc / scale[..., None], 0.0)  # unit columns
            gram = np.empty((P, G, G))
            step = max(1, 4_000_000 // max(G * G * n, 1))  # a bounded (step, G, G, n) block
            for i0 in range(0, P, step):
                ui = u[i0:i0 + step]
                gram[i0:i0 + step] = seq_sum(ui[:, :, None, :] * ui[:, None, :, :])
            rhs = seq_sum(u * yc)  # (P, G)
    ok = np.all(np.isfinite(gram), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=1)
    gram[~ok] = np.eye(G)
    rhs[~ok] = 0.0
    v = _solve_merged(gram, np.where(live, rhs, 0.0), live & ok[:, None])
    w = np.where(live, v / scale, 0.0)
    with np.errstate(all="ignore"):
        a = ym - seq_sum(w * fm)
    good = finite & ok & np.all(np.isfinite(w), axis=1) & np.isfinite(a)
    return np.where(good, a, 0.0), np.where(good[:, None], w, 1.0)


def _collinear_leaders(gram: np.ndarray, live: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each gene, the first live gene whose unit column is collinear with its own (itself
    when none is; (P, G) indices) and the sign of that correlation (P, G)."""
    P, G = live.shape
    lead = np.tile(np.arange(G), (P, 1))
    diag = np.sqrt(np.abs(np.diagonal(gram, axis1=1, axis2=2)))
    with np.errstate(all="ignore"):
        corr = np.abs(gram) >= (1.0 - COLLINEAR) * (diag[:, :, None] * diag[:, None, :])
    rows = np.arange(P)
    for j in range(1, G):
        for i in range(j):
            hit = corr[:, i, j] & live[:, i] & live[:, j] & (lead[:, i] == i) & (lead[:, j] == j)
            lead[hit, j] = i
    sign = np.where(gram[rows[:, None], lead, np.arange(G)[None, :]] < 0.0, -1.0, 1.0)
    return lead, sign


def _solve_merged(gram: np.ndarray, rhs: np.ndarray, live: np.ndarray) -> np.ndarray:
    """The unit-column weights (P, G): collinear genes merged into their first (leader), the
    leaders solved by :func:`gepwb.portable.gram_solve_rank`, each leader's weight shared
    equally among its group (with the sign of each member's correlation)."""
    P, G = live.shape
    lead, sign = _collinear_leaders(gram, live)
    leader = lead == np.arange(G)[None, :]
    v, _ = pm.gram_solve_rank(gram, rhs, live & leader, RANK_TOL)
    rows = np.arange(P)[:, None]
    count = np.zeros((P, G))
    np.add.at(count, (np.broadcast_to(rows, (P, G)), lead), live.astype(float))
    share = np.where(live, count[rows, lead], 1.0)
    return np.where(live, sign * v[rows, lead] / share, 0.0)


#: the compiled loops' scratch, per calling thread, use and shape (kept between generations)
_SCRATCH: dict[tuple[int, ...], tuple[np.ndarray, ...]] = {}


def _kept(key: tuple[int, ...], make: Callable[[], tuple[np.ndarray, ...]]
          ) -> tuple[np.ndarray, ...]:
    """The scratch arrays kept under ``(calling thread, *key)``, made by ``make`` the first
    time (a few shapes at most are kept)."""
    key = (threading.get_ident(), *key)
    kept = _SCRATCH.get(key)
    if kept is None:
        if len(_SCRATCH) > 8:
            _SCRATCH.clear()
        kept = _SCRATCH[key] = make()
    return kept


class _Kernel:
    """The compiled loops of :func:`fit_indexed` and :func:`predict_indexed`: serial, or on
    ``threads`` of numba's threads where its parallel kernels may run
    (``kernel_numba._parallel_ok``), individuals shared out in fixed chunks."""

    def __init__(self, threads: int) -> None:
        from gepwb.engine import kernel_numba

        self.module = kernel_numba.build()[0]
        self.n = threads if threads > 1 and kernel_numba._parallel_ok() else 1
        self.threads = kernel_numba._numba_threads
        self.edges = kernel_numba._edges

    def moments(self, uout: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, ...]:
        P, G = index.shape
        finite, fm, norm2 = np.empty(P, dtype=np.bool_), np.empty((P, G)), np.empty((P, G))
        if self.n == 1:
            self.module._weighted_moments_serial(uout, index, finite, fm, norm2)
        else:
            with self.threads(self.n):
                self.module._weighted_moments(uout, index, self.edges(P, self.n), finite, fm,
                                              norm2)
        return finite, fm, norm2

    def normal_equations(self, uout: np.ndarray, index: np.ndarray, fm: np.ndarray,
                         scale: np.ndarray, live: np.ndarray, yc: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
        P, G = index.shape
        gram, rhs = np.empty((P, G, G)), np.empty((P, G))
        if self.n == 1:
            self.module._weighted_normal_serial(uout, index, fm, scale, live, yc, gram, rhs)
        else:
            block = self.module.NORMAL_BLOCK
            # padded, so that no two threads' blocks or accumulators share a cache line
            scratch = _kept((0, self.n, G), lambda: (np.empty((self.n, G + 9, block)),
                                                     np.empty((self.n, G + 8, G + 1))))
            with self.threads(self.n):
                self.module._weighted_normal(uout, index, self.edges(P, self.n), fm, scale,
                                             live, yc, gram, rhs, *scratch)
        return gram, rhs

    def scores(self, uout: np.ndarray, index: np.ndarray, a: np.ndarray, w: np.ndarray,
               y: np.ndarray, kind: int, fz: FitnessSpec) -> tuple[np.ndarray, np.ndarray]:
        """(fitness, loss) of the weighted predictions, predicted and scored in one pass per
        individual (the numpy ``losses`` and ``selection_fitness``, to the bit)."""
        P = index.shape[0]
        n = uout.shape[1]
        (out,) = _kept((1, P, n), lambda: (np.empty((P, n)),))  # the predictions
        fit, loss, spare = np.empty(P), np.empty(P), np.empty((2, P))
        args = (kind, float(fz.selection_range), float(fz.precision), out, fit, loss, spare)
        if self.n == 1:
            self.module._weighted_score_range(uout, index, 0, P, a, w, y, *args)
        else:
            with self.threads(self.n):
                self.module._weighted_scores(uout, index, self.edges(P, self.n), a, w, y,
                                             *args)
        return fit, loss

    def predict(self, uout: np.ndarray, index: np.ndarray, a: np.ndarray,
                w: np.ndarray) -> np.ndarray:
        P = index.shape[0]
        out = np.empty((P, uout.shape[1]))
        if self.n == 1:
            self.module._weighted_predict_serial(uout, index, a, w, out)
        else:
            with self.threads(self.n):
                self.module._weighted_predict(uout, index, self.edges(P, self.n), a, w, out)
        return out


def predict_indexed(uout: np.ndarray, index: np.ndarray, a: np.ndarray, w: np.ndarray,
                    compiled: bool = True, threads: int = 1) -> np.ndarray:
    """:func:`combine` from the distinct gene outputs and the (P, G) index (the same bits)."""
    if compiled and HAVE_NUMBA:
        return _Kernel(threads).predict(uout, index, np.ascontiguousarray(a, dtype=float),
                                        np.ascontiguousarray(w, dtype=float))
    return combine(uout[index], a, w)


def combine(parts: np.ndarray, a: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Predictions (P, rows): ``a + (((w_1 g_1) + w_2 g_2) + ...)`` (the decoded order). A
    gene of weight 0 adds nothing, even where its output is not finite: :func:`fold` drops
    it from the formula, so it must not make the prediction NaN either."""
    with np.errstate(all="ignore"):
        out = np.where(w[:, 0, None] != 0.0, w[:, 0, None] * parts[:, 0], 0.0)
        for g in range(1, parts.shape[1]):
            out = out + np.where(w[:, g, None] != 0.0, w[:, g, None] * parts[:, g], 0.0)
        return a[:, None] + out


def score_indexed(fz: FitnessSpec, uout: np.ndarray, index: np.ndarray, y: np.ndarray,
                  compiled: bool = True, threads: int = 1
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(fitness, loss, intercept, weights) of chromosomes from the distinct gene outputs
    ``uout`` and the (P, G) index of each chromosome's genes among them."""
    a, w = fit_indexed(uout, index, y, compiled, threads)
    kind = _compiled_measure(fz) if compiled and HAVE_NUMBA else None
    if kind is not None:  # the predictions scored where they are made, on the same threads
        fit, loss = _Kernel(threads).scores(uout, index, a, w,
                                            np.ascontiguousarray(y, dtype=float), kind, fz)
        return fit, loss, a, w
    loss = losses(fz, predict_indexed(uout, index, a, w, compiled, threads), y)
    return selection_fitness(fz, loss, y.size), loss, a, w


def _compiled_measure(fz: FitnessSpec) -> int | None:
    """The compiled kernels' index of the fitness measure (None: not compiled)."""
    from gepwb.engine import kernel_numba

    return kernel_numba.build()[2].get(fz.name)


def evaluator(spec: GenomeSpec, fz: FitnessSpec, XT: np.ndarray, y: np.ndarray,
              backend: str = "auto", threads: int = 0) -> Callable[..., tuple]:
    """evaluate(genes, consts) -> (fitness, loss, intercept, weights) on ``(XT, y)``; with
    numba, on :func:`gepwb.engine.evaluate.row_threads` threads (``threads``: 0 automatic),
    which never changes the bits."""
    from gepwb.engine.evaluate import row_threads

    n = row_threads(XT.shape[1], threads)
    compiled = backend == "numba"
    kept = threading.local()  # the gene outputs' scratch, per calling thread

    def scratch(size: int) -> np.ndarray | None:
        if not compiled:
            return None
        buf = getattr(kept, "buf", None)
        if buf is None or buf.shape[0] < size:
            buf = kept.buf = np.empty((size, XT.shape[1]))
        return buf

    def evaluate(genes: np.ndarray, consts: np.ndarray) -> tuple:
        uout, index = unique_gene_outputs(spec, genes, consts, XT, backend, n,
                                          scratch(genes.shape[0] * genes.shape[1]))
        return score_indexed(fz, np.ascontiguousarray(uout), np.ascontiguousarray(index),
                             y, compiled, n)

    return evaluate


def scaled_outputs(spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, XT: np.ndarray,
                   linker: str, a: np.ndarray, b: np.ndarray, backend: str = "auto"
                   ) -> np.ndarray:
    """Final predictions (P, rows) of chromosomes with their scores' ``a`` and ``b``: the
    weighted sum for the weighted linker, ``a + b * link(genes)`` for the others."""
    from gepwb.engine.evaluate import population_outputs

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if linker == WEIGHTED:
        uout, index = unique_gene_outputs(spec, genes, consts, XT, backend)
        return predict_indexed(np.ascontiguousarray(uout),
                               np.ascontiguousarray(index, dtype=np.int64), a, b)
    out = population_outputs(spec, genes, consts, XT, linker, backend)
    with np.errstate(all="ignore"):
        return a[:, None] + b[:, None] * out


def weighted_bounds(spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray,
                    lo: Sequence[float], hi: Sequence[float], a: np.ndarray, w: np.ndarray,
                    cache: dict[bytes, tuple[float, float]] | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Output intervals (P,), (P,) over the box ``[lo, hi]`` of weighted chromosomes: each
    gene's interval (:func:`gepwb.engine.interval_pass.gene_intervals`) times its weight,
    summed in :func:`combine`'s order. A gene of weight 0 is left out (as :func:`fold` drops
    it), so an unbounded gene that the fit switched off does not make the formula unbounded."""
    from gepwb.engine.interval_pass import apply_interval, gene_intervals

    glo, ghi = gene_intervals(spec, genes, consts, lo, hi, cache)
    P, G = glo.shape
    w = np.asarray(w, dtype=float).reshape(P, G)
    olo, ohi = np.zeros(P), np.zeros(P)
    with np.errstate(all="ignore"):
        for g in range(G):
            on = w[:, g] != 0.0
            tlo, thi = apply_interval("mul", [(w[:, g], w[:, g]), (glo[:, g], ghi[:, g])])
            slo, shi = apply_interval("add", [(olo, ohi), (tlo, thi)])
            olo, ohi = np.where(on, slo, olo), np.where(on, shi, ohi)
        a = np.broadcast_to(np.asarray(a, dtype=float), (P,))
        return apply_interval("add", [(a, a), (olo, ohi)])


def fold(trees: Sequence[Any], intercept: float, weights: np.ndarray) -> tuple[tuple, float]:
    """The gene trees of a weighted chromosome with their weights folded in: ``w_g * tree_g``
    for every gene of non-zero weight (in order), and the intercept. With no such gene, one
    constant tree 0."""
    out = tuple(("f", "mul", (("c", float(w)), t))
                for t, w in zip(trees, np.asarray(weights, dtype=float).ravel(), strict=True)
                if w != 0.0)
    return (out if out else (("c", 0.0),)), float(intercept)


def complexity(orf_lengths: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Nodes of weighted chromosomes' folded formulas (:func:`fold`), (P, G) -> (P,): each
    gene of non-zero weight counts its ORF plus its weight and product nodes, and the sum
    its ``k - 1`` linking nodes; a chromosome with every weight 0 is one node."""
    on = np.asarray(weights).reshape(np.shape(orf_lengths)) != 0.0
    k = on.sum(axis=1)
    nodes = np.where(on, np.asarray(orf_lengths, dtype=np.int64) + 2, 0).sum(axis=1)
    return np.where(k > 0, nodes + k - 1, 1)
