"""The numba-compiled evaluator (optional extra ``gepwb[fast]``), generated from the records.

The fixed kernels below (gene keys, exact de-duplication, linking) know nothing of primitives
or fitness. The kernels that do (Karva evaluation, scoring, the fused per-generation pipeline
and the interval bounds, in :mod:`gepwb.engine.kernel_template`) are compiled inside a module
that :func:`gepwb.engine.kernel_codegen.build` generates from the registries and caches on disk
(re-exported here with :func:`supports`, :func:`op_codes` and the rest). (A user's function that
changes behaviour without changing its source text, through a global or closure variable, is
not seen by the cache's hash; a function without retrievable source turns caching off for the
module.)

A registered primitive or fitness that numba cannot compile is left out of the dispatch (one
warning); runs that use it go to the numpy evaluator (:func:`supports`).

:func:`evaluator` runs one population's rows on several threads when asked (row chunks for
evaluation and linking, then individual chunks for scoring): on numba's own threads
(``parallel=True``) where that is safe, else on a Python pool (the kernels release the GIL);
:func:`interval_evaluator` bounds a population over a box with the records' compiled interval
forms (``interval.scalar``, dispatched by the generated ``_interval``).

The elementary functions come from the C library here and from numpy's own (vectorised) loops
in the numpy kernel and the exports; they agree to an ulp or so, except sin and cos of huge
arguments (|x| beyond about 1e15), whose argument reduction differs between implementations.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from gepwb.engine import fitness as _fit
from gepwb.engine import primitives as _prims
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.kernel_codegen import (  # noqa: F401 - the module's public face
    build,
    cache_dir,
    dispatch_source,
    generated_source,
    interval_scalar,
    module_name,
    op_codes,
    supports,
    template_text,
)


@njit(cache=True)
def _keys(genes, consts, arity, const_sym, coding_len, dc_len, sym_out, const_out):
    n = genes.shape[0]
    for g in range(n):
        need = 1
        i = 0
        while i < need:
            need += arity[genes[g, i]]
            i += 1
        n_q = 0
        for p in range(coding_len):
            if p < need:
                s = genes[g, p]
                sym_out[g, p] = s
                if s == const_sym:
                    n_q += 1
            else:
                sym_out[g, p] = -1
        for k in range(dc_len):
            if k < n_q:
                const_out[g, k] = consts[g, genes[g, coding_len + k]]
            else:
                const_out[g, k] = 0.0


@njit(cache=True)
def _dedupe(keys, first, inverse):
    """Exact row de-duplication with an open-addressing hash table; returns the count."""
    n, w = keys.shape
    size = 1
    while size < 2 * n + 1:
        size *= 2
    table = np.full(size, -1, dtype=np.int64)
    count = 0
    for i in range(n):
        h = np.uint64(1469598103934665603)
        for j in range(w):
            h = (h ^ np.uint64(keys[i, j])) * np.uint64(1099511628211)
        slot = np.int64(h & np.uint64(size - 1))
        while True:
            rep = table[slot]
            if rep < 0:
                table[slot] = count
                first[count] = i
                inverse[i] = count
                count += 1
                break
            r = first[rep]
            same = True
            for j in range(w):
                if keys[i, j] != keys[r, j]:
                    same = False
                    break
            if same:
                inverse[i] = rep
                break
            slot = (slot + 1) & (size - 1)
    return count


@njit(cache=True)
def _link(gene_out, index, mul, out):
    P, G = index.shape
    rows = gene_out.shape[1]
    for i in range(P):
        for r in range(rows):
            out[i, r] = gene_out[index[i, 0], r]
        for g in range(1, G):
            k = index[i, g]
            if mul:
                for r in range(rows):
                    out[i, r] *= gene_out[k, r]
            else:
                for r in range(rows):
                    out[i, r] += gene_out[k, r]



@njit(cache=True, error_model="numpy")
def _scaled_residuals(out, y, y_mean, y_c, scaling, r, a_out, b_out):
    m, n = out.shape
    for i in range(m):
        a, b = 0.0, 1.0
        if scaling:
            s = 0.0
            for k in range(n):
                s += out[i, k]
            fm = s / n
            var = 0.0
            for k in range(n):
                d = out[i, k] - fm
                var += d * d
            b = 0.0
            if math.isfinite(var) and var > 1e-300:
                cov = 0.0
                for k in range(n):
                    cov += (out[i, k] - fm) * y_c[k]
                b = cov / var
            a = y_mean - b * fm if math.isfinite(fm) else 0.0
        for k in range(n):
            v = a + b * out[i, k] - y[k]
            r[i, k] = v if math.isfinite(v) else 1e150
        a_out[i], b_out[i] = a, b


def scaled_residuals(out: np.ndarray, y: np.ndarray, y_mean: float, y_c: np.ndarray,
                     scaling: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(residuals, a, b) of :meth:`gepwb.engine.constant_opt._Problem._residuals`, compiled: the
    same operations in the same order (sums left to right), so the same bits."""
    out = np.ascontiguousarray(out, dtype=np.float64)
    m = out.shape[0]
    r, a, b = np.empty_like(out), np.empty(m), np.empty(m)
    _scaled_residuals(out, np.ascontiguousarray(y, dtype=np.float64), float(y_mean),
                      np.ascontiguousarray(y_c, dtype=np.float64), bool(scaling), r, a, b)
    return r, a, b


