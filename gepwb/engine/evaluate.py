"""Vectorised evaluation of a whole population of Karva chromosomes over the data rows.

No expression is turned into source text or a Python callable per individual. Instead:

1. every gene gets a canonical key made of its *expressed* symbols and the constants its ``?``
   leaves actually use (:func:`gene_keys`), so genes that differ only in their non-coding
   regions count as identical;
2. each distinct key is evaluated once (:func:`unique_gene_outputs`), by the numba kernel of
   :mod:`gepwb.engine.kernel_numba` when numba is installed and compiles every primitive of the
   function set, or by the pure-numpy kernel below (each record's ``numpy`` form);
3. the chromosome outputs are the linked gene outputs (``add`` or ``mul``), genes joined left
   to right on both paths.

On large data one run evaluates its rows on several threads (:func:`row_threads`: from
:data:`ROW_THRESHOLD` rows on, one per :data:`ROWS_PER_THREAD` rows up to every available core,
shared out between joblib workers by :func:`worker_threads`); the compiled kernel splits rows
for evaluation and individuals for scoring, never a sum, so the result is the same bits for any
thread count.

The two kernels implement the protected semantics of :mod:`gepwb.engine.primitives` and are
tested against each other and against SymPy. On IEEE-exact primitives (+, -, *, /, sq, cube,
inv, sqrt) they give the same bits; the C library's and numpy's transcendental functions may
differ in the last ulp.
"""

from __future__ import annotations

import os

import numpy as np

from gepwb.engine.genome import GenomeSpec
from gepwb.engine.jit import HAVE_NUMBA as _JIT

_nb = None
if _JIT:  # optional accelerator (absent, or switched off by GEPWB_DISABLE_NUMBA=1)
    from gepwb.engine import kernel_numba as _nb

HAVE_NUMBA = _nb is not None


def resolve_backend(backend: str, spec: GenomeSpec | None = None,
                    fitness: str | None = None) -> str:
    """"auto" -> "numba" when numba is available and its generated kernel holds every
    primitive of ``spec`` (and the ``fitness``), else "numpy"."""
    if backend not in ("auto", "numba", "numpy"):
        raise ValueError(f"unknown evaluation backend {backend!r}")
    if backend == "numpy":
        return backend
    if not HAVE_NUMBA:
        if backend == "numba":
            raise ImportError("numba is not installed: pip install 'gepwb[fast]' or use 'numpy'")
        return "numpy"
    ok = _nb.supports(spec.functions if spec is not None else (), fitness)
    if backend == "numba" and not ok:
        raise ValueError("the numba evaluator cannot compile this function set or fitness")
    return "numba" if ok else "numpy"


# ----------------------------------------------------------------------------- threads

