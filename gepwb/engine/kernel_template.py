"""The body of the generated numba evaluator (never imported by itself).

:func:`gepwb.engine.kernel_numba.build` writes a module that starts with the dispatch functions
generated from the registries (``_apply`` from the primitive records, ``_term``, ``_loss`` and
``_select`` from the fitness records, and the flag ``CACHE``), followed by the text of this
file. Here is what uses them: the Karva evaluation of distinct genes, the scorer, and the fused
keys -> de-duplication -> evaluation -> linking -> scoring pipeline of one generation.

Same semantics as :func:`gepwb.engine.evaluate.eval_genes_numpy` and
:func:`gepwb.engine.fitness.score_population`; only the expressed part (ORF) of each gene is
evaluated, and every sum runs left to right as the numpy side's ``cumsum``.
"""

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from gepwb.engine.kernel_numba import _dedupe, _keys, _link

if TYPE_CHECKING:  # defined by the generated text placed before this file's
    from gepwb.engine.kernel_numba import CACHE, _apply, _loss, _select, _term


@njit(cache=CACHE, error_model="numpy")
def _eval(genes, consts, XT, arity, opcode, n_func, n_feat, const_sym, coding_len, out):
    n = genes.shape[0]
    rows = XT.shape[1]
    values = np.empty((coding_len, rows))
    first_child = np.empty(coding_len, dtype=np.int64)
    for g in range(n):
        need = 1
        i = 0
        while i < need:
            first_child[i] = need
            need += arity[genes[g, i]]
            i += 1
        length = need
        rank = 0
        for p in range(length):
            s = genes[g, p]
            if s == const_sym:
                c = consts[g, genes[g, coding_len + rank]]
                rank += 1
                for r in range(rows):
                    values[p, r] = c
        for p in range(length - 1, -1, -1):
            s = genes[g, p]
            if s < n_func:
                c0 = first_child[p]
                b = values[c0 + 1] if arity[s] == 2 else values[c0]
                _apply(opcode[s], values[c0], b, values[p])
            elif s < n_func + n_feat:
                k = s - n_func
                for r in range(rows):
                    values[p, r] = XT[k, r]
        for r in range(rows):
            out[g, r] = values[0, r]


@njit(cache=CACHE, error_model="numpy")
def _score(outputs, y, kind, linear, M, precision, fit, loss, a_out, b_out):
    """kind: the measure's index in the fitness registry (see gepwb.engine.fitness)."""
    P, n = outputs.shape
    ym = 0.0
    for r in range(n):
        ym += y[r]
    ym /= n
    ss_tot = 0.0
    for r in range(n):
        d = y[r] - ym
        ss_tot += d * d
    for i in range(P):
        finite = True
        fm = 0.0
        for r in range(n):
            v = outputs[i, r]
            if not math.isfinite(v):
                finite = False
                break
            fm += v
        if not finite:
            fit[i], loss[i], a_out[i], b_out[i] = 0.0, math.inf, 0.0, 1.0
            continue
        a, b = 0.0, 1.0
        if linear:
            fm /= n
            var = 0.0
            cov = 0.0
            for r in range(n):
                d = outputs[i, r] - fm
                var += d * d
                cov += d * (y[r] - ym)
            b = cov / var if (var > 1e-300 and math.isfinite(var)) else 0.0
            a = ym - b * fm
        acc = 0.0
        ok = True
        for r in range(n):
            e = (a + b * outputs[i, r]) - y[r] if linear else outputs[i, r] - y[r]
            if not math.isfinite(e):
                ok = False
                break
            acc += _term(kind, e, M, precision)
        lo = _loss(kind, acc, n, ss_tot, M) if ok else math.inf
        if not math.isfinite(lo):
            fit[i], loss[i], a_out[i], b_out[i] = 0.0, math.inf, a, b
            continue
        f = _select(kind, lo, n, M)
        fit[i] = f if (math.isfinite(f) and f > 0) else 0.0
        loss[i], a_out[i], b_out[i] = lo, a, b


@njit(cache=CACHE, error_model="numpy")
def _evaluate_and_score(genes, consts, XT, y, arity, opcode, n_func, n_feat, const_sym,
                        coding_len, dc_len, mul, kind, linear, M, precision,
                        fit, loss, a_out, b_out):
    """keys -> de-duplication -> distinct genes evaluated once -> linking -> scoring."""
    P, G, L = genes.shape
    flat = genes.reshape(P * G, L)
    cflat = consts.reshape(P * G, consts.shape[2])
    n = P * G
    sym = np.empty((n, coding_len), dtype=np.int64)
    cv = np.empty((n, dc_len))
    _keys(flat, cflat, arity, const_sym, coding_len, dc_len, sym, cv)
    keys = np.empty((n, coding_len + dc_len), dtype=np.int64)
    keys[:, :coding_len] = sym
    if dc_len:
        keys[:, coding_len:] = cv.view(np.int64)
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    count = _dedupe(keys, first, inverse)
    ug = np.empty((count, L), dtype=np.int64)
    uc = np.empty((count, cflat.shape[1]))
    for k in range(count):
        ug[k] = flat[first[k]]
        uc[k] = cflat[first[k]]
    gene_out = np.empty((count, XT.shape[1]))
    _eval(ug, uc, XT, arity, opcode, n_func, n_feat, const_sym, coding_len, gene_out)
    out = np.empty((P, XT.shape[1]))
    _link(gene_out, inverse.reshape(P, G), mul, out)
    _score(out, y, kind, linear, M, precision, fit, loss, a_out, b_out)