def gene_keys(spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray) -> np.ndarray:
    """The same keys as :func:`gepwb.engine.evaluate.gene_keys`, compiled."""
    flat = np.ascontiguousarray(genes.reshape(-1, spec.gene_length), dtype=np.int64)
    n = flat.shape[0]
    sym = np.empty((n, spec.coding_length), dtype=np.int64)
    cv = np.empty((n, spec.dc))
    c = consts.reshape(n, spec.n_constants) if spec.uses_constants else np.zeros((n, 1))
    _keys(flat, np.ascontiguousarray(c, dtype=np.float64), spec.arity_table(),
          spec.const_symbol, spec.coding_length, spec.dc, sym, cv)
    if not spec.uses_constants:
        return sym
    return np.concatenate([sym, cv.view(np.int64)], axis=1)



def dedupe(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, inverse) of the distinct rows of ``keys``, in order of first appearance."""
    n = keys.shape[0]
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    count = _dedupe(np.ascontiguousarray(keys), first, inverse)
    return first[:count], inverse



def link(gene_out: np.ndarray, index: np.ndarray, linker: str) -> np.ndarray:
    out = np.empty((index.shape[0], gene_out.shape[1]))
    _link(gene_out, np.ascontiguousarray(index, dtype=np.int64), linker == "mul", out)
    return out


# ----------------------------------------------------------------------------- threads

def _edges(n: int, k: int) -> np.ndarray:
    """The ``k + 1`` edges of ``k`` contiguous ranges covering [0, n), as equal as integers
    allow (empty ranges kept): what the parallel kernel takes."""
    return np.array([n * j // k for j in range(k + 1)], dtype=np.int64)


def _chunks(n: int, k: int) -> list[tuple[int, int]]:
    """``k`` contiguous ranges covering [0, n), as equal as integers allow (empty ones
    dropped)."""
    edges = _edges(n, k).tolist()
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}
_POOL_LOCK = threading.Lock()


def _pool(n: int) -> ThreadPoolExecutor:
    """A pool of ``n`` threads kept for the process (a forked child makes its own: the
    parent's threads do not exist there)."""
    key = (os.getpid(), n)
    with _POOL_LOCK:
        if key not in _POOLS:
            _POOLS[key] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="gepwb-rows")
        return _POOLS[key]


def _on_threads(n: int, tasks: list[tuple]) -> None:
    """Run ``fn(*args)`` for each task: the first here, the others on a pool of ``n - 1``
    threads (the kernels release the GIL); waits for all, re-raises the first error."""
    if len(tasks) == 1:
        tasks[0][0](*tasks[0][1])
        return
    futures = [_pool(n - 1).submit(fn, *args) for fn, args in tasks[1:]]
    try:
        tasks[0][0](*tasks[0][1])
    finally:
        for f in futures:
            f.result()


#: numba's threads (``parallel=True``) hand out chunks with far less latency than a Python
#: pool (``gepwb bench throughput --rows 10000 --threads 2``: 1.6-1.9x instead of 1.2-1.3x),
#: but the GNU OpenMP layer does not survive a fork (a forked child that enters a parallel
#: region is killed) and the workqueue layer does not take two callers at once. So the
#: parallel kernel is first entered from the main thread, is used only in the process that
#: entered it, and from other threads only on a thread-safe layer (tbb, omp); everywhere else
#: the Python pool runs the same chunks (the same bits). ``disabled`` (tests) forces the pool.
_PARALLEL: dict[str, object] = {"pid": None, "threadsafe": False, "disabled": False}


def _parallel_ok() -> bool:
    """Whether this call may use numba's threads (see :data:`_PARALLEL`)."""
    state = _PARALLEL
    if state["disabled"]:
        return False
    main = threading.current_thread() is threading.main_thread()
    if state["pid"] is None:
        return main
    return state["pid"] == os.getpid() and (bool(state["threadsafe"]) or main)