#: automatic threads give each thread at least this many rows (measured with
#: ``gepwb bench throughput --threads 1|2`` and the per-thread CPU times: with fewer, handing
#: chunks to threads costs about what it saves)
ROWS_PER_THREAD = 2000
#: so from this many rows on, one run evaluates on several cores
ROW_THRESHOLD = 2 * ROWS_PER_THREAD


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def row_threads(rows: int, threads: int = 0) -> int:
    """Threads one run evaluates ``rows`` rows on: ``threads`` when positive (at most one per
    row); 0 (automatic): one per :data:`ROWS_PER_THREAD` rows, at most the available cores
    (so 1 below :data:`ROW_THRESHOLD` rows)."""
    if threads < 0:
        raise ValueError(f"threads must be 0 (automatic) or positive, got {threads}")
    if threads == 0:
        threads = min(available_cores(), rows // ROWS_PER_THREAD)
    return max(1, min(threads, rows))


def worker_threads(n_jobs: int, n_runs: int, rows: int) -> int:
    """Row threads for each of the runs that ``n_jobs`` joblib workers run at once on
    ``rows`` rows: the automatic choice, but never more than the available cores shared out
    between the runs, so runs and their row threads do not oversubscribe the machine."""
    from joblib import effective_n_jobs

    at_once = max(1, min(effective_n_jobs(n_jobs), n_runs))
    return max(1, min(row_threads(rows), available_cores() // at_once))


# ----------------------------------------------------------------------------- keys


def expressed_lengths(spec: GenomeSpec, coding: np.ndarray) -> np.ndarray:
    """ORF length of each gene (last axis = head + tail symbols)."""
    arity = spec.arity_table()[coding]
    # position p closes the tree when 1 + sum(arity[:p+1]) == p + 1
    closes = np.cumsum(arity, axis=-1) == np.arange(coding.shape[-1])
    return np.argmax(closes, axis=-1) + 1


def gene_keys(spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray) -> np.ndarray:
    """Canonical int64 key per gene: expressed symbols (rest -1) then used constants' bits."""
    flat = genes.reshape(-1, spec.gene_length)
    coding = flat[:, : spec.coding_length]
    length = expressed_lengths(spec, coding)
    expressed = np.arange(spec.coding_length) < length[:, None]
    key = np.where(expressed, coding, -1)
    if not spec.uses_constants:
        return key
    n_q = np.sum((coding == spec.const_symbol) & expressed, axis=1)
    dc = flat[:, spec.coding_length :]
    cflat = consts.reshape(flat.shape[0], spec.n_constants)
    used = np.take_along_axis(cflat, dc, axis=1)
    used = np.where(np.arange(spec.dc) < n_q[:, None], used, 0.0)
    return np.concatenate([key, used.view(np.int64)], axis=1)


_HASH_MULT = np.random.default_rng(20100801).integers(1, 2**62, size=4096, dtype=np.int64) | 1


def unique_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``np.unique(keys, axis=0, return_index, return_inverse)`` without its cost.

    Rows are hashed to one int64 (a wrapping multiply-add), the 1-D hashes are uniqued, and
    every row is then compared with its representative; only on a hash collision does it fall
    back to the exact (slow) row-wise unique.
    """
    n, w = keys.shape
    mult = _HASH_MULT[:w] if w <= _HASH_MULT.size else np.resize(_HASH_MULT, w)
    with np.errstate(over="ignore"):
        h = (keys * mult).sum(axis=1)
    _, first, inverse = np.unique(h, return_index=True, return_inverse=True)
    if not np.array_equal(keys[first][inverse], keys):
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return first, inverse.ravel()


def unique_gene_outputs(
    spec: GenomeSpec,
    genes: np.ndarray,
    consts: np.ndarray,
    XT: np.ndarray,
    backend: str = "auto",
    threads: int = 1,
    scratch: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Evaluate each distinct gene once.

    ``genes`` (..., L), ``consts`` (..., C), ``XT`` the data as (features, rows). Returns the
    outputs of the distinct genes, shape (n_unique, rows), and for every input gene the row of
    its output, shaped like ``genes.shape[:-1]``. The compiled evaluator takes the rows in
    ``threads`` chunks at once when above 1 (the same bits), and writes into ``scratch`` when
    it is large enough (:func:`gepwb.engine.kernel_numba.eval_genes`): the outputs are then a
    view of it, valid until the caller's next call.
    """
    ug, uc, index = distinct_genes(spec, genes, consts, backend)
    if resolve_backend(backend, spec) == "numba":
        out = _nb.eval_genes(spec, ug, uc, XT, threads, scratch)
    else:
        out = eval_genes_numpy(spec, ug, uc, XT)
    return out, index


def distinct_genes(spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray,
                   backend: str = "auto") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct genes (n_unique, L), their constants (n_unique, C) and for every input
    gene the row of its distinct gene, shaped like ``genes.shape[:-1]`` (the first steps of
    :func:`unique_gene_outputs`, which evaluates them)."""
    flat = genes.reshape(-1, spec.gene_length)
    cflat = consts.reshape(flat.shape[0], spec.n_constants)
    if resolve_backend(backend, spec) == "numba":
        first, inverse = _nb.dedupe(_nb.gene_keys(spec, genes, consts))
    else:
        first, inverse = unique_rows(gene_keys(spec, genes, consts))
    return flat[first], cflat[first], inverse.reshape(genes.shape[:-1])


def link_parts(parts: np.ndarray, linker: str) -> np.ndarray:
    """Gene outputs (..., G, rows) linked over G left to right: ((g1 o g2) o g3) ..."""
    out = parts[..., 0, :].copy()
    with np.errstate(all="ignore"):
        for g in range(1, parts.shape[-2]):
            if linker == "add":
                out += parts[..., g, :]
            else:
                out *= parts[..., g, :]
    return out


def link(gene_out: np.ndarray, index: np.ndarray, linker: str) -> np.ndarray:
    """Chromosome outputs (P, rows) from distinct gene outputs and the (P, G) index."""
    return link_parts(gene_out[index], linker)


def population_outputs(
    spec: GenomeSpec,
    genes: np.ndarray,
    consts: np.ndarray,
    XT: np.ndarray,
    linker: str,
    backend: str = "auto",
) -> np.ndarray:
    """Outputs of chromosomes ``genes`` (P, G, L) on the data ``XT`` (features, rows)."""
    out, index = unique_gene_outputs(spec, genes, consts, XT, backend)
    if resolve_backend(backend, spec) == "numba":
        return _nb.link(out, index.reshape(genes.shape[0], -1), linker)
    return link(out, index, linker)


def individual_outputs(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, XT: np.ndarray, linker: str,
    backend: str = "auto",
) -> np.ndarray:
    """Output of one chromosome (genes (G, L), consts (G, C)): no de-duplication needed."""
    c = consts.reshape(spec.n_genes, spec.n_constants)
    if resolve_backend(backend, spec) == "numba":
        parts = _nb.eval_genes(spec, genes, c, XT)
    else:
        parts = eval_genes_numpy(spec, genes, c, XT)
    return link_parts(parts, linker)


# ----------------------------------------------------------------------------- numpy kernel


def eval_genes_numpy(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, XT: np.ndarray
) -> np.ndarray:
    """Pure-numpy Karva evaluation of n genes at once, one head position at a time.

    Values are kept for every position of every gene (shape (n, L, rows)); positions are
    filled from the tail back to the root, so each function finds its children ready. Children
    of position p start at ``1 + sum(arity[:p])`` (breadth-first layout).
    """
    n = genes.shape[0]
    rows = XT.shape[1]
    coding = genes[:, : spec.coding_length]
    arity = spec.arity_table()[coding]
    first_child = 1 + np.cumsum(arity, axis=1) - arity
    values = np.zeros((n, spec.coding_length, rows))
    F = spec.n_functions
    is_feat = (coding >= F) & (coding < F + spec.n_features)
    gi, pi = np.nonzero(is_feat)
    values[gi, pi] = XT[coding[gi, pi] - F]
    if spec.uses_constants:
        is_q = coding == spec.const_symbol
        rank = np.cumsum(is_q, axis=1) - 1
        dc = genes[:, spec.coding_length :]
        gi, pi = np.nonzero(is_q)
        # ranks past the Dc length belong to unexpressed positions; clip them harmlessly
        r = np.minimum(rank[gi, pi], spec.dc - 1)
        values[gi, pi] = consts[gi, dc[gi, r]][:, None]
    with np.errstate(all="ignore"):
        for p in range(spec.head - 1, -1, -1):
            sym = coding[:, p]
            c = first_child[:, p]
            for s, prim in enumerate(spec.functions):
                idx = np.flatnonzero(sym == s)
                if idx.size == 0:
                    continue
                args = [values[idx, c[idx] + k] for k in range(prim.arity)]
                values[idx, p] = prim.numpy(*args)
    return values[:, 0, :]
