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

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gepwb import portable as pm
from gepwb.engine.evaluate import distinct_genes, gene_keys, unique_gene_outputs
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
    returns), without building the (P, G, rows) array. Compiled, from :data:`PAIR_ROWS` rows
    on, the sums are taken once per distinct gene and per distinct pair of genes
    (:func:`_fit_blocks`: the same sums, so the same bits)."""
    P, G = index.shape
    n = uout.shape[1]
    ym, yc = _centred(y)
    if compiled and HAVE_NUMBA and n >= PAIR_ROWS:
        return _fit_blocks(_Blocks(uout.shape[0], n, threads, uout=uout), index, ym, yc)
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
        live, scale = _live_scale(finite, norm2)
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
    return _solve_weights(gram, rhs, live, scale, fm, finite, ym, kernel is not None)


def _centred(y: np.ndarray) -> tuple[float, np.ndarray]:
    """The target's mean (summed in order) and the centred target."""
    ym = float(seq_sum(y)) / y.size
    return ym, np.ascontiguousarray(y - ym, dtype=float)


def _live_scale(finite: np.ndarray, norm2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which genes get a weight (finite chromosome, a centred norm that is finite, not tiny
    and not below :data:`FLAT` of the chromosome's largest) and their column scales."""
    with np.errstate(all="ignore"):
        big = np.max(norm2, axis=1, keepdims=True)
        live = finite[:, None] & np.isfinite(norm2) & (norm2 > 1e-300) & (norm2 > FLAT**2 * big)
        scale = np.where(live, np.sqrt(np.where(live, norm2, 1.0)), 1.0)
    return live, scale


def _solve_weights(gram: np.ndarray, rhs: np.ndarray, live: np.ndarray, scale: np.ndarray,
                   fm: np.ndarray, finite: np.ndarray, ym: float, compiled: bool = True
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The intercept and weights from the unit-column normal equations (the last steps of
    :func:`fit_indexed`): one compiled loop with numba (:func:`_solve_weights_loop`), else
    array operations (:func:`_solve_weights_arrays`); the same operations in the same order,
    so the same bits."""
    if compiled and HAVE_NUMBA:
        P, G = live.shape
        a, w = np.empty(P), np.empty((P, G))
        _solve_weights_compiled(np.ascontiguousarray(gram, dtype=float),
                                np.ascontiguousarray(rhs, dtype=float),
                                np.ascontiguousarray(live), np.ascontiguousarray(scale),
                                np.ascontiguousarray(fm), np.ascontiguousarray(finite),
                                float(ym), a, w)
        return a, w
    return _solve_weights_arrays(gram, rhs, live, scale, fm, finite, ym)


def _solve_weights_arrays(gram: np.ndarray, rhs: np.ndarray, live: np.ndarray,
                          scale: np.ndarray, fm: np.ndarray, finite: np.ndarray, ym: float
                          ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_solve_weights` by array operations (the numpy path)."""
    G = gram.shape[1]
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
    upper = np.triu(np.ones((G, G), dtype=np.bool_), 1)  # the pairs i < j
    pair = corr & live[:, :, None] & live[:, None, :] & upper[None]
    if not pair.any():  # the common case: no two live genes collinear, every gene its own
        return lead, np.ones((P, G))
    rows = np.arange(P)
    # the pairs (i < j) that collinear anywhere, in the order j outer, i inner
    for j, i in sorted((int(j), int(i)) for i, j in np.argwhere(pair.any(axis=0))):
        hit = pair[:, i, j] & (lead[:, i] == i) & (lead[:, j] == j)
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


def _system_of(p: int, gram: np.ndarray, rhs: np.ndarray, live: np.ndarray, gp: np.ndarray,
               rp: np.ndarray, live2: np.ndarray) -> bool:
    """Chromosome ``p``'s normal equations copied into ``gp``, ``rp`` (the identity and 0 when
    any entry is not finite: False then), its dead genes' right-hand sides 0, and ``live2``
    the genes that get a weight."""
    G = rp.size
    ok = True
    for i in range(G):
        rp[i] = rhs[p, i]
        ok = ok and math.isfinite(rp[i])
        for j in range(G):
            gp[i, j] = gram[p, i, j]
            ok = ok and math.isfinite(gp[i, j])
    if not ok:
        for i in range(G):
            rp[i] = 0.0
            for j in range(G):
                gp[i, j] = 1.0 if i == j else 0.0
    for g in range(G):
        live2[g] = live[p, g] and ok
        if not live[p, g]:
            rp[g] = 0.0
    return ok


def _leaders_of(gp: np.ndarray, live2: np.ndarray, lead: np.ndarray, diag: np.ndarray) -> None:
    """:func:`_collinear_leaders` of one system, into ``lead`` (``diag`` is scratch)."""
    G = lead.size
    for g in range(G):
        lead[g] = g
        diag[g] = math.sqrt(abs(gp[g, g]))
    for j in range(1, G):
        for i in range(j):
            if (live2[i] and live2[j] and lead[i] == i and lead[j] == j
                    and abs(gp[i, j]) >= (1.0 - COLLINEAR) * (diag[i] * diag[j])):
                lead[j] = i


_system_compiled = pm._compiled(_system_of)
_leaders_compiled = pm._compiled(_leaders_of)


def _solve_weights_loop(gram: np.ndarray, rhs: np.ndarray, live: np.ndarray,
                        scale: np.ndarray, fm: np.ndarray, finite: np.ndarray, ym: float,
                        a: np.ndarray, w: np.ndarray) -> None:
    """:func:`_solve_weights_arrays` one chromosome at a time, into ``a`` and ``w``: a bad
    system becomes the identity (:func:`_system_of`), collinear genes follow their first
    (:func:`_leaders_of`), the leaders are solved with the rank rule
    (:func:`gepwb.portable.gram_solve_rank`'s loop) and share the weight equally."""
    P, G = live.shape
    gp, rp = np.empty((G, G)), np.empty(G)
    L, z, v = np.empty((G, G)), np.empty(G), np.empty(G)
    keep, live2 = np.empty(G, dtype=np.bool_), np.empty(G, dtype=np.bool_)
    lead, sign, diag, count = (np.empty(G, dtype=np.int64), np.empty(G), np.empty(G),
                               np.empty(G))
    for p in range(P):
        ok = _system_compiled(p, gram, rhs, live, gp, rp, live2)
        _leaders_compiled(gp, live2, lead, diag)
        for g in range(G):
            sign[g] = -1.0 if gp[lead[g], g] < 0.0 else 1.0
            keep[g] = live2[g] and lead[g] == g
            v[g] = 0.0
            count[g] = 0.0
        pm._gram_solve_one(gp, rp, keep, RANK_TOL, L, z, v)
        for g in range(G):
            if live2[g]:
                count[lead[g]] += 1.0
        acc = 0.0
        good = finite[p] and ok
        for g in range(G):
            u = sign[g] * v[lead[g]] / count[lead[g]] if live2[g] else 0.0
            w[p, g] = u / scale[p, g] if live[p, g] else 0.0
            good = good and math.isfinite(w[p, g])
            acc = acc + w[p, g] * fm[p, g]
        a[p] = ym - (acc + 0.0)
        if not (good and math.isfinite(a[p])):
            a[p] = 0.0
            for g in range(G):
                w[p, g] = 1.0


_solve_weights_compiled = pm._compiled(_solve_weights_loop)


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


#: from this many rows on, the compiled weighted fit takes its sums once per distinct gene and
#: once per distinct pair of genes (:func:`_fit_blocks`) instead of once per chromosome, and
#: scores a block of rows at a time (:func:`_score_blocks`): the same sums in the same order,
#: so the same bits, with fewer sums (a Levenberg-Marquardt Jacobian's trial chromosomes
#: share all but one gene) and no (chromosomes, rows) array
PAIR_ROWS = 4096
#: rows held at once by the large-data passes (their gene outputs and unit columns)
BLOCK_ROWS = 16384
#: :func:`evaluator` evaluates the distinct genes a block of rows at a time (never holding
#: their outputs over all rows) when those outputs and the predictions would take more bytes
LARGE_BYTES = 256 * 2**20


class _Blocks:
    """The distinct genes' outputs a block of :data:`BLOCK_ROWS` rows at a time, for the
    passes of :func:`_fit_blocks` and :func:`_score_blocks`: columns of ``uout`` (all rows'
    outputs, when given), else the genes ``source = (spec, ug, uc, XT)`` evaluated on each
    block again (four passes: sums, squares, unit columns, scores). Each pass shares its genes,
    pairs or chromosomes out in fixed chunks to ``threads`` threads (the kernels release the
    GIL); every sum stays on one thread, in row order."""

    def __init__(self, n_genes: int, rows: int, threads: int, uout: np.ndarray | None = None,
                 source: tuple | None = None) -> None:
        from gepwb.engine import kernel_numba

        self.kn, self.module = kernel_numba, kernel_numba.build()[0]
        self.n_genes, self.rows, self.uout, self.genes = n_genes, rows, uout, source
        self.threads = threads
        self.n = max(1, min(threads, n_genes))
        self.block = min(BLOCK_ROWS, rows)
        self.chunks = kernel_numba._chunks(n_genes, self.n) or [(0, 0)]
        self.units = np.empty((n_genes + 1, self.block))
        self.gout = self.eval_args = None
        if uout is None:
            spec, ug, uc, XT = source
            L = spec.coding_length
            c = uc if uc.shape[1] else np.zeros((ug.shape[0], 1))
            self.gout = np.empty((n_genes, self.block))
            self.eval_args = (np.ascontiguousarray(ug, dtype=np.int64),
                              np.ascontiguousarray(c, dtype=np.float64),
                              np.ascontiguousarray(XT, dtype=np.float64),
                              spec.arity_table(), kernel_numba.op_codes(spec),
                              spec.n_functions, spec.n_features, spec.const_symbol, L)
            self.scratch = [(np.empty((L, self.module.BLOCK)), np.empty(L, dtype=np.int64))
                            for _ in self.chunks]

    def _genes(self, code: int, b0: int, m: int, j: int, stats: tuple) -> None:
        u0, u1 = self.chunks[j]
        if self.uout is not None:
            src, c0 = self.uout, b0
        else:
            ug, uc, XT, *fixed = self.eval_args
            self.module._eval_rows(ug[u0:u1], uc[u0:u1], XT, b0, b0 + m, *fixed,
                                   *self.scratch[j], self.gout[u0:u1])
            src, c0 = self.gout, 0
        if code < 3:
            self.module._gene_phase(code, src, c0, m, u0, u1, *stats, self.units)

    def run(self, code: int, stats: tuple, after: Callable[[int, int], None] | None = None
            ) -> None:
        """One pass over the rows: per block, the genes' phase ``code`` (0 sums, 1 squares,
        2 unit columns, 3 evaluation only) on the threads, then ``after(b0, m)``."""
        for b0 in range(0, self.rows, self.block):
            m = min(self.block, self.rows - b0)
            if code < 3 or self.uout is None:
                self.kn._on_threads(self.n, [(self._genes, (code, b0, m, j, stats))
                                             for j in range(len(self.chunks))])
            if after is not None:
                after(b0, m)

    def source(self, b0: int) -> tuple[np.ndarray, int]:
        """The gene outputs of the block at row b0 (after its pass's evaluation), offset."""
        return (self.uout, b0) if self.uout is not None else (self.gout, 0)

    def split(self, count: int) -> list[tuple[int, int]]:
        return self.kn._chunks(count, self.n)

    def subset(self, genes: np.ndarray) -> _Blocks:
        """The passes over the distinct genes ``genes`` (indices) only."""
        if self.uout is not None:
            return _Blocks(genes.size, self.rows, self.threads, uout=self.uout[genes])
        spec, ug, uc, XT = self.genes
        return _Blocks(genes.size, self.rows, self.threads, source=(spec, ug[genes], uc[genes],
                                                                    XT))


class _SumCache:
    """The sums that depend on one distinct gene (its sum, finiteness and centred sum of
    squares) or on one pair of genes (a Gram entry; a gene with the target: a right-hand
    side) and on the data alone, kept by :func:`evaluator` from one generation to the next
    under the genes' keys (:func:`gepwb.engine.evaluate.gene_keys`: expressed symbols and used
    constants, what fixes a gene's outputs). A gene or pair met again is not summed again: the
    values are those the same sums gave before, so the bits do not change. Measured on the
    default run: about a quarter of a generation's distinct genes and half of its pairs are
    new."""

    LIMIT = 200_000  # entries kept at most (then it starts again)

    def __init__(self) -> None:
        self.genes: dict[bytes, tuple[float, bool, float]] = {}
        self.pairs: dict[tuple[bytes, bytes], float] = {}
        self.keys: list[bytes] = []

    def start(self, keys: list[bytes]) -> None:
        """The keys of this call's distinct genes (the target's column: ``b""``)."""
        if len(self.genes) + len(self.pairs) > self.LIMIT:
            self.genes.clear()
            self.pairs.clear()
        self.keys = [*keys, b""]

    def fill_genes(self, sums: np.ndarray, fin: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Fill the genes met before; the indices of the others."""
        todo = []
        for u, key in enumerate(self.keys[:-1]):
            hit = self.genes.get(key)
            if hit is None:
                todo.append(u)
            else:
                sums[u], fin[u], q[u] = hit
        return np.array(todo, dtype=np.int64)

    def store_genes(self, todo: np.ndarray, sums: np.ndarray, fin: np.ndarray,
                    q: np.ndarray) -> None:
        for j, u in enumerate(todo.tolist()):
            self.genes[self.keys[u]] = (float(sums[j]), bool(fin[j]), float(q[j]))

    def _pair(self, a: int, b: int) -> tuple[bytes, bytes]:
        ka, kb = self.keys[a], self.keys[b]
        return (ka, kb) if ka <= kb else (kb, ka)

    def fill_pairs(self, pa: np.ndarray, pb: np.ndarray, acc: np.ndarray) -> np.ndarray:
        todo = []
        for p, (a, b) in enumerate(zip(pa.tolist(), pb.tolist(), strict=True)):
            hit = self.pairs.get(self._pair(a, b))
            if hit is None:
                todo.append(p)
            else:
                acc[p] = hit
        return np.array(todo, dtype=np.int64)

    def store_pairs(self, pa: np.ndarray, pb: np.ndarray, acc: np.ndarray) -> None:
        for a, b, v in zip(pa.tolist(), pb.tolist(), acc.tolist(), strict=True):
            self.pairs[self._pair(a, b)] = v


def _moments_blocks(blocks: _Blocks, index: np.ndarray, cache: _SumCache | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Finite chromosomes (P,), gene means and centred sums of squares per chromosome (P, G)
    (``_weighted_moments_of``'s sums, once per distinct gene, none for a gene in ``cache``)
    and the means per distinct gene (U,)."""
    U, n = blocks.n_genes, blocks.rows
    sums, fin, q = np.zeros(U), np.ones(U, dtype=np.bool_), np.zeros(U)
    todo = np.arange(U) if cache is None else cache.fill_genes(sums, fin, q)
    if todo.size:
        sub = blocks if todo.size == U else blocks.subset(todo)
        s, f, dummy = np.zeros(todo.size), np.ones(todo.size, dtype=np.bool_), np.zeros(1)
        sub.run(0, (dummy, dummy, f, s, f))
        qq = np.zeros(todo.size)
        sub.run(1, ((s + 0.0) / n, dummy, f, qq, f))
        sums[todo], fin[todo], q[todo] = s, f, qq
        if cache is not None:
            cache.store_genes(todo, s, f, qq)
    mean = (sums + 0.0) / n
    norm2_u = q + 0.0
    finite = np.all(fin[index], axis=1)
    fm = np.where(finite[:, None], mean[index], 0.0)
    norm2 = np.where(finite[:, None], norm2_u[index], 0.0)
    return finite, fm, norm2, mean


def _fit_blocks(blocks: _Blocks, index: np.ndarray, ym: float, yc: np.ndarray,
                cache: _SumCache | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fit_indexed`'s intercept and weights with each sum of ``_weighted_normal_of``
    taken once per distinct pair of live genes (an entry of a gene without weight is 0
    there: its unit column is 0), none for a pair in ``cache``: the same products summed in
    the same row order."""
    P, G = index.shape
    U = blocks.n_genes
    finite, fm, norm2, mean = _moments_blocks(blocks, index, cache)
    live, scale = _live_scale(finite, norm2)
    scale_u = np.ones(U)
    scale_u[index[live]] = scale[live]
    gi, gj = np.triu_indices(G)
    both = live[:, gi] & live[:, gj]
    ua, ub = index[:, gi][both], index[:, gj][both]
    keys = np.concatenate([np.minimum(ua, ub) * (U + 1) + np.maximum(ua, ub),
                           index[live] * (U + 1) + U])  # (gene, U): the gene with yc
    uniq, inv = np.unique(keys, return_inverse=True)
    pa, pb = uniq // (U + 1), uniq % (U + 1)
    acc = np.zeros(uniq.size)
    todo = np.arange(uniq.size) if cache is None else cache.fill_pairs(pa, pb, acc)
    if todo.size:
        acc[todo] = _pair_sums(blocks, pa[todo], pb[todo], mean, scale_u, yc)
        if cache is not None:
            cache.store_pairs(pa[todo], pb[todo], acc[todo])
    vals = acc + 0.0
    tri = np.zeros((P, gi.size))
    tri[both] = vals[inv[:ua.size]]
    gram = np.zeros((P, G, G))
    gram[:, gi, gj] = tri
    gram[:, gj, gi] = tri
    rhs = np.zeros((P, G))
    rhs[live] = vals[inv[ua.size:]]
    return _solve_weights(gram, rhs, live, scale, fm, finite, ym)


def _pair_sums(blocks: _Blocks, pa: np.ndarray, pb: np.ndarray, mean: np.ndarray,
               scale_u: np.ndarray, yc: np.ndarray) -> np.ndarray:
    """``sum_k unit_a[k] * unit_b[k]`` for the pairs ``(pa, pb)`` of distinct genes (index U:
    the centred target), in row order, a block at a time; only the genes named are taken."""
    U = blocks.n_genes
    need = np.unique(np.concatenate([pa, pb[pb < U]]))
    if need.size == U or blocks.uout is not None:  # all rows' outputs at hand: no copy
        sub, V, ra, rb, need = blocks, U, pa, pb, np.arange(U)
        on = np.zeros(U, dtype=np.bool_)
        on[np.concatenate([pa, pb[pb < U]])] = True
    else:
        sub, V = blocks.subset(need), need.size
        ra, rb = np.searchsorted(need, pa), np.searchsorted(need, pb)  # U (the target) -> V
        on = np.ones(V, dtype=np.bool_)
    acc = np.zeros(pa.size)
    chunks = sub.split(pa.size)

    def pairs(b0: int, m: int) -> None:
        sub.units[V, :m] = yc[b0:b0 + m]
        sub.kn._on_threads(sub.n, [(sub.module._pair_phase, (sub.units, m, ra, rb, p0, p1, acc))
                                   for p0, p1 in chunks])

    with np.errstate(all="ignore"):
        sub.run(2, (mean[need], scale_u[need], on, acc, on), pairs)
    return acc


def _score_blocks(blocks: _Blocks, index: np.ndarray, a: np.ndarray, w: np.ndarray,
                  y: np.ndarray, kind: int, fz: FitnessSpec) -> tuple[np.ndarray, np.ndarray]:
    """(fitness, loss) of the weighted predictions a block of rows at a time (the sums of
    ``_weighted_score_range``, carried from block to block in row order)."""
    P = index.shape[0]
    bad, acc = np.zeros(P, dtype=np.bool_), np.zeros(P)
    a, w = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(w, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    M, prec = float(fz.selection_range), float(fz.precision)
    chunks = blocks.split(P)

    def score(b0: int, m: int) -> None:
        src, c0 = blocks.source(b0)
        blocks.kn._on_threads(blocks.n, [(blocks.module._score_phase,
                                          (src, c0, m, y, b0, index, i0, i1, a, w, kind, M,
                                           prec, bad, acc)) for i0, i1 in chunks])

    dummy = np.zeros(1)
    blocks.run(3, (dummy, dummy, bad, dummy, bad), score)
    fit, loss = np.empty(P), np.empty(P)
    blocks.module._score_finish(y, kind, M, bad, acc, fit, loss)
    return fit, loss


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
    if kind is not None and uout.shape[1] >= PAIR_ROWS:  # a block of predictions at a time
        fit, loss = _score_blocks(_Blocks(uout.shape[0], uout.shape[1], threads, uout=uout),
                                  index, a, w, y, kind, fz)
        return fit, loss, a, w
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
        P, G = genes.shape[:2]
        if compiled and (P * G + P) * XT.shape[1] * 8 > LARGE_BYTES:
            if getattr(kept, "sums", None) is None:
                kept.sums = _SumCache()
            scored = score_large(spec, fz, genes, consts, XT, y, n, kept.sums)
            if scored is not None:
                return scored
        uout, index = unique_gene_outputs(spec, genes, consts, XT, backend, n,
                                          scratch(genes.shape[0] * genes.shape[1]))
        return score_indexed(fz, np.ascontiguousarray(uout), np.ascontiguousarray(index),
                             y, compiled, n)

    return evaluate


def score_large(spec: GenomeSpec, fz: FitnessSpec, genes: np.ndarray, consts: np.ndarray,
                XT: np.ndarray, y: np.ndarray, threads: int = 1,
                cache: _SumCache | None = None) -> tuple | None:
    """(fitness, loss, intercept, weights) of weighted chromosomes, compiled, the distinct
    genes evaluated a block of :data:`BLOCK_ROWS` rows at a time in each pass (memory: a
    block's outputs, not the rows'); the bits of :func:`score_indexed`. None when the fitness
    has no compiled form."""
    kind = _compiled_measure(fz) if HAVE_NUMBA else None
    if kind is None:
        return None
    ug, uc, index = distinct_genes(spec, genes, consts, "numba")
    index = np.ascontiguousarray(index, dtype=np.int64)
    if cache is not None:
        cache.start([k.tobytes() for k in gene_keys(spec, ug, uc)])
    blocks = _Blocks(ug.shape[0], XT.shape[1], threads, source=(spec, ug, uc, XT))
    a, w = _fit_blocks(blocks, index, *_centred(y), cache)
    fit, loss = _score_blocks(blocks, index, a, w, y, kind, fz)
    return fit, loss, a, w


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