class _numba_threads:
    """Run numba's parallel kernels on ``n`` threads (at most numba's pool), then give the
    calling thread back its earlier count; records the layer on first use."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> None:
        import numba

        self.before = numba.get_num_threads()
        numba.set_num_threads(max(1, min(self.n, numba.config.NUMBA_NUM_THREADS)))

    def __exit__(self, *exc: object) -> None:
        import numba

        numba.set_num_threads(self.before)
        if _PARALLEL["pid"] is None and exc[0] is None:
            _PARALLEL["pid"] = os.getpid()
            _PARALLEL["threadsafe"] = numba.threading_layer() in ("tbb", "omp")


# ----------------------------------------------------------------------------- entry points


def eval_genes(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, XT: np.ndarray, threads: int = 1,
    scratch: np.ndarray | None = None,
) -> np.ndarray:
    """Outputs (n, rows) of n genes (n, L) with constants (n, C) on data (features, rows);
    ``threads`` above 1: row chunks on numba's threads where they may run (the same bits).
    ``scratch``, a C-contiguous (at least n, rows) array of the caller's, is written and its
    first n rows returned (no fresh pages each generation: at 10,000 rows a population's gene
    outputs are tens of MB, first touched on both threads at once)."""
    module = build()[0]
    n, rows = genes.shape[0], XT.shape[1]
    if scratch is not None and scratch.shape[0] >= n and scratch.shape[1] == rows \
            and scratch.flags.c_contiguous and scratch.dtype == np.float64:
        out = scratch[:n]
    else:
        out = np.empty((n, rows))
    c = consts if consts.shape[1] else np.zeros((genes.shape[0], 1))
    args = (np.ascontiguousarray(genes, dtype=np.int64), np.ascontiguousarray(c, dtype=np.float64),
            np.ascontiguousarray(XT, dtype=np.float64))
    fixed = (spec.arity_table(), op_codes(spec), spec.n_functions, spec.n_features,
             spec.const_symbol, spec.coding_length, out)
    if threads > 1 and _parallel_ok():
        with _numba_threads(threads):
            module._eval_chunks(*args, _edges(XT.shape[1], threads), *fixed)
    else:
        module._eval(*args, 0, XT.shape[1], *fixed)
    return out


def score(spec: _fit.FitnessSpec, outputs: np.ndarray,
          y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(fitness, loss, intercept, slope): :func:`gepwb.engine.fitness.score_population`."""
    module, _, kinds = build()
    P = outputs.shape[0]
    fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
    module._score(np.ascontiguousarray(outputs, dtype=np.float64),
                  np.ascontiguousarray(y, dtype=np.float64), 0, P, kinds[spec.name],
                  spec.linear_scaling, float(spec.selection_range), float(spec.precision),
                  fit, loss, a, b)
    return fit, loss, a, b


def evaluator(spec: GenomeSpec, fz: _fit.FitnessSpec, XT: np.ndarray, y: np.ndarray,
              linker: str, threads: int = 0):
    """evaluate(genes, consts) -> (fitness, loss, intercept, slope) of chromosomes (P, G, L);
    everything but the population is bound once here.

    ``threads`` (0: automatic, :func:`gepwb.engine.evaluate.row_threads`) above 1 splits the
    rows into chunks evaluated and linked on that many threads, then the individuals into
    chunks scored on them; every sum still runs over one individual's rows in order, so the
    result is the same bits as one thread's (and the numpy evaluator's)."""
    module, codes, kinds = build()
    XT = np.ascontiguousarray(XT, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    rows = XT.shape[1]
    from gepwb.engine.evaluate import row_threads  # the policy lives with the dispatcher

    n = row_threads(rows, threads)
    arity, ops = spec.arity_table(), op_codes(spec)
    head = (arity, ops, spec.n_functions, spec.n_features, spec.const_symbol, spec.coding_length)
    scoring = (kinds[fz.name], fz.linear_scaling, float(fz.selection_range), float(fz.precision))
    mul = linker == "mul"

    def _inputs(genes: np.ndarray, consts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = consts if consts.shape[2] else np.zeros(genes.shape[:2] + (1,))
        return (np.ascontiguousarray(genes, dtype=np.int64),
                np.ascontiguousarray(c, dtype=np.float64))

    if n == 1:
        run = module._evaluate_and_score

        def evaluate(genes: np.ndarray, consts: np.ndarray) -> tuple[np.ndarray, ...]:
            P = genes.shape[0]
            fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
            run(*_inputs(genes, consts), XT, y, *head, spec.dc, mul, *scoring, fit, loss, a, b)
            return fit, loss, a, b

        return evaluate

    row_chunks = _chunks(rows, n)
    row_edges = _edges(rows, n)

    scratch = threading.local()  # outputs and chunk scratch, kept per calling thread
    width = min(module.BLOCK, rows)

    def _scratch(P: int, G: int) -> tuple[np.ndarray, ...]:
        kept = getattr(scratch, "arrays", None)
        if kept is None or kept[0].shape[0] != P or kept[3].shape[1] < P * G:
            L = spec.coding_length
            kept = scratch.arrays = (np.empty((P, rows)), np.empty((n, L, width)),
                                     np.empty((n, L), dtype=np.int64),
                                     np.empty((n, P * G, width)))
        return kept

    def evaluate_parallel(genes: np.ndarray, consts: np.ndarray) -> tuple[np.ndarray, ...]:
        g, c = _inputs(genes, consts)
        P = g.shape[0]
        fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
        with _numba_threads(n):
            module._evaluate_and_score_chunks(g, c, XT, y, *head, spec.dc, mul, *scoring,
                                              row_edges, _edges(P, n), *_scratch(P, g.shape[1]),
                                              fit, loss, a, b)
        return fit, loss, a, b

    def evaluate_threads(genes: np.ndarray, consts: np.ndarray) -> tuple[np.ndarray, ...]:
        if _parallel_ok():
            return evaluate_parallel(genes, consts)
        g, c = _inputs(genes, consts)
        P = g.shape[0]
        ug, uc, index = module._distinct(g, c, arity, spec.const_symbol, spec.coding_length,
                                         spec.dc)
        out = np.empty((P, rows))
        _on_threads(n, [(module._eval_link, (ug, uc, XT, r0, r1, *head, index, mul, out))
                        for r0, r1 in row_chunks])
        fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
        _on_threads(n, [(module._score, (out, y, i0, i1, *scoring, fit, loss, a, b))
                        for i0, i1 in _chunks(P, n)])
        return fit, loss, a, b

    return evaluate_threads


def evaluate_and_score(spec: GenomeSpec, fz: _fit.FitnessSpec, genes: np.ndarray,
                       consts: np.ndarray, XT: np.ndarray, y: np.ndarray,
                       linker: str) -> tuple[np.ndarray, ...]:
    """(fitness, loss, intercept, slope) of chromosomes (P, G, L) in one compiled call."""
    return evaluator(spec, fz, XT, y, linker)(genes, consts)


def interval_evaluator(spec: GenomeSpec, linker: str, lo, hi):
    """bounds(genes, consts, intercept, slope) -> (lo, hi) of chromosomes (P, G, L) over the box
    ``[lo, hi]`` in one compiled call (the semantics of
    :func:`gepwb.engine.envelope.population_intervals`), or None when a primitive of ``spec``
    (or the add and mul records the linking and scaling use) has an interval function without
    a compiled form. A primitive without any interval function is unbounded, as there. For the
    weighted linker ``slope`` is the (P, G) gene weights (``multigene.weighted_bounds``)."""
    module, codes, _ = build()
    weighted = linker == "weighted"
    if not all(n in codes and interval_scalar(_prims.PRIMITIVES[n]) is not None
               for n in ("add" if weighted else linker, "add", "mul")):
        return None
    for p in spec.functions:
        if p.name not in codes or (p.interval is not None and interval_scalar(p) is None):
            return None
    guarded = _prims.guarded_args()
    fixed = (spec.arity_table(), op_codes(spec),
             np.array([guarded.get(p.name, -1) for p in spec.functions], dtype=np.int64),
             spec.n_functions, spec.n_features, spec.const_symbol, spec.coding_length, spec.dc,
             *(() if weighted else (codes[linker],)), codes["add"], codes["mul"])
    box = (np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64))

    def bounds(genes: np.ndarray, consts: np.ndarray, intercept, slope) -> tuple:
        P = genes.shape[0]
        c = consts if consts.shape[2] else np.zeros(genes.shape[:2] + (1,))
        a = np.ascontiguousarray(np.broadcast_to(np.asarray(intercept, dtype=float), (P,)))
        b = np.ascontiguousarray(np.broadcast_to(np.asarray(slope, dtype=float),
                                                 (P, genes.shape[1]) if weighted else (P,)))
        plo, phi = np.empty(P), np.empty(P)
        kernel = module._population_weighted_bounds if weighted else module._population_bounds
        kernel(np.ascontiguousarray(genes, dtype=np.int64),
                                  np.ascontiguousarray(c, dtype=np.float64), *box, a, b,
                                  *fixed, plo, phi)
        return plo, phi

    return bounds
